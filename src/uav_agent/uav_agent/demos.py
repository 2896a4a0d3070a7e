"""Demonstration transitions beside the replay (``sac.demos``; pure numpy, no rclpy).

A demonstrations file (``.npz``, written by ``scripts/recovery_demos.py``) holds transitions
as the trainer stores them: ``obs`` (n, 54), ``action`` (n, 4) in the actor's action units,
``reward``, ``next_obs``, ``terminated``, ``truncated`` (n,), all float32, and ``meta``, a JSON
text naming the observation layout, the stage, the PWM map, the task (reward and ends) and how
the file was made. A run that reads it (``sac.demos``) draws ``sac.demo_ratio`` of every
update's batch from it and the rest from its own replay (a fixed share of prior data in each
batch, as the symmetric sampling of Ball et al. 2023, RLPD, which draws half), so
transitions the policy cannot yet produce (a recovery from a steep start) shape the critic
from the first update. The file is refused unless it was made for the
run's layout, PWM map and task: a demonstration rewarded or observed otherwise would teach
the critic another problem.
"""
from dataclasses import asdict
import hashlib
import json
from pathlib import Path
import zipfile

import numpy as np

import torch

from uav_agent.action import ACT_DIM, PwmMapConfig
from uav_agent.errors import AgentConfigError
from uav_agent.observation import layout_id, OBS_DIM
from uav_agent.replay import ReplayBuffer
from uav_agent.task import TaskConfig

FORMAT = 'uav_agent-demos-v1'
DEMO_DIR = Path(__file__).resolve().parent / 'data' / 'demos'
"""Packaged demonstrations: ``<name>.npz`` with a card ``<name>.md``."""
FIELDS = ReplayBuffer.FIELDS
#: the config sections a file is made for: meta key -> the dataclass whose defaults complete it
SECTIONS = {'pwm_map': PwmMapConfig, 'task': TaskConfig}


class DemoError(AgentConfigError):
    """A demonstrations file that cannot be used (names the file and the problem)."""


def describe(config, source, scenario, seeds, pwm_params, command=''):
    """Return the ``meta`` of a file made for ``config`` (an AgentConfig) from ``source``."""
    return {'format': FORMAT, 'layout_id': layout_id(config.observation),
            'stage': config.observation.stage, 'pwm_map': asdict(config.pwm_map),
            'pwm_params': [float(v) for v in pwm_params], 'task': asdict(config.task),
            'airframe': config.airframe, 'source': str(source), 'scenario': scenario,
            'seeds': [int(s) for s in seeds], 'command': command}


def save(path, parts, meta):
    """Write the transitions of ``parts`` (dicts of arrays, one per demonstration) to ``path``.

    ``meta['demonstrations']`` defaults to ``len(parts)``. Returns the meta written (with
    ``transitions``).
    """
    arrays = {name: np.concatenate([p[name] for p in parts]).astype(np.float32)
              for name in FIELDS}
    meta = dict(meta, transitions=int(len(arrays['reward'])))
    meta.setdefault('demonstrations', len(parts))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'wb') as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    return meta


def resolve(name_or_path):
    """Path of a demonstrations file given as a path or a packaged name (``sc1_recoveries``).

    An existing file wins; a bare name (no directory, no ``.npz``) is looked up among the
    packaged ones (:data:`DEMO_DIR`).
    """
    from uav_agent.checkpoint import find_packaged
    found = find_packaged(name_or_path, DEMO_DIR, '.npz')
    if found is not None:
        return found
    names = sorted(p.stem for p in DEMO_DIR.glob('*.npz'))
    raise DemoError(f'sac.demos: {name_or_path}: no such file, and no packaged '
                    f'demonstrations of that name (packaged: {", ".join(names) or "none"})')


def card(path, meta):
    """Write the card of the file ``path`` (``<stem>.md`` beside it); returns its path.

    What the file holds and how it was made, from its ``meta``.
    """
    path = Path(path)
    seeds = meta.get('seeds', [])
    rows = [('file', f'`{path.name}`, {path.stat().st_size // 1024} KB'),
            ('demonstrations', f'{meta.get("demonstrations")} episodes, '
                               f'{meta.get("transitions")} transitions'),
            ('made from', f'the failed draws of `{meta.get("source")}` in '
                          f'{meta.get("scenario")} (world seeds {min(seeds)}..{max(seeds)} '
                          'among them; never the test seeds 7.. or the check seeds 1000..)'
             if seeds else meta.get('source')),
            ('for', f'stage {meta.get("stage")}, airframe {meta.get("airframe")}, PWM map '
                    f'{meta.get("pwm_map")}, task {meta.get("task")}'),
            ('commands', '; '.join(f'`{c.strip()}`' for c in
                                   str(meta.get('command', '')).split(' ; ') if c.strip()))]
    lines = [f'# Packaged demonstrations `{path.stem}`', '',
             'Searched recoveries from the steep starts the source actor fails (an open-loop '
             'cross-entropy search of the first PWM commands, the PID flying on after them; '
             'scripts/recovery_demos.py), stored as the trainer stores transitions. A run reads '
             f'them with `sac.demos: {path.stem}` (uav_agent.demos); it is refused unless its '
             'layout, stage, PWM map, task and airframe are the ones below.', '',
             '| field | value |', '|---|---|']
    lines += [f'| {k} | {v} |' for k, v in rows]
    out = path.with_suffix('.md')
    out.write_text('\n'.join(lines) + '\n')
    return out


def merge(paths, out):
    """Write the transitions of the files ``paths`` (made for one run) into one file ``out``.

    Their observation layout, stage, PWM map, task and airframe must agree; the seeds and the
    commands that made them are kept. Returns the meta written.
    """
    loaded = [(a, _normalised(m)) for a, m in (read(p) for p in paths)]
    keys = ('layout_id', 'stage', 'pwm_map', 'pwm_params', 'task', 'airframe')
    first = loaded[0][1]
    for path, (_, meta) in zip(paths[1:], loaded[1:]):
        differ = [k for k in keys if meta.get(k) != first.get(k)]
        if differ:
            raise DemoError(f'{path} was made for another run than {paths[0]}: {differ} differ')
    meta = {k: first[k] for k in keys}
    meta.update(format=FORMAT, source=', '.join(sorted({m['source'] for _, m in loaded})),
                scenario=first.get('scenario'),
                seeds=[s for _, m in loaded for s in m.get('seeds', [])],
                command=' ; '.join(m.get('command', '') for _, m in loaded),
                demonstrations=sum(int(m.get('demonstrations', 0)) for _, m in loaded))
    return save(out, [a for a, _ in loaded], meta)


def read(path):
    """(arrays dict, meta dict) of a demonstrations file; :class:`DemoError` if unreadable.

    ``path``: a file or a packaged name (:func:`resolve`).
    """
    path = resolve(path)
    if not path.is_file():
        raise DemoError(f'sac.demos: {path}: no such file (make one with '
                        'scripts/recovery_demos.py)')
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [name for name in FIELDS + ('meta',) if name not in data.files]
            if missing:
                raise DemoError(f'sac.demos: {path}: not a demonstrations file: missing '
                                f'{missing}')
            arrays = {name: np.asarray(data[name]) for name in FIELDS}
            meta = json.loads(str(data['meta']))
    except DemoError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DemoError(f'sac.demos: {path}: cannot read it: {exc}') from None
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        found = meta.get('format') if isinstance(meta, dict) else meta
        raise DemoError(f'sac.demos: {path}: format {found!r} is not {FORMAT!r}')
    if arrays['reward'].ndim != 1:
        raise DemoError(f'sac.demos: {path}: reward has shape {arrays["reward"].shape}, '
                        'expected (n,)')
    n = len(arrays['reward'])
    shapes = {'obs': (n, OBS_DIM), 'next_obs': (n, OBS_DIM), 'action': (n, ACT_DIM),
              'reward': (n,), 'terminated': (n,), 'truncated': (n,)}
    for name, shape in shapes.items():
        if arrays[name].shape != shape:
            raise DemoError(f'sac.demos: {path}: {name} has shape {arrays[name].shape}, '
                            f'expected {shape}')
        if not np.all(np.isfinite(arrays[name])):
            raise DemoError(f'sac.demos: {path}: {name} holds NaN or infinite values')
    if n == 0:
        raise DemoError(f'sac.demos: {path}: holds no transitions')
    for name in ('terminated', 'truncated'):
        if not np.isin(arrays[name], (0.0, 1.0)).all():
            raise DemoError(f'sac.demos: {path}: {name} holds values other than 0 and 1')
    if np.abs(arrays['action']).max() > 1.0 + 1e-6:
        raise DemoError(f'sac.demos: {path}: actions outside [-1, 1] (largest '
                        f'{np.abs(arrays["action"]).max():.3g})')
    return {k: v.astype(np.float32) for k, v in arrays.items()}, meta


def _plain(section):
    return json.loads(json.dumps(asdict(section)))


def _normalised(meta):
    """Return ``meta`` with its config sections completed by the defaults of newer options.

    A file made before an option existed was made with its default.
    """
    out = dict(meta)
    for key, cls in SECTIONS.items():
        if isinstance(out.get(key), dict):
            out[key] = dict(_plain(cls()), **out[key])
    return out


def sha256(path):
    """Hex digest of a demonstrations file (a resumed run checks it is the file it began with)."""
    return hashlib.sha256(resolve(path).read_bytes()).hexdigest()


def load(path, config, pwm_params, rng):
    """Return the demonstrations of ``path`` as a full :class:`ReplayBuffer` for ``config``.

    Returns (buffer, meta); ``meta['sha256']`` is the file's digest.

    ``pwm_params``: the run's PWM map (low, mid, high); ``rng`` draws the sample indices.
    Refused (:class:`DemoError`, naming what differs) unless the file was made for the run's
    observation layout, stage, PWM map, task and airframe.
    """
    path = resolve(path)
    arrays, meta = read(path)
    meta = _normalised(meta)
    problems = []
    for what, theirs, ours in (
            ('observation layout', meta.get('layout_id'), layout_id(config.observation)),
            ('stage', meta.get('stage'), config.observation.stage),
            ('pwm_map', meta.get('pwm_map'), _plain(config.pwm_map)),
            ('task', meta.get('task'), _plain(config.task)),
            ('airframe', meta.get('airframe'), config.airframe)):
        if theirs != ours:
            problems.append(f'{what} {theirs!r} != the run\'s {ours!r}')
    ours = [float(v) for v in pwm_params]
    made = meta.get('pwm_params')
    if not (isinstance(made, list) and len(made) == 3
            and np.allclose(made, ours, rtol=0, atol=1e-6)):
        problems.append(f'PWM map points {made!r} != the run\'s {ours!r}')
    if problems:
        raise DemoError(f'sac.demos: {path} was made for another run: ' + '; '.join(problems))
    n = len(arrays['reward'])
    buffer = ReplayBuffer(n, OBS_DIM, ACT_DIM, rng)
    buffer.load_state_dict(dict({k: torch.from_numpy(v) for k, v in arrays.items()},
                                size=n, pos=0))
    return buffer, dict(meta, sha256=sha256(path))
