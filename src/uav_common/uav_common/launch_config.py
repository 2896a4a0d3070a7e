"""Launch files: a YAML list of nodes, parsed into typed, validated config. Pure Python.

Format (every key but ``nodes[*].package`` and ``nodes[*].executable`` optional)::

    namespace: uav                  # default namespace of every node
    shutdown_timeout: 5.0           # [s] SIGINT -> wait this long -> SIGKILL
    parameters:                     # ROS parameters given to every node (-p name:=value)
      use_sim_time: true
    nodes:
      - name: sim                   # node name (default: executable); log prefix
        package: uav_sim
        executable: sim_node
        parameters: [config/sim.yaml, {rate: 20}]  # files (relative to the launch file or
                                                   # $UAV_WS) and inline dicts
        namespace: uav              # overrides the top-level namespace
        remappings: {motors/command: cmd}
        arguments: []               # extra argv before --ros-args
        required: true              # its death stops the graph with a non-zero exit
        exit_on_finish: false       # its clean exit (0) ends the whole launch with 0
        env: {KEY: value}

A malformed file raises :class:`LaunchConfigError` whose message is one line naming the file and
the key.
"""
from dataclasses import dataclass
import os
from pathlib import Path
import re

import yaml

from uav_common import yaml_strict

_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_NS_RE = re.compile(r'^/?([A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*)?$')


class LaunchConfigError(ValueError):
    """A launch file that cannot be used; the message names file and key."""


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph."""

    name: str
    """Node name (``__node`` remap) and log prefix."""
    package: str
    """ament package that installs the executable."""
    executable: str
    """Executable under ``<prefix>/lib/<package>/``, as ``ros2 run`` finds it."""
    namespace: str
    """Namespace (``__ns`` remap), absolute, e.g. ``/uav``; ``/`` for none."""
    parameter_files: tuple = ()
    """Absolute paths of ROS parameter YAML files (``--params-file``)."""
    parameters: tuple = ()
    """(name, value) pairs passed as ``-p name:=value``; later ones win."""
    remappings: tuple = ()
    """(from, to) name remaps (``-r from:=to``)."""
    arguments: tuple = ()
    """Extra command-line arguments before ``--ros-args``."""
    required: bool = True
    """If it dies (or exits non-zero) the launch stops the rest and exits non-zero."""
    exit_on_finish: bool = False
    """If it exits 0 the launch stops the rest and exits 0 (e.g. a trainer that finished)."""
    env: tuple = ()
    """(key, value) environment additions."""


@dataclass(frozen=True)
class LaunchSpec:
    """A whole graph."""

    source: str
    """File the spec came from (for messages)."""
    nodes: tuple
    """The :class:`NodeSpec` of each process, in start order."""
    shutdown_timeout: float = 5.0
    """[s] grace period between SIGINT and SIGKILL."""


def _err(source, key, msg):
    return LaunchConfigError(f'{source}: {key}: {msg}')


def _format_value(value):
    """Format a parameter value as ``ros2 -p`` expects (YAML flow style)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float, str)):
        return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()
    if isinstance(value, list):
        return yaml.safe_dump(value, default_flow_style=True).strip()
    raise TypeError(type(value).__name__)


def _find_file(path_text, base_dirs, package=None):
    """Find a parameter file; None if it is nowhere.

    Absolute, else beside the launch file (and the other ``base_dirs``), else, named without a
    directory, in the node's installed ``share/<package>/config/``.
    """
    p = Path(os.path.expandvars(os.path.expanduser(path_text)))
    if p.is_absolute():
        return p if p.is_file() else None
    for base in base_dirs:
        cand = Path(base) / p
        if cand.is_file():
            return cand.resolve()
    if package and len(p.parts) == 1:
        try:
            from ament_index_python.packages import (get_package_share_directory,
                                                     PackageNotFoundError)
        except ImportError:
            return None
        try:
            cand = Path(get_package_share_directory(package)) / 'config' / p
        except PackageNotFoundError:
            return None
        if cand.is_file():
            return cand.resolve()
    return None


def parse_launch(data, source='<string>', base_dirs=()):
    """Validate an already-loaded YAML mapping and return a :class:`LaunchSpec`."""
    if not isinstance(data, dict):
        raise _err(source, '<top>', f'expected a mapping, got {type(data).__name__}')
    allowed = {'namespace', 'shutdown_timeout', 'parameters', 'nodes'}
    for key in data:
        if key not in allowed:
            raise _err(source, key, f'unknown key; allowed: {sorted(allowed)}')
    top_ns = data.get('namespace', '')
    if not isinstance(top_ns, str) or not _NS_RE.match(top_ns):
        raise _err(source, 'namespace', f'invalid namespace {top_ns!r}')
    timeout = data.get('shutdown_timeout', 5.0)
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or timeout <= 0:
        raise _err(source, 'shutdown_timeout', f'must be a positive number, got {timeout!r}')
    common = data.get('parameters', {}) or {}
    if not isinstance(common, dict):
        raise _err(source, 'parameters', 'must be a mapping of parameter name to value')
    nodes = data.get('nodes')
    if not isinstance(nodes, list) or not nodes:
        raise _err(source, 'nodes', 'must be a non-empty list of nodes')
    specs = []
    names = set()
    node_keys = {'name', 'package', 'executable', 'parameters', 'namespace', 'remappings',
                 'arguments', 'required', 'exit_on_finish', 'env'}
    for i, node in enumerate(nodes):
        where = f'nodes[{i}]'
        if not isinstance(node, dict):
            raise _err(source, where, 'must be a mapping')
        for key in node:
            if key not in node_keys:
                raise _err(source, f'{where}.{key}', f'unknown key; allowed: {sorted(node_keys)}')
        for key in ('package', 'executable'):
            if not isinstance(node.get(key), str) or not node.get(key):
                raise _err(source, f'{where}.{key}', 'required string is missing')
        name = node.get('name', node['executable'])
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise _err(source, f'{where}.name', f'invalid node name {name!r}')
        if name in names:
            raise _err(source, f'{where}.name', f'duplicate node name {name!r}')
        names.add(name)
        ns = node.get('namespace', top_ns)
        if not isinstance(ns, str) or not _NS_RE.match(ns):
            raise _err(source, f'{where}.namespace', f'invalid namespace {ns!r}')
        ns = '/' + ns.strip('/')
        params_in = node.get('parameters', [])
        if isinstance(params_in, (str, dict)):
            params_in = [params_in]
        if not isinstance(params_in, list):
            raise _err(source, f'{where}.parameters', 'must be a file, a mapping or a list')
        files, pairs = [], [(k, v) for k, v in common.items()]
        for j, entry in enumerate(params_in):
            if isinstance(entry, str):
                found = _find_file(entry, base_dirs, package=node.get('package'))
                if found is None:
                    raise _err(source, f'{where}.parameters[{j}]', f'file not found: {entry}')
                files.append(str(found))
            elif isinstance(entry, dict):
                pairs.extend(entry.items())
            else:
                raise _err(source, f'{where}.parameters[{j}]', 'must be a file path or mapping')
        param_pairs = []
        for k, v in pairs:
            try:
                param_pairs.append((str(k), _format_value(v)))
            except TypeError as exc:
                raise _err(source, f'{where}.parameters.{k}',
                           f'unsupported value type {exc}') from None
        remaps = node.get('remappings', {}) or {}
        if not isinstance(remaps, dict):
            raise _err(source, f'{where}.remappings', 'must be a mapping from: to')
        args = node.get('arguments', []) or []
        if not isinstance(args, list) or not all(isinstance(a, (str, int, float)) for a in args):
            raise _err(source, f'{where}.arguments', 'must be a list of strings')
        env = node.get('env', {}) or {}
        if not isinstance(env, dict):
            raise _err(source, f'{where}.env', 'must be a mapping')
        for flag in ('required', 'exit_on_finish'):
            if flag in node and not isinstance(node[flag], bool):
                raise _err(source, f'{where}.{flag}', f'must be true or false, got {node[flag]!r}')
        specs.append(NodeSpec(
            name=name, package=node['package'], executable=node['executable'], namespace=ns,
            parameter_files=tuple(files), parameters=tuple(param_pairs),
            remappings=tuple((str(a), str(b)) for a, b in remaps.items()),
            arguments=tuple(str(a) for a in args), required=node.get('required', True),
            exit_on_finish=node.get('exit_on_finish', False),
            env=tuple((str(a), str(b)) for a, b in env.items())))
    return LaunchSpec(source=source, nodes=tuple(specs), shutdown_timeout=float(timeout))


def load_launch(path):
    """Read and validate a launch YAML file; errors name the file (and line for YAML syntax)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LaunchConfigError(f'{path}: cannot read: {exc.strerror}') from None
    try:
        data = yaml_strict.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'line {mark.line + 1}' if mark is not None else '<yaml>'
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise LaunchConfigError(f'{path}: {where}: malformed YAML: {problem}') from None
    base_dirs = [path.parent.resolve()]
    if os.environ.get('UAV_WS'):
        base_dirs.append(os.environ['UAV_WS'])
    base_dirs.append(os.getcwd())
    return parse_launch(data, source=str(path), base_dirs=base_dirs)
