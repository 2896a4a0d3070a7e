"""The loopback DDS profile: a node binds sockets on 127.0.0.1 only (and without it 0.0.0.0);
the test run's private network namespace holds only lo."""
import os
from pathlib import Path
import time
import xml.etree.ElementTree as ET

import pytest

from conftest import PROFILE, ROOT

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def _socket_inodes(pid):
    inodes = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    return inodes


def _bound_addresses(pid):
    """(proto, local address hex, port) of every inet socket the process owns."""
    inodes = _socket_inodes(pid)
    found = []
    for proto in ('udp', 'udp6', 'tcp', 'tcp6'):
        for line in Path(f'/proc/{pid}/net/{proto}').read_text().splitlines()[1:]:
            cols = line.split()
            if cols[9] in inodes:
                addr, port = cols[1].split(':')
                found.append((proto, addr, int(port, 16)))
    return found


def test_profile_is_loopback_only():
    root = ET.parse(PROFILE).getroot()
    assert root.findall('.//f:useBuiltinTransports', NS)[0].text == 'false'
    types = [t.text for t in root.findall('.//f:transport_descriptor/f:type', NS)]
    assert sorted(types) == ['SHM', 'UDPv4']
    allowed = [a.text for a in root.findall('.//f:interfaceWhiteList/f:address', NS)]
    assert allowed == ['127.0.0.1']
    for tag in ('metatrafficUnicastLocatorList', 'initialPeersList'):
        addrs = [a.text for a in root.findall(f'.//f:{tag}//f:address', NS)]
        assert addrs == ['127.0.0.1'], tag
    assert not root.findall('.//f:metatrafficMulticastLocatorList', NS)


def test_environment_points_at_the_profile():
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(PROFILE)
    env_sh = (ROOT / 'env.sh').read_text()
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE=' in env_sh and 'fastdds_loopback.xml' in env_sh


def test_env_sh_sets_the_profile_and_domain_42_and_keeps_a_domain_already_set():
    """Sourcing env.sh in a fresh shell: the loopback profile, ROS_DOMAIN_ID 42 when none is
    set, and a domain the user set is kept (README, quick start)."""
    import subprocess
    script = (f'source {ROOT / "env.sh"} >/dev/null 2>&1; '
              'echo "$FASTRTPS_DEFAULT_PROFILES_FILE $ROS_DOMAIN_ID"')
    env = {k: v for k, v in os.environ.items() if k not in (
        'ROS_DOMAIN_ID', 'FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
        'UAV_DDS_PROFILE')}
    fresh = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True,
                           timeout=60)
    assert fresh.stdout.split() == [str(PROFILE), '42'], fresh.stdout + fresh.stderr
    kept = subprocess.run(['bash', '-c', script], env=dict(env, ROS_DOMAIN_ID='7'),
                          capture_output=True, text=True, timeout=60)
    assert kept.stdout.split() == [str(PROFILE), '7'], kept.stdout + kept.stderr


@pytest.mark.ros
def test_a_node_binds_only_loopback(spawn):
    talker = spawn([ROOT / 'install/uav_common/lib/uav_common/demo_talker'])
    talker.wait_line('published 1 commands', timeout=30)
    bound = _bound_addresses(talker.popen.pid)
    assert bound, 'the node opened no inet socket at all: is DDS running?'
    loopback = {'0100007F'}
    bad = [b for b in bound if b[1] not in loopback]
    assert not bad, f'sockets bound outside 127.0.0.1: {bad}'


NETNS = pytest.mark.skipif(not os.environ.get('UAV_IN_NETNS'),
                           reason='needs the private network namespace of make test')


@NETNS
def test_make_test_runs_in_a_network_namespace_holding_only_lo():
    """README: ``make test`` runs the suite inside a private network namespace holding only
    ``lo`` (scripts/run_tests.sh sets UAV_IN_NETNS there): no other interface, lo up."""
    links = [line.split(':')[0].strip()
             for line in Path('/proc/net/dev').read_text().splitlines()[2:]]
    assert links == ['lo'], links
    flags = int(Path('/sys/class/net/lo/flags').read_text(), 16)
    assert flags & 0x1, 'lo is down'


@pytest.mark.ros
@NETNS
def test_without_the_profile_the_same_node_binds_the_wildcard_address(spawn):
    """What the profile prevents (README: without it the same node binds 0.0.0.0): run only
    inside the private namespace, where a wildcard socket can reach nothing but ``lo``."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')}
    import subprocess
    proc = subprocess.Popen([str(ROOT / 'install/uav_common/lib/uav_common/demo_talker')],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in proc.stdout:
            if 'published 1 commands' in line:
                break
        bound = _bound_addresses(proc.pid)
    finally:
        proc.kill()
        proc.wait(10)
    assert any(addr == '00000000' for _, addr, _ in bound), bound


def test_the_run_has_a_domain_of_its_own_not_env_sh_s_42():
    """`make test` sources env.sh (ROS_DOMAIN_ID 42, the domain of graphs started by hand); the
    tests move to a domain of their own so that such a graph cannot publish into them."""
    import conftest
    assert os.environ['ROS_DOMAIN_ID'] == conftest.TEST_DOMAIN
    assert 1 <= int(conftest.TEST_DOMAIN) <= 99 and conftest.TEST_DOMAIN != '42'


def test_a_detached_process_a_test_starts_is_found_by_the_leak_sweep():
    """The sweep after each test finds processes by the run's mark in their environment, also
    ones that left the test's process group (what an orphaned node does)."""
    import subprocess
    import conftest
    proc = subprocess.Popen(['sleep', '60'], start_new_session=True)   # a session of its own
    try:
        deadline = time.monotonic() + 10
        while proc.pid not in conftest._marked_processes() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert 'sleep 60' in conftest._marked_processes().get(proc.pid, '')
        clean = subprocess.Popen(['sleep', '60'], env={'PATH': os.environ['PATH']})
        assert clean.pid not in conftest._marked_processes()
        clean.kill()
        clean.wait()
    finally:
        proc.kill()
        proc.wait()
    assert proc.pid not in conftest._marked_processes()


@pytest.mark.ros
@pytest.mark.parametrize('script', [
    'train.sh', 'curriculum.sh', 'run_tests.sh', 'standin_flight.py', 'sim_to_real.py',
    'soak.py', 'bench_sim.py', 'bench_bag.py', 'bench_agent.py', 'bench_encoder.py'])
def test_every_script_that_starts_dds_refuses_to_run_without_a_profile(script):
    """Each repo script that starts DDS participants, run without a profile in its
    environment (README, "DDS stays on loopback"), stops at once with code != 0 and names
    env.sh, before any node could bind 0.0.0.0."""
    import subprocess
    import sys
    from conftest import _NODE_SCRIPTS
    assert script in _NODE_SCRIPTS or script == 'run_tests.sh'
    args = {'bench_encoder.py': ['--node-pairs', '10'], 'run_tests.sh': ['--co', '-q']}
    env = {k: v for k, v in os.environ.items() if k not in (
        'FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE', 'UAV_IN_NETNS')}
    path = ROOT / 'scripts' / script
    cmd = (['bash', str(path)] if script.endswith('.sh') else [sys.executable, str(path)])
    res = subprocess.run(cmd + args.get(script, []), env=env, capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert res.returncode != 0, res.stdout + res.stderr
    assert 'source env.sh first' in res.stderr, res.stdout + res.stderr


def test_the_node_scripts_list_names_every_script_that_calls_require_profile():
    """The test guard's list of node-starting scripts and the scripts that check for a DDS
    profile are the same set (a new script that starts nodes is checked and guarded)."""
    from conftest import _NODE_SCRIPTS
    checking = {p.name for p in (ROOT / 'scripts').glob('*.py')
                if 'require_profile(' in p.read_text()}
    checking |= {p.name for p in (ROOT / 'scripts').glob('*.sh')
                 if 'FASTRTPS_DEFAULT_PROFILES_FILE:?' in p.read_text()}
    assert checking - {'run_tests.sh'} == set(_NODE_SCRIPTS) - {'standin_driver.py'}


@pytest.mark.ros
def test_run_tests_sh_says_whether_it_has_a_private_network_namespace():
    """README, "Tests": ``scripts/run_tests.sh`` says which isolation the run has: as root
    with ``unshare -n``, a private network namespace holding only lo (and the tests inside see
    only lo); otherwise the loopback profile and the run's own domain only."""
    import shutil
    import subprocess
    env = {k: v for k, v in os.environ.items() if k != 'UAV_IN_NETNS'}
    res = subprocess.run(['bash', str(ROOT / 'scripts' / 'run_tests.sh'),
                          str(ROOT / 'tests' / 'test_ws_dds.py'), '-q', '-p', 'no:cacheprovider',
                          '-k', 'network_namespace_holding_only_lo'],
                         env=env, capture_output=True, text=True, timeout=300, cwd=ROOT)
    out = res.stdout + res.stderr
    can = os.geteuid() == 0 and shutil.which('unshare') and subprocess.run(
        ['unshare', '-n', 'true'], capture_output=True).returncode == 0
    if can:
        assert out.startswith('[tests] running inside a private network namespace (only lo)'), out
    else:
        assert out.startswith('[tests] no private network namespace (needs root and '
                              'unshare -n)'), out
    # inside the namespace the namespace test runs (and passes), outside it is skipped
    assert res.returncode == 0 and ('1 passed' if can else '1 skipped') in out, out[-2000:]
