"""The parameter overrides a command line gives one node, read from the ROS arguments. Pure.

rclpy keeps the overrides it parsed in a private attribute; the check that every node refuses
unknown parameters (:func:`uav_common.node_main.reject_unknown_parameters`) reads them here
instead, from the same arguments rcl reads: ``-p/--param NAME:=VALUE`` and ``--params-file
FILE`` inside ``--ros-args`` sections. A parameter file applies its ``/**`` entries and those
whose node key matches the node's fully qualified name (rcl's wildcards: ``*`` one name,
``**`` any number; a key without a leading ``/`` is taken from the root).
"""
import re

import yaml

#: ROS options that take a value (skipped with it)
_WITH_VALUE = {'-r', '--remap', '-e', '--enclave', '--log-level', '--log-file-name',
               '--log-config-file'}


def _key_matches(key, fqn):
    key = key if key.startswith('/') else '/' + key
    parts = []
    for token in key.strip('/').split('/'):
        if token == '**':
            parts.append(r'(/[^/]+)*')
        else:
            parts.append('/' + re.escape(token).replace(r'\*', '[^/]+'))
    return re.fullmatch(''.join(parts), fqn) is not None


def _flatten(prefix, value, out):
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f'{prefix}{k}.', v, out)
    else:
        out.add(prefix[:-1])


def params_file_names(path, fqn):
    """Names of the parameters that the ROS parameter file ``path`` gives node ``fqn``."""
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    names = set()
    if not isinstance(data, dict):
        return names
    for key, body in data.items():
        if isinstance(body, dict) and _key_matches(str(key), fqn):
            _flatten('', body.get('ros__parameters') or {}, names)
    return names


def parameter_override_names(argv, fqn):
    """Names of every parameter that ``argv`` (a process's arguments) overrides for ``fqn``."""
    names, inside, i = set(), False, 0
    argv = list(argv or ())
    while i < len(argv):
        arg = str(argv[i])
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg in ('-p', '--param') and i + 1 < len(argv):
            i += 1
            names.add(str(argv[i]).split(':=', 1)[0])
        elif inside and arg == '--params-file' and i + 1 < len(argv):
            i += 1
            names |= params_file_names(argv[i], fqn)
        elif inside and arg in _WITH_VALUE:
            i += 1
        i += 1
    return names
