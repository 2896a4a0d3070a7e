"""Recoveries from steep starts: an open-loop search, and the demonstrations it yields (pure).

The SC1-SC3 starts are tilted up to 45 deg in roll and in pitch, some 0.5 m from the flight
limit; every stage's actor and the PID leave the arena from some of them within the first
second (README, "Where they fail"). :func:`search_recovery` asks whether a recovery exists
there: a seeded cross-entropy search over the first ``horizon`` PWM commands of one episode
(the start and target known), a controller flying on after them, run in the real simulator.
:func:`record_demo` flies a found sequence once more and returns its transitions as the
trainer stores them (observation, action, reward, next observation, terminated, truncated), so
a stage can learn from them (``sac.demos``, uav_agent.demos). No rclpy.
"""
import dataclasses

import numpy as np

from uav_agent.evaluation import protocol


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
