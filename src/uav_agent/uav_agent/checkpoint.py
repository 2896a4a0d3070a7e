"""Checkpoints: actor-only (deployment) and full trainer state (resume). No rclpy.

Files are written by ``torch.save`` holding only tensors and plain data (dicts, lists, numbers,
strings; the config as JSON text, the numpy RNG state as JSON text) and read back with
``torch.load(weights_only=True)``, which refuses any other pickled object: loading never runs
arbitrary code. Writes are atomic (temporary file + ``os.replace``) so a kill -9 mid-write leaves
the previous checkpoint intact. Loading checks the format name, the format version and the
observation layout id, and raises :class:`CheckpointError` naming the file and the mismatch.
"""
import copy
from dataclasses import fields
import json
import os
from pathlib import Path

import torch

from uav_agent.config import AgentConfig, from_json, to_json
from uav_agent.errors import CheckpointError
from uav_agent.observation import layout_id, OBS_DIM, scaling_id
from uav_agent.sac import Actor

ACTOR_FORMAT = 'uav_agent.actor'
POLICY_DIR = Path(__file__).resolve().parent / 'data' / 'policies'
"""Packaged actor checkpoints (installed with the package), one ``<name>.pt`` each."""
TRAINER_FORMAT = 'uav_agent.trainer'
VERSION = 1


def _atomic_save(obj, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'wb') as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return str(path)


def packaged_policies():
    """Names of the packaged actor checkpoints (``sc0``, ...), sorted."""
    return sorted(p.stem for p in POLICY_DIR.glob('*.pt'))


def find_packaged(name_or_path, directory, suffix):
    """Path of a file given as a path or as a packaged name (``<directory>/<name><suffix>``).

    An existing file wins; a bare name (no directory, no ``suffix``) is looked up in
    ``directory``; anything else is returned as a Path (its loader names it if missing).
    None: a bare name with no packaged file of that name.
    """
    text = str(name_or_path)
    path = Path(text)
    if path.is_file() or '/' in text or text.endswith(suffix):
        return path
    packaged = Path(directory) / f'{text}{suffix}'
    return packaged if packaged.is_file() else None


def resolve(name_or_path):
    """Path of a checkpoint given as a file path or as a packaged policy name (``sc0``).

    :func:`find_packaged` in :data:`POLICY_DIR`; a bare unknown name is refused.
    """
    found = find_packaged(name_or_path, POLICY_DIR, '.pt')
    if found is not None:
        return found
    text = str(name_or_path)
    raise CheckpointError(f'{text}: no such checkpoint file, and no packaged policy of that '
                          f'name (packaged: {", ".join(packaged_policies()) or "none"})')


def _load(path, expected_format):
    path = resolve(path)
    if not path.is_file():
        raise CheckpointError(f'{path}: no such checkpoint file')
    try:
        data = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means unusable
        first = (str(exc).splitlines() or [''])[0][:200]
        raise CheckpointError(f'{path}: corrupt or not a uav_agent checkpoint '
                              f'({type(exc).__name__}: {first})') from None
    if not isinstance(data, dict) or 'format' not in data:
        raise CheckpointError(f'{path}: not a uav_agent checkpoint (no format field)')
    formats = (expected_format,) if isinstance(expected_format, str) else expected_format
    if data['format'] not in formats:
        raise CheckpointError(f'{path}: format {data["format"]!r}, expected '
                              f'{" or ".join(map(repr, formats))}')
    if data.get('version') != VERSION:
        raise CheckpointError(f'{path}: format version {data.get("version")!r}, this code reads '
                              f'version {VERSION}')
    try:
        config = from_json(data['config'])
    except Exception as exc:  # noqa: BLE001
        raise CheckpointError(f'{path}: stored config unusable: {exc}') from None
    stored = data.get('layout_id')
    if stored != layout_id(config.observation) or data.get('obs_dim') != OBS_DIM:
        raise CheckpointError(f'{path}: observation layout {stored!r} (dim {data.get("obs_dim")})'
                              f' does not match this code\'s {layout_id(config.observation)!r} '
                              f'(dim {OBS_DIM})')
    return data, config


def _header(fmt, config):
    return {'format': fmt, 'version': VERSION, 'config': to_json(config),
            'layout_id': layout_id(config.observation), 'obs_dim': OBS_DIM}


def save_actor(path, actor: Actor, config: AgentConfig, pwm_params, meta=None, sac=None):
    """Write the actor (+ config, PWM map (low, mid, high), layout) for the policy node.

    ``sac``: also store its critics (``q``, ``q_target``) and temperature, so the file can
    start a later stage (``trainer.init_from``); the policy node ignores them.
    """
    data = _header(ACTOR_FORMAT, config)
    data.update(actor=actor.state_dict(), pwm=[float(v) for v in pwm_params],
                meta=json.dumps(meta or {}))
    if sac is not None:
        critics = {'q': sac.q.state_dict()}
        if sac.q_target is not None:
            critics['q_target'] = sac.q_target.state_dict()
        data['critics'] = critics
        data['log_alpha'] = sac.log_alpha.detach().clone()
    return _atomic_save(data, path)


def replace_actor(source, path, actor: Actor, meta=None, config: AgentConfig = None):
    """Write ``source`` (an actor checkpoint) to ``path`` with ``actor``'s weights and ``meta``.

    Config, PWM map, layout, critics and temperature stay the source's: a fine-tuned actor
    (``scripts/train_apg.py``) that a later stage can start from as it would from the source.
    ``config``: store this AgentConfig instead (e.g. a boosted ``pwm_map``, another
    ``observation.position_clip``); its observation layout must be the source's but for the
    clip (which saturates the position error the actor reads, the same values within it).
    """
    data, old = _load(source, ACTOR_FORMAT)
    data = dict(data, actor=copy.deepcopy(actor.state_dict()), meta=json.dumps(meta or {}))
    if config is not None:
        if scaling_id(config.observation) != scaling_id(old.observation):
            raise CheckpointError(f'{source}: a replaced config must keep the observation '
                                  'layout (all but observation.position_clip)')
        data['config'] = to_json(config)
        data['layout_id'] = layout_id(config.observation)
    return _atomic_save(data, path)


def average_actors(paths):
    """Average the actors at ``paths`` into one: a uniform model soup, the mean of each weight.

    Returns (actor in eval mode, AgentConfig, PwmMap params, meta dict), all but the weights
    the first checkpoint's. Averaging weights only makes sense for actors fine-tuned from one
    start, whose weights stay in one basin (Wortsman et al. 2022, "Model soups"); here the
    actors must at least fly alike but for their weights: the same config (the trainer's
    bookkeeping section aside), PWM map and observation layout. A checkpoint that differs is
    refused with a :class:`CheckpointError` naming it and what differs.
    """
    paths = list(paths)
    if len(paths) < 2:
        raise CheckpointError(f'a soup takes at least two actor checkpoints, got {len(paths)}')
    loaded = [load_actor(p) for p in paths]
    first, config, pwm, meta = loaded[0]
    layout = layout_id(config.observation)
    for path, (_, cfg, pwm_i, _) in zip(paths[1:], loaded[1:]):
        differ = [f.name for f in fields(AgentConfig) if f.name != 'trainer'
                  and getattr(cfg, f.name) != getattr(config, f.name)]
        if layout_id(cfg.observation) != layout:
            differ.append('observation layout')
        if tuple(pwm_i) != tuple(pwm):
            differ.append('PWM map parameters')
        if differ:
            raise CheckpointError(f'{path}: cannot be averaged with {paths[0]}: they '
                                  f'differ in {", ".join(differ)}')
    states = [a.state_dict() for a, _, _, _ in loaded]
    soup = copy.deepcopy(first)
    soup.load_state_dict({k: torch.stack([s[k] for s in states]).mean(dim=0)
                          for k in states[0]})
    soup.eval()
    return soup, config, pwm, meta


def load_start(path):
    """Read what ``trainer.init_from`` starts from: (AgentConfig, weights dict, meta dict).

    Accepts an actor checkpoint (packaged names included) or a trainer checkpoint. ``weights``
    holds ``actor`` and, when stored, ``q``, ``q_target`` and ``log_alpha``; ``meta`` holds
    ``obs_mean`` (the mean observation of the run's replay) when known.
    """
    data, config = _load(path, (ACTOR_FORMAT, TRAINER_FORMAT))
    try:
        if data['format'] == ACTOR_FORMAT:
            weights = {'actor': data['actor'], **data.get('critics', {})}
            meta = json.loads(data.get('meta', '{}'))
        else:
            mods = data['modules']
            weights = {k: mods[k] for k in ('actor', 'q', 'q_target') if k in mods}
            meta = {'env_steps': int(data['counters']['env_steps'])}
            obs = data['replay'].get('obs')
            if obs is not None and len(obs):
                meta['obs_mean'] = obs.double().mean(0).tolist()
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f'{path}: incomplete checkpoint ({type(exc).__name__}: '
                              f'{exc})') from None
    if 'log_alpha' in data:
        weights['log_alpha'] = data['log_alpha']
    return config, weights, meta


def load_actor(path, expected_layout=None):
    """Return (actor in eval mode, AgentConfig, PwmMap params (low, mid, high), meta dict).

    ``expected_layout``: the caller's layout id; a different one is refused.
    """
    data, config = _load(path, ACTOR_FORMAT)
    if expected_layout is not None and data['layout_id'] != expected_layout:
        raise CheckpointError(f'{path}: observation layout {data["layout_id"]!r} differs from '
                              f'the expected {expected_layout!r}')
    c = config.sac
    actor = Actor(OBS_DIM, 4, c.policy_hidden, c.policy_activation)
    try:
        actor.load_state_dict(data['actor'])
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f'{path}: actor weights do not fit the stored config: '
                              f'{str(exc).splitlines()[0]}') from None
    actor.eval()
    return actor, config, tuple(data['pwm']), json.loads(data.get('meta', '{}'))


def save_trainer(path, learner, extra=None):
    """Write the full trainer state of a :class:`uav_agent.learner.Learner` for resume."""
    sac = learner.sac
    data = _header(TRAINER_FORMAT, learner.config)
    data['modules'] = {name: m.state_dict() for name, m in sac.modules().items()}
    data['log_alpha'] = sac.log_alpha.detach().clone()
    data['updates'] = sac.updates
    data['replay'] = learner.buffer.state_dict()
    data['counters'] = {'env_steps': learner.env_steps, 'episodes': learner.episodes,
                        'wall_s': float(learner.elapsed_s()),
                        'update_credit': float(learner._update_credit)}
    data['rng'] = {'numpy': json.dumps(learner.np_rng.bit_generator.state),
                   'replay': json.dumps(learner.buffer.rng.bit_generator.state),
                   'torch': learner.torch_gen.get_state()}
    if learner.demos is not None:
        data['rng']['demos'] = json.dumps(learner.demos.rng.bit_generator.state)
        data['demos_sha256'] = learner.demos_sha256
    data['extra'] = json.dumps(extra or {})
    return _atomic_save(data, path)


def load_trainer(path, learner_factory):
    """Rebuild a Learner from a trainer checkpoint: ``learner_factory(config) -> Learner``.

    Returns (learner, extra dict).
    """
    data, config = _load(path, TRAINER_FORMAT)
    learner = learner_factory(config)
    sac = learner.sac
    try:
        for name, module in sac.modules().items():
            module.load_state_dict(data['modules'][name])
        with torch.no_grad():
            sac.log_alpha.copy_(data['log_alpha'])
        sac.updates = int(data['updates'])
        learner.buffer.load_state_dict(data['replay'])
        c = data['counters']
        learner.env_steps = int(c['env_steps'])
        learner.episodes = int(c['episodes'])
        learner.wall_s = float(c['wall_s'])
        learner._update_credit = float(c['update_credit'])
        learner.started_from = config.trainer.init_from   # no random warm-up after a resume
        learner.np_rng.bit_generator.state = json.loads(data['rng']['numpy'])
        learner.buffer.rng.bit_generator.state = json.loads(data['rng']['replay'])
        learner.torch_gen.set_state(data['rng']['torch'])
        if learner.demos is not None and 'demos' in data['rng']:
            learner.demos.rng.bit_generator.state = json.loads(data['rng']['demos'])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise CheckpointError(f'{path}: trainer state does not fit its config: '
                              f'{type(exc).__name__}: {str(exc).splitlines()[0][:200]}') from None
    if learner.demos is not None and data.get('demos_sha256') not in (None,
                                                                      learner.demos_sha256):
        raise CheckpointError(f'{path}: sac.demos {config.sac.demos} is not the file this run '
                              'began with (its sha256 differs): restore that file to resume')
    return learner, json.loads(data.get('extra', '{}'))
