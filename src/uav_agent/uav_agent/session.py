"""A whole training run around a stepper: budget, progress, TensorBoard, evaluation, checkpoints.

Used by the in-process path (:func:`train_in_process`) and by the trainer node (which passes its
graph stepper and a log function). Files of a run under ``<run_dir>/<run_name>/``:
``trainer.pt`` (full state, resume), ``actor.pt`` (the latest actor), ``actor_best.pt`` (the
actor of the best periodic evaluation on held-out starts: the one to deploy), ``episodes.csv``
(one row per episode: env steps, wall s, return, steps, end reason, mean distance),
``evals.csv``, ``previous_checks.csv`` (``trainer.previous_check``), ``final_eval.json`` (the
216 corner starts and the fresh continuous starts, last and best actor), ``tb/`` (TensorBoard
scalars), ``config.json``. No rclpy.
"""
import csv
from dataclasses import asdict, dataclass, replace
import json
import os
from pathlib import Path
import time

import numpy as np
import torch

from uav_agent import checkpoint
from uav_agent.config import AgentConfig, to_json
from uav_agent.errors import ObservationTimeout
from uav_agent.evaluation.protocol import evaluate
from uav_agent.learner import Learner, make_task
from uav_agent.loop import (continuous_starts, CORNER_ANGLES, CORNER_XY, CORNER_Z, corner_starts,
                            EpisodeRunner, FleetRunner, seeded_starts, spread,
                            vehicle_seed)


@dataclass
class Summary:
    """What a finished run reports."""

    run_dir: str
    trainer_checkpoint: str
    actor_checkpoint: str
    env_steps: int
    episodes: int
    updates: int
    wall_s: float
    stop_reason: str
    final_eval: dict
    """Final test of the last actor (corners; ``continuous`` holds the fresh starts)."""
    tensorboard_dir: str
    best_actor_checkpoint: str = ''
    """``actor_best.pt`` when a periodic evaluation selected one, else empty."""
    final_eval_best: dict = None
    """Final test of the kept best actor when it is a different actor than the last."""
    vehicle_steps: list = None
    """Transitions recorded per vehicle (one entry without a fleet)."""


FINAL_SEED = 7
"""Seed of the final test's first episode in SC1-SC3 (the evaluation protocol's default)."""


def _truncate_after(path, env_steps):
    """Drop the rows of a run CSV whose ``env_steps`` exceeds ``env_steps``; returns how many.

    Atomic (temporary file + rename); a missing file is left alone.
    """
    if not path.is_file():
        return 0
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    if not rows:
        return 0
    col = rows[0].index('env_steps')
    keep = [rows[0]] + [r for r in rows[1:] if len(r) > col and int(r[col]) <= env_steps]
    dropped = len(rows) - len(keep)
    if dropped:
        tmp = path.with_suffix('.tmp')
        with open(tmp, 'w', newline='') as f:
            csv.writer(f).writerows(keep)
        os.replace(tmp, path)
    return dropped


def _append_row(path, header, row):
    """Append ``row`` to the run CSV ``path``, writing ``header`` first when it is new."""
    new = not path.exists()
    with open(path, 'a', newline='') as f:
        w = csv.writer(f)
        if new:
            w.writerow(header)
        w.writerow(row)


def _selection_score(scenario, res):
    """Return the comparable score of a periodic check.

    SC0: survival, then mean distance; SC1-SC3: success, then SPL.
    """
    if scenario == 'SC0':
        return [res.survived, -res.mean_distance]
    return [res.success, res.spl]


def check_starts(config):
    """Return the held-out starts of ``config``'s periodic checks (drawn with ``eval_seed``)."""
    tc = config.trainer
    if config.scenario != 'SC0':
        # SC1-SC3: the world draws start and target from each seed, eval_seed, eval_seed +
        # 1, ... (disjoint from the final test's FINAL_SEED, FINAL_SEED + 1, ...)
        return seeded_starts(tc.eval_starts, tc.eval_seed)
    if tc.eval_set == 'corners':
        return spread(corner_starts(), tc.eval_starts)
    from uav_sim.sampler import sample_pose
    from uav_sim.scene import load_scene
    scene = load_scene(config.scenario)
    rng = np.random.default_rng(tc.eval_seed)
    if tc.eval_set == 'sampled':
        return [sample_pose(scene, 'discretized_uniform', rng)
                for _ in range(tc.eval_starts)]
    # 'tilted': grid positions that are not corner positions, corner attitudes
    corner_pos = {(x, y, z) for x in CORNER_XY for y in CORNER_XY for z in CORNER_Z}
    starts = []
    while len(starts) < tc.eval_starts:
        pos, _ = sample_pose(scene, 'discretized_uniform', rng)
        if tuple(np.round(pos, 6)) in corner_pos:
            continue
        starts.append((pos, rng.choice(CORNER_ANGLES, 3)))
    return starts


class TrainingSession:
    """Owns the learner, the episode runner and the run's files; :meth:`run` trains."""

    def __init__(self, config: AgentConfig, stepper, eval_stepper=None, log=None,
                 on_episode=None, resume=None, run_name=None):
        """``resume``: a trainer checkpoint path to continue from (or None for a fresh start).

        ``stepper``: one stepper, or a list of them, one per vehicle of a fleet (vehicle k
        draws its worlds from :func:`uav_agent.loop.vehicle_seed`; one learner and one replay
        take every vehicle's transitions: :class:`uav_agent.loop.FleetRunner`).
        ``eval_stepper``: the stepper evaluations use (default: ``stepper``, the first
        vehicle's of a fleet). ``log(text)`` receives progress lines; ``on_episode(stats)``
        every finished episode (``stats.vehicle``: which vehicle flew it).
        """
        torch.set_num_threads(max(1, config.trainer.torch_threads))
        self.log = log or (lambda text: None)
        resume_extra = None
        if resume is not None:
            self.learner, extra = checkpoint.load_trainer(resume, Learner)
            resume_extra = extra
            # the budget of the resumed run comes from the caller's config
            self.learner.config = replace(self.learner.config, trainer=config.trainer)
            run_name = run_name or extra.get('run_name')
            self.log(f'resumed from {resume}: {self.learner.env_steps} steps, '
                     f'{self.learner.episodes} episodes, {len(self.learner.buffer)} transitions')
        else:
            self.learner = Learner(config)
            if config.trainer.init_from:
                self.log(self.learner.start_from(config.trainer.init_from))
        if self.learner.demos is not None:
            self.log(self.learner.demos_text)
        self.config = self.learner.config
        tc = self.config.trainer
        if not run_name:
            run_name = tc.run_name or (f'{config.scenario}-{config.preset}-s{config.seed}-'
                                       f'{time.strftime("%Y%m%d-%H%M%S")}')
        self.run_name = run_name
        self.dir = Path(tc.run_dir).resolve() / run_name
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / 'config.json').write_text(to_json(self.config))
        self.trainer_path = str(self.dir / 'trainer.pt')
        self.actor_path = str(self.dir / 'actor.pt')
        steppers = list(stepper) if isinstance(stepper, (list, tuple)) else [stepper]
        self.vehicles = len(steppers)
        self.stepper = steppers[0]
        self.eval_stepper = eval_stepper or self.stepper
        self.eval_task = make_task(self.config, self.learner.pwm_map)
        self._user_on_episode = on_episode
        runners = [EpisodeRunner(self.learner, st, make_task(self.config, self.learner.pwm_map),
                                 self._on_episode,
                                 seed=vehicle_seed(self.config.seed, k) if resume is None
                                 else None, retry_failed=tc.retry_failed, vehicle=k,
                                 tilted_starts=tc.tilted_starts)
                   for k, st in enumerate(steppers)]
        for r, n in zip(runners, (resume_extra or {}).get('vehicle_steps') or []):
            r.steps = int(n)
        self.task = runners[0].task
        self.runner = runners[0] if self.vehicles == 1 else FleetRunner(runners)
        from torch.utils.tensorboard import SummaryWriter
        self.tb_dir = str(self.dir / 'tb')
        self.dropped_rows = 0
        """Rows of episodes.csv and evals.csv written after the checkpoint resumed from
        (the stretch a kill -9 lost), dropped so the logs continue from the checkpoint."""
        purge = None
        if resume is not None:
            purge = self.learner.env_steps + 1     # TensorBoard drops the lost stretch too
            for name in ('episodes.csv', 'evals.csv', 'previous_checks.csv'):
                self.dropped_rows += _truncate_after(self.dir / name, self.learner.env_steps)
            if self.dropped_rows:
                self.log(f'dropped {self.dropped_rows} log rows after step '
                         f'{self.learner.env_steps} (not in the checkpoint resumed from)')
        self.tb = SummaryWriter(self.tb_dir, purge_step=purge)
        new = not (self.dir / 'episodes.csv').exists()
        self._ep_file = open(self.dir / 'episodes.csv', 'a', newline='')
        self._ep_csv = csv.writer(self._ep_file)
        if new:
            self._ep_csv.writerow(['env_steps', 'wall_s', 'episode', 'return', 'steps',
                                   'end_reason', 'mean_distance', 'final_error',
                                   'vehicle'])
        self._recent = []
        self.timeouts = 0
        self.last_eval = None
        self.best_path = str(self.dir / 'actor_best.pt')
        self.best = (resume_extra or {}).get('best')
        """Score and step of the actor in ``actor_best.pt`` (None until an evaluation)."""
        self._eval_starts = check_starts(self.config)
        self._previous = self._previous_check()
        self._periodic_at = None

    def _on_episode(self, stats):
        lr = self.learner
        self._ep_csv.writerow([lr.env_steps, f'{lr.elapsed_s():.2f}', lr.episodes,
                               f'{stats.episode_return:.3f}', stats.steps, stats.end_reason.name,
                               f'{stats.mean_distance:.4f}', f'{stats.final_error:.4f}',
                               stats.vehicle])
        self._recent.append(stats.episode_return)
        self.tb.add_scalar('episode/return', stats.episode_return, lr.env_steps)
        self.tb.add_scalar('episode/mean_distance', stats.mean_distance, lr.env_steps)
        self.tb.add_scalar('episode/steps', stats.steps, lr.env_steps)
        if self._user_on_episode is not None:
            self._user_on_episode(stats)

    def _previous_check(self):
        """Build the previous stage's check of ``trainer.previous_check`` (None when off).

        Returns (scenario, stepper, task, starts, last step): the ``init_from`` checkpoint's
        scenario, task and check starts (the first ``eval_starts`` of them), flown with this
        run's observation (an in-process world with this stage's sensors, the encoder when
        this stage reads the codes).
        """
        tc = self.config.trainer
        if tc.previous_check <= 0 or not tc.init_from:
            return None
        from uav_agent.loop import WorldStepper
        src, _, _ = checkpoint.load_start(tc.init_from)
        prev = replace(src, observation=self.config.observation, airframe=self.config.airframe,
                       seed=self.config.seed, policy=self.config.policy,
                       trainer=replace(src.trainer, eval_starts=tc.eval_starts))
        stepper = WorldStepper(make_world(prev), encoder=make_encoder(prev))
        return (src.scenario, stepper, make_task(prev, self.learner.pwm_map),
                check_starts(prev), int(tc.previous_check * tc.total_steps))

    def previous_eval(self):
        """Fly the previous stage's check with the current actor; a row of previous_checks.csv."""
        scenario, stepper, task, starts, _ = self._previous
        lr = self.learner
        res = evaluate(lr.act_deterministic, stepper, task, lr.pwm_map, starts,
                       self.config.policy, airframe=self.config.airframe)
        _append_row(self.dir / 'previous_checks.csv',
                    ['env_steps', 'wall_s', 'scenario', 'episodes', 'success_rate',
                     'survival_rate', 'mean_distance', 'spl'],
                    [lr.env_steps, f'{lr.elapsed_s():.2f}', scenario, res.episodes,
                     f'{res.success_rate:.4f}', f'{res.survival_rate:.4f}',
                     f'{res.mean_distance:.4f}', f'{res.spl:.4f}'])
        self.tb.add_scalar('previous/success_rate', res.success_rate, lr.env_steps)
        self.log(f'previous stage ({scenario}) check at {lr.env_steps} steps: success '
                 f'{res.success}/{res.episodes}, survived {res.survived}/{res.episodes}, mean '
                 f'distance {res.mean_distance:.3f} m')
        return res

    def _run_eval(self, act_fn, starts):
        res = evaluate(act_fn, self.eval_stepper, self.eval_task, self.learner.pwm_map, starts,
                       self.config.policy, airframe=self.config.airframe)
        # the training episode in flight was interrupted when both share one stepper
        if self.eval_stepper is self.stepper:
            self.runner.interrupt(self.stepper)
        return res

    def periodic_eval(self):
        """Evaluate on the held-out starts; keep the actor if it is the best so far."""
        what = self.config.trainer.eval_set if self.config.scenario == 'SC0' else 'sampled'
        res = self._evaluate_logged(self.learner.act_deterministic, self._eval_starts, what)
        if self.config.trainer.eval_online and self.learner.sac.actor_avg is not None:
            self._evaluate_logged(self.learner.act_online, self._eval_starts, f'{what}-online',
                                  tag='eval_online')
        self._periodic_at = self.learner.env_steps
        if self._previous is not None and self.learner.env_steps <= self._previous[4]:
            self.previous_eval()
        score = _selection_score(self.config.scenario, res)
        if self.config.trainer.keep_best and (self.best is None or score > self.best['score']):
            lr = self.learner
            checkpoint.save_actor(self.best_path, lr.sac.policy, self.config, lr.pwm_map.params,
                                  meta={'env_steps': lr.env_steps, 'run_name': self.run_name,
                                        'selected_by': f'{res.episodes} {what} starts'})
            self.best = {'score': score, 'env_steps': lr.env_steps,
                         'mean_distance': res.mean_distance, 'survived': res.survived,
                         'success': res.success, 'spl': res.spl, 'episodes': res.episodes}
            self.log(f'new best actor at {lr.env_steps} steps -> {self.best_path}')
        return res

    def evaluate(self, n_starts):
        """Deterministic evaluation of the current actor on ``n_starts`` corner starts."""
        return self._evaluate_logged(self.learner.act_deterministic,
                                     spread(corner_starts(), n_starts), 'corner')

    def _evaluate_logged(self, act_fn, starts, what, tag='eval', row=True):
        res = self._run_eval(act_fn, starts)
        lr = self.learner
        self.tb.add_scalar(f'{tag}/survival_rate', res.survival_rate, lr.env_steps)
        self.tb.add_scalar(f'{tag}/mean_distance', res.mean_distance, lr.env_steps)
        self.tb.add_scalar(f'{tag}/mean_return', res.mean_return, lr.env_steps)
        self.tb.add_scalar(f'{tag}/success_rate', res.success_rate, lr.env_steps)
        self.tb.add_scalar(f'{tag}/spl', res.spl, lr.env_steps)
        if row:
            _append_row(self.dir / 'evals.csv',
                        ['env_steps', 'wall_s', 'episodes', 'survival_rate', 'mean_distance',
                         'worst_mean_distance', 'mean_return', 'starts', 'success_rate', 'spl'],
                        [lr.env_steps, f'{lr.elapsed_s():.2f}', res.episodes,
                         f'{res.survival_rate:.4f}', f'{res.mean_distance:.4f}',
                         f'{res.worst_mean_distance:.4f}', f'{res.mean_return:.3f}', what,
                         f'{res.success_rate:.4f}', f'{res.spl:.4f}'])
        self.last_eval = res
        self.log(f'{tag} at {lr.env_steps} steps on {res.episodes} {what} starts: survived '
                 f'{res.survived}/{res.episodes}, mean distance {res.mean_distance:.3f} m '
                 f'(worst {res.worst_mean_distance:.3f}), return {res.mean_return:.1f}, '
                 + (f'success {res.success}/{res.episodes}, SPL {res.spl:.3f}, '
                    if self.config.scenario != 'SC0' else '')
                 + f'ends {res.end_reasons}')
        return res

    def final_evaluation(self, n_starts):
        """Test the last actor and the best one (if selected) on ``n_starts`` starts.

        SC0: corner starts, and ``final_continuous_starts`` fresh continuous starts (stored
        under ``continuous`` in each entry). SC1-SC3: ``n_starts`` world resets seeded
        ``FINAL_SEED``, ``FINAL_SEED + 1``, ... (the sampled episodes of ``evaluate --scenario
        SCn --episodes n_starts``; never used for selection). Returns (result of the last actor,
        result of the best actor or None when the best is the last); writes
        ``final_eval.json``.
        """
        tc = self.config.trainer
        if self.config.scenario == 'SC0':
            starts, what = spread(corner_starts(), n_starts), 'corner'
            fresh = continuous_starts(tc.final_continuous_starts, tc.continuous_seed) \
                if tc.final_continuous_starts else []
        else:
            starts, what = seeded_starts(n_starts, FINAL_SEED), 'sampled'
            fresh = []

        def test(act, tag):
            res = self._evaluate_logged(act, starts, what, tag=f'final/{tag}', row=False)
            entry = dict(res.__dict__, starts=what, success_rate=res.success_rate)
            if fresh:
                cont = self._evaluate_logged(act, fresh, 'continuous',
                                             tag=f'final/{tag}_continuous', row=False)
                entry['continuous'] = dict(cont.__dict__, success_rate=cont.success_rate)
            return res, entry

        last, entry = test(self.learner.act_deterministic, 'last')
        out = {'last': dict(entry, env_steps=self.learner.env_steps, actor=self.actor_path),
               'policy': asdict(self.config.policy)}    # how both were flown
        best = None
        if self.best is not None and self.best['env_steps'] != self.learner.env_steps:
            actor, _, _, _ = checkpoint.load_actor(self.best_path)
            obs_t = torch.zeros(1, self.learner.sac.obs_dim)

            def act(obs):
                with torch.inference_mode():
                    obs_t[0].copy_(torch.from_numpy(obs))
                    return actor(obs_t)[0].numpy().copy()
            best, entry = test(act, 'best')
            out['best'] = dict(entry, env_steps=self.best['env_steps'], actor=self.best_path,
                               selection=self.best)
        elif self.best is not None:
            out['best'] = dict(out['last'], actor=self.best_path, selection=self.best)
        (self.dir / 'final_eval.json').write_text(json.dumps(out, indent=1))
        self.final = out
        return last, best

    def save(self):
        """Write the trainer and actor checkpoints (atomic)."""
        lr = self.learner
        self._ep_file.flush()
        checkpoint.save_trainer(self.trainer_path, lr, extra={
            'run_name': self.run_name, 'best': self.best, 'vehicle_steps': self.vehicle_steps})
        checkpoint.save_actor(self.actor_path, lr.sac.policy, self.config, lr.pwm_map.params,
                              meta={'env_steps': lr.env_steps, 'run_name': self.run_name,
                                    'obs_mean': [round(float(v), 6)
                                                 for v in lr.buffer.obs_mean()]},
                              sac=lr.sac)

    @property
    def vehicle_steps(self):
        """Transitions recorded per vehicle (list of ``vehicles`` ints)."""
        return self.runner.steps if self.vehicles > 1 else [self.runner.steps]

    def _budget_left(self, t_start):
        tc = self.config.trainer
        if tc.total_steps and self.learner.env_steps >= tc.total_steps:
            return 'step budget'
        if tc.time_budget_s and self.learner.elapsed_s() >= tc.time_budget_s:
            return 'time budget'
        return None

    def run(self, should_stop=lambda: False):
        """Train until a budget is spent or ``should_stop()`` is truthy; returns a Summary.

        A string from ``should_stop`` becomes the stop reason (default ``interrupted``); an
        interrupted run saves its checkpoints but skips the final evaluation.
        """
        tc = self.config.trainer
        lr = self.learner
        t_start = time.monotonic()
        last_log = last_ckpt = t_start
        steps_at_log = lr.env_steps
        next_eval = (lr.env_steps // tc.eval_every_steps + 1) * tc.eval_every_steps \
            if tc.eval_every_steps else None
        stop = None
        if self._previous is not None and lr.env_steps == 0:
            self.previous_eval()           # the switch: the previous actor, unchanged
        while stop is None:
            why = should_stop()
            if why:
                stop = why if isinstance(why, str) else 'interrupted'
                break
            try:
                self.runner.step()
            except ObservationTimeout as exc:
                why = should_stop()      # a dead graph first: it is why nothing arrived
                if why:
                    stop = why if isinstance(why, str) else 'interrupted'
                    break
                self.timeouts += 1
                self.log(f'observation timeout: {exc}; episode cut, resetting and going on')
            now = time.monotonic()
            if now - last_log >= tc.log_every_s:
                rate = (lr.env_steps - steps_at_log) / (now - last_log)
                self._progress(rate)
                last_log, steps_at_log = now, lr.env_steps
            if next_eval is not None and lr.env_steps >= next_eval:
                self.periodic_eval()
                next_eval += tc.eval_every_steps
            if now - last_ckpt >= tc.checkpoint_every_s:
                self.save()
                last_ckpt = time.monotonic()
            stop = self._budget_left(t_start)
        wall = lr.elapsed_s()
        if stop in ('step budget', 'time budget') and tc.eval_every_steps and tc.keep_best \
                and self._periodic_at != lr.env_steps:
            self.periodic_eval()       # the last actor competes for best too
        self.save()
        final = final_best = None
        if stop in ('step budget', 'time budget') and tc.final_eval_starts:
            final, final_best = self.final_evaluation(tc.final_eval_starts)
            self.save()
        self.tb.flush()
        self.tb.close()
        self._ep_file.close()
        return Summary(run_dir=str(self.dir), trainer_checkpoint=self.trainer_path,
                       actor_checkpoint=self.actor_path, env_steps=lr.env_steps,
                       episodes=lr.episodes, updates=lr.sac.updates, wall_s=wall,
                       stop_reason=stop, tensorboard_dir=self.tb_dir,
                       final_eval=self.final['last'] if final is not None else {},
                       best_actor_checkpoint=self.best_path if self.best else '',
                       final_eval_best=self.final['best'] if final_best is not None else None,
                       vehicle_steps=self.vehicle_steps)

    def _progress(self, rate):
        lr = self.learner
        tc = self.config.trainer
        recent = self._recent[-20:]
        ret = sum(recent) / len(recent) if recent else float('nan')
        left = []
        if tc.total_steps:
            left.append((tc.total_steps - lr.env_steps) / max(rate, 1e-9))
        if tc.time_budget_s:
            left.append(tc.time_budget_s - lr.elapsed_s())
        eta = f'{min(left):.0f} s' if left and rate > 0 else 'n/a'
        info = {k: float(v) for k, v in lr.sac.last_info.items()}
        for k, v in info.items():
            self.tb.add_scalar(k, v, lr.env_steps)
        self.tb.add_scalar('train/steps_per_s', rate, lr.env_steps)
        self.tb.add_scalar('train/alpha', lr.sac.alpha, lr.env_steps)
        self.tb.add_scalar('train/target_entropy', lr.sac.target_entropy, lr.env_steps)
        self.tb.add_scalar('train/retried_starts', self.runner.retries, lr.env_steps)
        self._recent = self._recent[-20:]
        fleet = (f' ({self.vehicles} vehicles: ' + '/'.join(map(str, self.vehicle_steps))
                 + ')') if self.vehicles > 1 else ''
        self.log(f'steps {lr.env_steps}{fleet} | {rate:.0f} steps/s | episodes {lr.episodes} | '
                 f'return(last 20) {ret:.1f} | alpha {lr.sac.alpha:.3f} | updates '
                 f'{lr.sac.updates} | wall {lr.elapsed_s():.0f} s | ETA {eta}')


def summary_text(summary: Summary, bag=None):
    """Human summary lines of a finished run."""
    lines = [f'training finished ({summary.stop_reason}): {summary.env_steps} steps, '
             f'{summary.episodes} episodes, {summary.updates} updates, {summary.wall_s:.0f} s',
             f'  trainer checkpoint: {summary.trainer_checkpoint}',
             f'  actor checkpoint:   {summary.actor_checkpoint} (last)',
             f'  tensorboard logs:   {summary.tensorboard_dir}',
             f'  episode log:        {os.path.join(summary.run_dir, "episodes.csv")}']
    if summary.vehicle_steps and len(summary.vehicle_steps) > 1:
        lines.append(f'  vehicles:           {len(summary.vehicle_steps)}, steps '
                     + ' + '.join(map(str, summary.vehicle_steps)) + ' (one replay, one learner)')
    if summary.best_actor_checkpoint:
        lines.append(f'  best actor:         {summary.best_actor_checkpoint} (kept by the '
                     'periodic check)')
    if bag:
        lines.append(f'  bag:                {bag}')
    for who, e in (('last actor', summary.final_eval), ('best actor', summary.final_eval_best)):
        if not e:
            continue
        what = e.get('starts', 'corner')
        extra = (f', success {e["success"]}/{e["episodes"]}, SPL {e["spl"]:.3f}, path '
                 f'efficiency {e["path_efficiency"]:.3f}' if what != 'corner' else '')
        lines.append(f'  final test ({who}): survived {e["survived"]}/{e["episodes"]} {what} '
                     f'starts, mean distance {e["mean_distance"]:.3f} m, steady error '
                     f'{e["ss_error"]:.3f} m{extra}')
        c = e.get('continuous')
        if c:
            lines.append(f'    continuous starts: survived {c["survived"]}/{c["episodes"]}, mean '
                         f'distance {c["mean_distance"]:.3f} m, steady error '
                         f'{c["ss_error"]:.3f} m')
    return lines


def train_in_process(config: AgentConfig, world=None, log=None, resume=None):
    """Train with an in-process World (created from ``config`` when None). Returns Summary."""
    from uav_agent.loop import WorldStepper
    if world is None:
        world = make_world(config)
    session = TrainingSession(config, WorldStepper(world, encoder=make_encoder(config)),
                              log=log, resume=resume)
    return session.run()


def make_encoder(config: AgentConfig):
    """In-process encoder for a stage that reads the image codes, else None."""
    from uav_agent.observation import needs_images
    if not needs_images(config.observation.stage):
        return None
    from uav_agent.codes import InProcessEncoder
    return InProcessEncoder()


def make_world(config: AgentConfig, **overrides):
    """Build the uav_sim World matching ``config`` (scenario, airframe, seed).

    Rangers and cameras are on when the stage reads them (``overrides`` win).
    """
    from uav_sim.world import World, WorldConfig
    from uav_agent.observation import needs_images, STAGES
    stage = config.observation.stage
    kw = dict(rangers='UAV_Ultrasonic_Sensors' in STAGES[stage], cameras=needs_images(stage))
    kw.update(overrides)
    wc = WorldConfig(scenario=config.scenario, airframe=config.airframe, **kw)
    return World(wc, seed=config.seed)
