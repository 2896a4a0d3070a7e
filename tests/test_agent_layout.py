"""The agent's two floors (uav_agent/ros/ imports rclpy, the core below never does) and an
import graph without cycles, read from the sources (AST), so the rule cannot drift."""
import ast

from conftest import ROOT

PKG = ROOT / 'src' / 'uav_agent' / 'uav_agent'
#: the one core module allowed to reach the ROS floor: the ``evaluate`` executable, lazily and
#: only for ``--graph``
LAZY_ROS_ALLOWED = {'uav_agent.evaluation.cli'}


def _modules():
    out = {}
    for path in PKG.rglob('*.py'):
        rel = path.relative_to(PKG.parent).with_suffix('')
        name = '.'.join(rel.parts[:-1] if rel.name == '__init__' else rel.parts)
        out[name] = ast.parse(path.read_text(), filename=str(path))
    return out


def _imports(tree, top_level_only):
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    for node in nodes:
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module
            yield from (f'{node.module}.{a.name}' for a in node.names)


def test_no_rclpy_outside_the_ros_floor():
    offenders = {}
    for name, tree in _modules().items():
        if name.startswith('uav_agent.ros'):
            continue
        for mod in _imports(tree, top_level_only=False):
            ros = mod.split('.')[0] == 'rclpy' or mod.split('.')[0] == 'rcl_interfaces' or \
                mod.startswith('uav_agent.ros')
            if ros and not (name in LAZY_ROS_ALLOWED and mod.startswith('uav_agent.ros')):
                offenders.setdefault(name, set()).add(mod)
    assert not offenders, offenders


def test_no_module_imports_an_executable():
    executables = {'uav_agent.ros.trainer_node', 'uav_agent.ros.policy_node',
                   'uav_agent.ros.pid_node', 'uav_agent.evaluation.cli'}
    offenders = {name: sorted(set(_imports(tree, False)) & executables)
                 for name, tree in _modules().items()}
    assert not {k: v for k, v in offenders.items() if v}, offenders


def test_the_import_graph_has_no_cycle():
    mods = _modules()
    graph = {name: {m for m in _imports(tree, top_level_only=False) if m in mods and m != name}
             for name, tree in mods.items()}
    state = {}

    def visit(node, path):
        state[node] = 'open'
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 'open':
                raise AssertionError(f'import cycle: {" -> ".join(path + [node, nxt])}')
            if nxt not in state:
                visit(nxt, path + [node])
        state[node] = 'done'
    for name in sorted(graph):
        if name not in state:
            visit(name, [])
    assert 'uav_agent.ros.graph' in graph and 'uav_agent.ros.realtime' in graph
