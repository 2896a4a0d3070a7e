"""Recoveries from steep starts: an open-loop search, and the demonstrations it yields (pure).

The SC1-SC3 starts are tilted up to 45 deg in roll and in pitch, some 0.5 m from the flight
limit; every stage's actor and the PID leave the arena from some of them within the first
second (docs/curriculum.md, "Where they fail"). :func:`search_recovery` asks whether a recovery
exists there: a seeded cross-entropy search over the first ``horizon`` PWM commands of one episode
(the start and target known), a controller flying on after them, run in the real simulator.
:func:`record_demo` flies a found sequence once more and returns its transitions as the
trainer stores them (observation, action, reward, next observation, terminated, truncated), so
a stage can learn from them (``sac.demos``, uav_agent.demos). No rclpy.
"""
import dataclasses

import numpy as np

from uav_agent.evaluation import protocol
from uav_agent.evaluation.pid import BatchPidController


class OpenLoopThen(protocol.Policy):
    """Fly a fixed PWM sequence (N, 4) first, then ``fly_on`` (a protocol Policy).

    ``fly_on`` runs from step 0 (so a PID's integrators see the open-loop steps); its
    commands are clipped to [0, ``max_pwm``].
    """

    def __init__(self, sequence, fly_on, max_pwm=100.0):
        """``sequence``: PWM [%] (N, 4), clipped to [0, 100]."""
        self.sequence = np.clip(np.asarray(sequence, dtype=np.float32), 0.0, 100.0)
        self.fly_on = fly_on
        self.max_pwm = float(max_pwm)
        self.name = f'open-loop+{fly_on.name}'
        self.i = 0
        self._pwm = np.zeros(4, dtype=np.float32)

    def reset(self, state):
        """Start the sequence again; reset the controller that flies on."""
        self.i = 0
        self.fly_on.reset(state)

    def warm_up(self):
        """Nothing to warm up."""

    def act(self, state):
        """Return the next command of the sequence, then the controller's (clipped)."""
        np.clip(self.fly_on.act(state), 0.0, self.max_pwm, out=self._pwm)
        if self.i < len(self.sequence):
            self._pwm[:] = self.sequence[self.i]
        self.i += 1
        return self._pwm


def search_recovery(world, task, fly_on, spec, rng, iterations, horizon, samples=96, elites=12,
                    score_steps=80, max_pwm=100.0, fly_on_max_pwm=100.0, encoder=None):
    """Cross-entropy search of the first ``horizon`` commands of one episode ``spec``.

    Scored on the first ``score_steps`` steps of ``task`` (a TaskConfig): a terminal end
    costs 1000 - 10 x the steps flown, a survivor its final distance from the target. The
    searched commands stay in [0, ``max_pwm``], those of ``fly_on`` in [0, ``fly_on_max_pwm``].
    ``rng``: a numpy Generator (the search's only randomness); ``encoder`` as in
    :func:`record_demo` (a PID flying on does not read the codes). Returns (best sequence
    (horizon, 4), its trajectory over the task's whole episode).
    """
    short = dataclasses.replace(task, max_steps=score_steps)

    def fly(seq, config):
        policy = OpenLoopThen(seq, fly_on, fly_on_max_pwm)
        return protocol.run_in_process(policy, [spec], world, config, encoder=encoder)[0]

    def score(seq):
        t = fly(seq, short)
        if t.end_reason != 'time_limit':
            return 1000.0 - 10.0 * t.steps
        target = np.asarray(t.target)
        return float(np.linalg.norm(t.position[-1] - (target[-1] if target.ndim == 2
                                                      else target)))

    mean = np.full((horizon, 4), min(20.0, max_pwm / 2))
    std = np.full((horizon, 4), 0.35 * max_pwm)
    best, best_cost = mean.copy(), score(mean)
    for _ in range(iterations):
        draws = np.clip(mean + std * rng.standard_normal((samples, horizon, 4)), 0.0, max_pwm)
        costs = np.array([score(d) for d in draws])
        order = np.argsort(costs, kind='stable')
        if costs[order[0]] < best_cost:
            best, best_cost = draws[order[0]], costs[order[0]]
        top = draws[order[:elites]]
        mean, std = top.mean(axis=0), top.std(axis=0) + 2.0
        if best_cost < 0.3:
            break
    return best, fly(best, task)


def record_demo(world, task, pwm_map, policy, spec, max_steps, encoder=None):
    """Fly ``policy`` on ``spec`` for at most ``max_steps`` and return its transitions.

    ``task``: a :class:`uav_agent.task.Task` (the trainer's observation, reward and ends);
    ``pwm_map``: the actor's map, which turns each PWM command back into action units (a
    command outside the map's range is refused: the actor could not have sent it). The last
    transition of a window that ends before the episode does is marked truncated (it is
    bootstrapped, as a time limit is). ``encoder``: fills each state's image codes
    (:class:`uav_agent.codes.InProcessEncoder`) for stages that read them. Returns a dict of
    float32 arrays ``obs`` (n, d), ``action`` (n, 4), ``reward``, ``next_obs``,
    ``terminated``, ``truncated`` (n,).
    """
    from uav_agent.loop import start_state
    encode = encoder or (lambda s: s)
    state = encode(world.reset(seed=spec.seed, start=start_state(spec.start),
                               target=spec.target))
    obs = task.reset(state)
    policy.reset(state)
    rows = {name: [] for name in ('obs', 'action', 'reward', 'next_obs', 'terminated',
                                  'truncated')}
    low, high = pwm_map.pwm_range
    for step in range(max_steps):
        pwm = np.array(policy.act(state), dtype=np.float32)
        if not (np.all(np.isfinite(pwm)) and pwm.min() >= low and pwm.max() <= high + 1e-4):
            raise ValueError(f'{spec.label}: command {pwm.tolist()} outside the actor\'s PWM '
                             f'range [{low:g}, {high:g}]')
        action = np.clip(pwm_map.to_action(pwm), -1.0, 1.0)
        state = encode(world.step(pwm))
        next_obs, reward, terminated, truncated, _ = task.step(state)
        truncated = truncated or (step == max_steps - 1 and not terminated)
        for name, value in (('obs', obs), ('action', action), ('reward', reward),
                            ('next_obs', next_obs), ('terminated', float(terminated)),
                            ('truncated', float(truncated))):
            rows[name].append(value)
        if terminated or truncated:
            break
        obs = next_obs
    return {name: np.asarray(values, dtype=np.float32) for name, values in rows.items()}


def model_ends(model, state, target, bounds, max_distance, obstacles=None):
    """Which vehicles of ``state`` (uav_sim.rigid_model.BatchState) end the episode now, (N,).

    The task's terminal ends as far as the rigid model can tell: outside ``bounds`` (the
    flight limit, uav_sim ArenaBounds), further than ``max_distance`` from ``target``, a hull
    corner below the floor, inside a static body of ``obstacles``
    (uav_sim.rigid_model.StaticObstacles, grown by its clearance; None: the floor at z = 0
    only), or a non-finite state. People are not seen (the PyBullet flight that verifies a
    plan is).
    """
    from uav_sim.rigid_model import rotation_matrices
    p = state.position
    hull = np.asarray(model.airframe.hull_half_extents)
    low_corner = p[:, 2] - np.abs(rotation_matrices(state.quaternion)[:, 2, :]) @ hull
    outside = ((p[:, 0] < bounds.xmin) | (p[:, 0] > bounds.xmax) | (p[:, 1] < bounds.ymin)
               | (p[:, 1] > bounds.ymax) | (p[:, 2] < bounds.zmin) | (p[:, 2] > bounds.zmax))
    far = np.linalg.norm(p - target, axis=1) > max_distance
    floor = 0.0 if obstacles is None else obstacles.floor
    ends = outside | far | (low_corner < floor) | ~np.isfinite(p).all(axis=1)
    if obstacles is not None:
        ends |= obstacles.hits(p)
    return ends


def search_recovery_model(model, pid, starts, targets, bounds, rng, iterations, horizon,
                          samples=96, elites=12, score_steps=80, max_pwm=100.0,
                          fly_on_max_pwm=100.0, max_distance=19.5, obstacles=None, init=None,
                          init_std=None):
    """:func:`search_recovery` for S starts at once, in the rigid model instead of PyBullet.

    ``model``: uav_sim.rigid_model.RigidModel; ``pid``: a one-vehicle
    :class:`uav_agent.evaluation.pid.BatchPidController` (its integrators start cleared);
    ``starts``: a BatchState of S vehicles; ``targets`` (S, 3). The same cost (a terminal
    end 1000 - 10 x the steps flown, a survivor its final distance from the target, after
    ``score_steps``), sampling, elites and stop rule per start (at least one iteration, then
    until a cost below 0.3); every start's samples are flown as one batch, drawn from ``rng``
    as one block per iteration for all starts (so a start's plan depends on the batch it is
    searched in, and differs from :func:`search_recovery`'s with the same seed); ends as
    :func:`model_ends` (``obstacles`` passed on). ``init`` (S, horizon, 4): the first
    sampling means (a warm start, e.g. the commands a policy flew from there; default PWM
    min(20, max_pwm / 2)), ``init_std`` their spread (default 0.35 x ``max_pwm``). Returns
    (best sequences (S, horizon, 4), their model costs (S,)). A plan is an open-loop sequence for
    the real simulator to verify: the model's contacts are shape tests, not PyBullet's.
    """
    n_starts = len(targets)
    mean = np.full((n_starts, horizon, 4), min(20.0, max_pwm / 2))
    if init is not None:
        mean = np.clip(np.array(init, dtype=np.float64).reshape(mean.shape), 0.0, max_pwm)
    std = np.full((n_starts, horizon, 4), 0.35 * max_pwm if init_std is None else init_std)

    def cost(seqs):                      # seqs (S, K, horizon, 4) -> (S, K)
        k = seqs.shape[1]
        state = starts.take(np.repeat(np.arange(n_starts), k))
        goal = np.repeat(targets, k, axis=0)
        ctrl = BatchPidController(pid.airframe, pid.dt, n_starts * k, pid.config)
        flat = seqs.reshape(n_starts * k, horizon, 4)
        alive = np.ones(n_starts * k, dtype=bool)
        steps = np.zeros(n_starts * k)
        for step in range(score_steps):
            pwm = np.clip(ctrl.act(state.position, state.quaternion, state.velocity,
                                   state.rates, goal), 0.0, fly_on_max_pwm)
            if step < horizon:
                pwm = flat[:, step]
            model.step(state, pwm)
            steps += alive
            alive &= ~model_ends(model, state, goal, bounds, max_distance, obstacles)
        out = np.where(alive, np.linalg.norm(state.position - goal, axis=1),
                       1000.0 - 10.0 * steps)
        return out.reshape(n_starts, k)

    best = mean.copy()
    best_cost = cost(mean[:, None])[:, 0]
    searching = np.ones(n_starts, dtype=bool)
    for _ in range(iterations):
        if not searching.any():
            break
        draws = np.clip(mean[:, None] + std[:, None] * rng.standard_normal(
            (n_starts, samples, horizon, 4)), 0.0, max_pwm)
        costs = cost(draws)
        order = np.argsort(costs, axis=1, kind='stable')
        rows = np.arange(n_starts)
        better = searching & (costs[rows, order[:, 0]] < best_cost)
        best[better] = draws[rows[better], order[better, 0]]
        best_cost[better] = costs[rows[better], order[better, 0]]
        top = np.take_along_axis(draws, order[:, :elites, None, None], axis=1)
        mean = np.where(searching[:, None, None], top.mean(axis=1), mean)
        std = np.where(searching[:, None, None], top.std(axis=1) + 2.0, std)
        searching &= best_cost >= 0.3
    return best, best_cost
