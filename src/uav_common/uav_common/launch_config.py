"""Launch files in the standard ``ros2 launch`` YAML form, parsed into typed config. Pure Python.

The same file runs with ``ros2 launch`` on a ROS 2 install and with the project's launcher
(:mod:`uav_common.launcher`) where the PyPI wheels bring no ``launch`` package. The launcher
runs this subset of the launch / launch_ros frontend tags; every other tag or attribute is
refused with its name, as ``ros2 launch`` refuses keys it does not parse::

    launch:
      - arg: {name: namespace, default: uav, description: vehicle namespace}
      - let: {name: cfg, value: $(find-pkg-share uav_sim)/config}
      - set_parameter: {name: use_sim_time, value: 'true'}   # text; every node after it
      - node:
          pkg: uav_sim                  # required
          exec: sim_node                # required: <prefix>/lib/<pkg>/<exec>, as ros2 run
          name: sim                     # node name (__node remap); log prefix
          namespace: $(var namespace)   # __ns remap
          param:                        # in order, later ones win
            - from: $(find-pkg-share uav_sim)/config/sim_sc0.yaml
            - {name: mode, value: lockstep}
            - {name: group, param: [{name: sub, value: 1}]}      # group.sub
          remap: [{from: motors/command, to: cmd}]
          env: [{name: KEY, value: text}]
          args: --flag value            # before --ros-args
          ros_args: --log-level debug   # after --ros-args
          exec_name: sim_proc           # log prefix instead of the name
          output: screen                # screen | log | both (every line is shown)
          on_exit: shutdown             # its exit ends the launch (its code if not 0)
          sigterm_timeout: '5.0'        # [s] SIGINT -> SIGTERM at shutdown
          sigkill_timeout: '5.0'        # [s] SIGTERM -> SIGKILL

Substitutions in any text value: ``$(var NAME)`` (an ``arg`` or ``let``), ``$(find-pkg-share
PKG)``, ``$(find-pkg-prefix PKG)``, ``$(env NAME [DEFAULT])``, ``$(dirname)`` (the launch
file's folder). A relative ``param.from`` path is taken from the current directory, as
``ros2 launch`` does. A node without ``on_exit`` may die and the launch goes on (the launcher
logs it); the launch ends when every node has exited. A malformed file raises
:class:`LaunchConfigError`, one line naming the file and the key.
"""
from dataclasses import dataclass
import os
from pathlib import Path
import re
import shlex

import yaml

from uav_common import yaml_strict

_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_NS_RE = re.compile(r'^/?([A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*)?$')
_SUBST_RE = re.compile(r'\$\(([^()]*)\)')

#: attributes of each tag the launcher runs (from the parse() of launch / launch_ros actions)
TAG_KEYS = {
    'arg': ({'name'}, {'default', 'description'}),
    'let': ({'name', 'value'}, set()),
    'set_parameter': ({'name', 'value'}, set()),
    'node': ({'exec'}, {'pkg', 'name', 'namespace', 'param', 'remap', 'env', 'args', 'ros_args',
                        'exec_name', 'output', 'on_exit', 'sigterm_timeout', 'sigkill_timeout'}),
}
#: standard tags and node attributes that ros2 launch knows but the launcher does not run
UNSUPPORTED = {'group', 'include', 'push-ros-namespace', 'push_ros_namespace', 'timer',
               'executable', 'set_env', 'unset_env', 'append_env', 'log', 'shutdown',
               'respawn', 'respawn_delay', 'respawn_max_retries', 'launch-prefix', 'cwd',
               'shell', 'emulate_tty', 'if', 'unless', 'node-name', 'reset', 'reset_env'}
DEFAULT_SIGTERM_TIMEOUT_S = 5.0
"""ros2 launch's default grace between SIGINT and SIGTERM [s]."""
DEFAULT_SIGKILL_TIMEOUT_S = 5.0
"""ros2 launch's default grace between SIGTERM and SIGKILL [s]."""


class LaunchConfigError(ValueError):
    """A launch file that cannot be used; the message names file and key."""


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph."""

    name: str
    """Node name (``__node`` remap)."""
    package: str
    """ament package that installs the executable."""
    executable: str
    """Executable under ``<prefix>/lib/<package>/``, as ``ros2 run`` finds it."""
    namespace: str
    """Namespace (``__ns`` remap), absolute, e.g. ``/uav``; ``/`` for none."""
    parameters: tuple = ()
    """In file order: ('file', path) for ``--params-file`` and ('param', name, value) for
    ``-p name:=value``; later ones win, as with ros2 launch."""
    remappings: tuple = ()
    """(from, to) name remaps (``-r from:=to``)."""
    arguments: tuple = ()
    """Extra command-line arguments before ``--ros-args``."""
    ros_arguments: tuple = ()
    """Extra ROS arguments after ``--ros-args``."""
    shutdown_on_exit: bool = False
    """``on_exit: shutdown``: its exit ends the launch (with code 1 if it exited non-zero)."""
    sigterm_timeout: float = DEFAULT_SIGTERM_TIMEOUT_S
    """[s] from SIGINT to SIGTERM when the launch stops."""
    sigkill_timeout: float = DEFAULT_SIGKILL_TIMEOUT_S
    """[s] from SIGTERM to SIGKILL."""
    env: tuple = ()
    """(key, value) environment additions."""
    label: str = ''
    """Log prefix (``exec_name``, else the node name)."""


@dataclass(frozen=True)
class LaunchSpec:
    """A whole graph."""

    source: str
    """File the spec came from (for messages)."""
    nodes: tuple
    """The :class:`NodeSpec` of each process, in start order."""
    arguments: tuple = ()
    """(name, value) of the launch arguments as used."""


def _err(source, key, msg):
    return LaunchConfigError(f'{source}: {key}: {msg}')


def format_value(value):
    """Format a parameter value as ``-p name:=value`` expects (YAML flow style)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float, str)):
        return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()
    if isinstance(value, list):
        return yaml.safe_dump(value, default_flow_style=True).strip()
    raise TypeError(type(value).__name__)


class _Context:
    """Launch configurations (args, lets) and the substitution rules."""

    def __init__(self, source, path):
        self.source = source
        self.dirname = str(Path(path).parent.resolve()) if path else os.getcwd()
        self.vars = {}

    def text(self, value, where):
        """Apply the substitutions to ``value`` (non-text values pass unchanged)."""
        if not isinstance(value, str):
            return value
        if '$(' in _SUBST_RE.sub('', value):
            raise _err(self.source, where, f'nested or unclosed substitution in {value!r}')
        return _SUBST_RE.sub(lambda m: self._one(m.group(1).split(), where), value)

    def _one(self, words, where):
        if not words:
            raise _err(self.source, where, 'empty substitution $()')
        kind, rest = words[0], words[1:]
        if kind == 'var' and len(rest) == 1:
            if rest[0] not in self.vars:
                raise _err(self.source, where, f'$(var {rest[0]}): no arg or let of that name')
            return self.vars[rest[0]]
        if kind in ('find-pkg-share', 'find-pkg-prefix') and len(rest) == 1:
            from ament_index_python.packages import (get_package_prefix,
                                                     get_package_share_directory,
                                                     PackageNotFoundError)
            try:
                return (get_package_share_directory if kind == 'find-pkg-share'
                        else get_package_prefix)(rest[0])
            except PackageNotFoundError:
                raise _err(self.source, where, f'$({kind} {rest[0]}): package not found in '
                           'the ament index (AMENT_PREFIX_PATH)') from None
        if kind == 'env' and len(rest) in (1, 2):
            value = os.environ.get(rest[0], rest[1] if len(rest) == 2 else None)
            if value is None:
                raise _err(self.source, where, f'$(env {rest[0]}): not set and no default')
            return value
        if kind == 'dirname' and not rest:
            return self.dirname
        raise _err(self.source, where, f'unsupported substitution $({" ".join(words)}); '
                   'the launcher knows var, find-pkg-share, find-pkg-prefix, env, dirname')


def _check_keys(source, where, tag, body):
    if not isinstance(body, dict):
        raise _err(source, where, f'{tag}: expected a mapping, got {type(body).__name__}')
    required, optional = TAG_KEYS[tag]
    for key in body:
        if key in UNSUPPORTED:
            raise _err(source, f'{where}.{key}', 'a ros2 launch attribute the project\'s '
                       'launcher does not run')
        if key not in required | optional:
            raise _err(source, f'{where}.{key}', f'unknown key of {tag}; allowed: '
                       f'{sorted(required | optional)}')
    for key in sorted(required):
        if key not in body:
            raise _err(source, f'{where}.{key}', f'required key of {tag} is missing')


def _string(source, where, value, ctx=None):
    if not isinstance(value, str) or not value:
        raise _err(source, where, f'expected a non-empty string, got {value!r}')
    return ctx.text(value, where) if ctx is not None else value


def _timeout(source, where, value):
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = -1.0
    if isinstance(value, bool) or not isinstance(value, (float, str)) or not out >= 0.0:
        raise _err(source, where, f'expected a number >= 0 as text or float, got {value!r}')
    return out


def _params(source, where, entries, ctx, prefix=''):
    """Turn the node's ``param`` list into (('file', path) | ('param', name, value)) tuples."""
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise _err(source, where, 'expected a list of mappings (name/value or from)')
    out = []
    for j, entry in enumerate(entries):
        w = f'{where}[{j}]'
        if 'from' in entry:
            if set(entry) - {'from'} or prefix:
                raise _err(source, w, 'a from entry takes only from (a parameter file)')
            text = _string(source, f'{w}.from', entry['from'], ctx)
            path = Path(os.path.expanduser(text))
            if not path.is_file():
                raise _err(source, f'{w}.from', f'file not found: {text}')
            out.append(('file', str(path.resolve())))
            continue
        extra = set(entry) - {'name', 'value', 'param', 'type'}
        if extra:
            raise _err(source, f'{w}.{sorted(extra)[0]}', 'unknown key of param; allowed: '
                       "['from', 'name', 'param', 'type', 'value']")
        name = prefix + _string(source, f'{w}.name', entry.get('name'), ctx)
        if 'param' in entry:
            out.extend(_params(source, f'{w}.param', entry['param'], ctx, prefix=name + '.'))
            continue
        if 'value' not in entry:
            raise _err(source, f'{w}.value', f'param {name} has neither value nor param')
        value = entry['value']
        value = [ctx.text(v, w) for v in value] if isinstance(value, list) else \
            ctx.text(value, f'{w}.value')
        try:
            out.append(('param', name, format_value(value)))
        except TypeError as exc:
            raise _err(source, f'{w}.value', f'unsupported value type {exc}') from None
    return tuple(out)


def _pairs(source, where, entries, a, b, ctx):
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise _err(source, where, f'expected a list of {{{a}: ..., {b}: ...}}')
    out = []
    for j, entry in enumerate(entries):
        if set(entry) != {a, b}:
            raise _err(source, f'{where}[{j}]', f'expected exactly the keys {a} and {b}')
        out.append((_string(source, f'{where}[{j}].{a}', entry[a], ctx),
                    ctx.text(str(entry[b]) if not isinstance(entry[b], str) else entry[b],
                             f'{where}[{j}].{b}')))
    return tuple(out)


def _node(source, where, body, ctx, common):
    _check_keys(source, where, 'node', body)
    package = _string(source, f'{where}.pkg', body.get('pkg'), ctx)
    executable = _string(source, f'{where}.exec', body['exec'], ctx)
    name = _string(source, f'{where}.name', body.get('name', executable), ctx)
    if not _NAME_RE.match(name):
        raise _err(source, f'{where}.name', f'invalid node name {name!r}')
    ns = ctx.text(body.get('namespace', ''), f'{where}.namespace')
    if not isinstance(ns, str) or not _NS_RE.match(ns):
        raise _err(source, f'{where}.namespace', f'invalid namespace {ns!r}')
    on_exit = body.get('on_exit')
    if on_exit not in (None, 'shutdown'):
        raise _err(source, f'{where}.on_exit', f'expected shutdown (the only on_exit action '
                   f'of the YAML form), got {on_exit!r}')
    output = body.get('output', 'screen')
    if output not in ('screen', 'log', 'both'):
        raise _err(source, f'{where}.output', f'expected screen, log or both, got {output!r}')
    args = [] if 'args' not in body else shlex.split(
        _string(source, f'{where}.args', body['args'], ctx))
    ros_args = [] if 'ros_args' not in body else shlex.split(
        _string(source, f'{where}.ros_args', body['ros_args'], ctx))
    label = _string(source, f'{where}.exec_name', body.get('exec_name', name), ctx)
    return NodeSpec(
        name=name, package=package, executable=executable, namespace='/' + ns.strip('/'),
        parameters=tuple(common) + _params(source, f'{where}.param', body.get('param', []),
                                           ctx),
        remappings=_pairs(source, f'{where}.remap', body.get('remap', []), 'from', 'to', ctx),
        env=_pairs(source, f'{where}.env', body.get('env', []), 'name', 'value', ctx),
        arguments=tuple(args), ros_arguments=tuple(ros_args),
        shutdown_on_exit=on_exit == 'shutdown',
        sigterm_timeout=_timeout(source, f'{where}.sigterm_timeout',
                                 body.get('sigterm_timeout', DEFAULT_SIGTERM_TIMEOUT_S)),
        sigkill_timeout=_timeout(source, f'{where}.sigkill_timeout',
                                 body.get('sigkill_timeout', DEFAULT_SIGKILL_TIMEOUT_S)),
        label=label)


def parse_launch(data, source='<string>', path=None, arguments=()):
    """Validate a loaded launch YAML mapping; returns a :class:`LaunchSpec`.

    ``path``: the file (for ``$(dirname)``); ``arguments``: (name, value) pairs given on the
    command line (``name:=value``), each must be a declared ``arg``.
    """
    if not isinstance(data, dict) or set(data) != {'launch'}:
        got = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise _err(source, '<top>', f'expected one root key launch (a list of actions), got '
                   f'{got}')
    actions = data['launch']
    if not isinstance(actions, list) or not actions:
        raise _err(source, 'launch', 'must be a non-empty list of actions')
    ctx = _Context(source, path)
    given = dict(arguments)
    declared, used, specs, common, names = set(), [], [], [], set()
    for i, action in enumerate(actions):
        where = f'launch[{i}]'
        if not isinstance(action, dict) or len(action) != 1:
            raise _err(source, where, 'each action is a mapping with one key (its tag)')
        (tag, body), = action.items()
        if tag in UNSUPPORTED:
            raise _err(source, f'{where}.{tag}', 'a ros2 launch action the project\'s launcher '
                       f'does not run; supported: {sorted(TAG_KEYS)}')
        if tag not in TAG_KEYS:
            raise _err(source, f'{where}.{tag}', f'unknown action; supported: {sorted(TAG_KEYS)}')
        _check_keys(source, f'{where}.{tag}', tag, body)
        w = f'{where}.{tag}'
        if tag == 'arg':
            name = _string(source, f'{w}.name', body['name'])
            declared.add(name)
            if name in given:
                value = given[name]
            elif 'default' in body:
                value = ctx.text(str(body['default']) if not isinstance(body['default'], str)
                                 else body['default'], f'{w}.default')
            else:
                raise _err(source, f'{w}.name', f'launch argument {name} has no default: give '
                           f'{name}:=<value>')
            ctx.vars[name] = value
            used.append((name, value))
        elif tag == 'let':
            ctx.vars[_string(source, f'{w}.name', body['name'])] = ctx.text(
                _string(source, f'{w}.value', body['value']), f'{w}.value')
        elif tag == 'set_parameter':
            if not isinstance(body['value'], str):
                raise _err(source, f'{w}.value', 'expected text (ros2 launch reads the value '
                           f"as a YAML string, e.g. 'true'), got {body['value']!r}")
            value = ctx.text(body['value'], f'{w}.value')
            try:
                parsed = yaml.safe_load(value) if value else ''
                text = format_value(parsed if not isinstance(parsed, dict) else value)
            except (yaml.YAMLError, TypeError):
                raise _err(source, f'{w}.value', f'{value!r} is not a parameter value (bool, '
                           'number, text or list)') from None
            common.append(('param', _string(source, f'{w}.name', body['name'], ctx), text))
        else:
            spec = _node(source, w, body, ctx, common)
            key = (spec.namespace, spec.name)
            if key in names:
                raise _err(source, f'{w}.name', f'duplicate node {spec.namespace}/{spec.name}')
            names.add(key)
            specs.append(spec)
    unknown = sorted(set(given) - declared)
    if unknown:
        raise _err(source, 'arguments', f'{unknown[0]}:= is not a declared arg of this file; '
                   f'declared: {sorted(declared)}')
    if not specs:
        raise _err(source, 'launch', 'no node to launch')
    return LaunchSpec(source=source, nodes=tuple(specs), arguments=tuple(used))


def read_launch_yaml(path):
    """Return the raw mapping of a launch file (strict YAML: duplicate keys refused)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LaunchConfigError(f'{path}: cannot read: {exc.strerror}') from None
    try:
        return yaml_strict.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'line {mark.line + 1}' if mark is not None else '<yaml>'
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise LaunchConfigError(f'{path}: {where}: malformed YAML: {problem}') from None


def load_launch(path, arguments=()):
    """Read and validate a launch YAML file; errors name the file (and line for YAML syntax)."""
    return parse_launch(read_launch_yaml(path), source=str(path), path=path,
                        arguments=arguments)


def find_launch_file(package, name):
    """Find ``FILE`` of ``ros2 launch PKG FILE``: the one file of that name under ``share/PKG``.

    As ros2 launch finds it: any folder of the share directory; found twice is an error.
    """
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError:
        raise LaunchConfigError(f'package {package!r} not found in the ament index') from None
    found = sorted(p for p in share.rglob(name) if p.is_file())
    if not found:
        raise LaunchConfigError(f'no file {name!r} in the share directory of {package} '
                                f'({share})')
    if len(found) > 1:
        raise LaunchConfigError(f'{name!r} is in {len(found)} places under {share}: '
                                f'{[str(p) for p in found]}')
    return found[0]


def node_entries(data):
    """Return the ``node`` bodies of a raw launch mapping (for tools that edit a graph file)."""
    return [a['node'] for a in data.get('launch', []) if isinstance(a, dict) and 'node' in a]
