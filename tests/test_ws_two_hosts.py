"""Two hosts on one machine: two network namespaces of this test's own (each with its own
``/dev/shm``, as two machines have), joined by a veth pair with private addresses inside them
only. The sim runs on "host A", the trainer on "host B", over the LAN profile of
``uav_common.dds_profile``; with the loopback profile alone they do not find each other."""
import os
import shutil
import subprocess
import time

import pytest

from conftest import ROOT

ADDR_A, ADDR_B = '10.231.0.1', '10.231.0.2'
needs_netns = pytest.mark.skipif(
    os.geteuid() != 0 or not os.environ.get('UAV_IN_NETNS') or shutil.which('nsenter') is None,
    reason='needs root inside the private test namespace (scripts/run_tests.sh) and nsenter')


def _run(*cmd):
    subprocess.run([str(c) for c in cmd], check=True, capture_output=True, timeout=30)


class Host:
    """A process that holds a new network and mount namespace (own /dev/shm, lo up)."""

    def __init__(self, name):
        self.name = name
        self.holder = subprocess.Popen(
            ['unshare', '-n', '-m', '--propagation', 'private', 'sh', '-c',
             'mount -t tmpfs tmpfs /dev/shm && ip link set lo up && echo ready && '
             'exec sleep 600'], stdout=subprocess.PIPE, text=True)
        assert self.holder.stdout.readline().strip() == 'ready'
        self.pid = self.holder.pid

    def enter(self, argv):
        """``argv`` run inside this host's namespaces."""
        return ['nsenter', '-t', str(self.pid), '-n', '-m', *[str(a) for a in argv]]

    def close(self):
        self.holder.kill()
        self.holder.wait()


@pytest.fixture
def two_hosts():
    a, b = Host('a'), Host('b')
    try:
        _run('ip', 'link', 'add', 'uavlan0', 'type', 'veth', 'peer', 'name', 'uavlan1')
        _run('ip', 'link', 'set', 'uavlan0', 'netns', a.pid)
        _run('ip', 'link', 'set', 'uavlan1', 'netns', b.pid)
        for host, dev, addr in ((a, 'uavlan0', ADDR_A), (b, 'uavlan1', ADDR_B)):
            _run(*host.enter(['ip', 'addr', 'add', f'{addr}/24', 'dev', dev]))
            _run(*host.enter(['ip', 'link', 'set', dev, 'up']))
        yield a, b
    finally:
        a.close()
        b.close()


def _profiles(tmp_path):
    from uav_common.dds_profile import lan_profile
    out = {}
    for name, me, peer in (('a', ADDR_A, ADDR_B), ('b', ADDR_B, ADDR_A)):
        out[name] = tmp_path / f'lan_{name}.xml'
        out[name].write_text(lan_profile(me, [peer]))
    return out


def _env(profile):
    return {'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile),
            'FASTDDS_DEFAULT_PROFILES_FILE': str(profile)}


@pytest.mark.ros
def test_lan_profile_refuses_bad_addresses(tmp_path):
    from uav_common.dds_profile import lan_profile, main
    with pytest.raises(ValueError, match='not an IPv4 address'):
        lan_profile('10.0.0.300', ['10.0.0.2'])
    with pytest.raises(ValueError, match='at least one --peer'):
        lan_profile('10.0.0.1', [])
    with pytest.raises(ValueError, match="own --address"):
        lan_profile('10.0.0.1', ['10.0.0.1'])
    text = lan_profile('10.0.0.1', ['10.0.0.2', '10.0.0.3'])
    assert '<type>SHM</type>' not in text and text.count('<locator>') == 5   # meta, 3 peers, data
    assert main(['--address', 'x', '--peer', '10.0.0.2', '--out', str(tmp_path / 'p')]) == 2
    import subprocess      # the README's command, through the installed executable
    res = subprocess.run([str(ROOT / 'install/uav_common/lib/uav_common/dds_profile'),
                          '--address', '192.168.1.10', '--peer', '192.168.1.20', '--peer',
                          '192.168.1.30', '--out', str(tmp_path / 'lan.xml')],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and 'UAV_DDS_PROFILE=' in res.stdout, res.stderr
    lan = (tmp_path / 'lan.xml').read_text()    # several peers: repeat --peer (README)
    assert '<address>192.168.1.20</address>' in lan and '<address>192.168.1.30</address>' in lan
    assert lan == lan_profile('192.168.1.10', ['192.168.1.20', '192.168.1.30'])


@needs_netns
@pytest.mark.ros
def test_loopback_profile_alone_does_not_connect_the_hosts_the_lan_profile_does(
        two_hosts, spawn, tmp_path):
    a, b = two_hosts
    talker_argv = [ROOT / 'install/uav_common/lib/uav_common/demo_talker', '--ros-args',
                   '-r', '__ns:=/uav']
    listener_argv = [ROOT / 'install/uav_common/lib/uav_common/demo_listener', '--ros-args',
                     '-r', '__ns:=/uav']
    loop = ROOT / 'config' / 'fastdds_loopback.xml'
    talker = spawn(a.enter(talker_argv), env=_env(loop))
    listener = spawn(b.enter(listener_argv), env=_env(loop))
    time.sleep(8.0)
    assert 'published' in talker.output, talker.output[-2000:]    # it did talk, unheard
    assert 'received' not in listener.output, listener.output[-2000:]
    talker.kill()
    listener.kill()
    lan = _profiles(tmp_path)
    talker = spawn(a.enter(talker_argv), env=_env(lan['a']))
    listener = spawn(b.enter(listener_argv), env=_env(lan['b']))
    listener.wait_line('received', timeout=30)


@needs_netns
@pytest.mark.ros
def test_sim_on_one_host_trainer_on_the_other_every_step_arrives(two_hosts, spawn, tmp_path):
    """2,000 lock-step steps across the veth: the trainer (attach:=true) drives the sim of the
    other host; every step's observation arrived (no timeout) and its bag-free run ends on
    the step budget."""
    import yaml
    a, b = two_hosts
    lan = _profiles(tmp_path)
    sim = spawn(a.enter([ROOT / 'install/uav_sim/lib/uav_sim/sim_node', '--ros-args', '-r',
                         '__ns:=/uav', '-p', 'rangers:=false', '-p', 'use_sim_time:=true']),
                env=_env(lan['a']))
    sim.wait_line('sim ready', timeout=60)
    main = yaml.safe_load((ROOT / 'config' / 'trainer_sc0.yaml').read_text())
    main['sac'].update(learning_starts=500)
    main['trainer'].update(total_steps=2000, time_budget_s=0, eval_every_steps=0,
                           final_eval_starts=0, final_continuous_starts=0,
                           run_dir=str(tmp_path / 'runs'), log_every_s=2.0)
    cfg = tmp_path / 'trainer.yaml'
    cfg.write_text(yaml.safe_dump(main))
    trainer = spawn(b.enter([ROOT / 'install/uav_agent/lib/uav_agent/trainer', '--ros-args',
                             '-r', '__ns:=/uav', '-p', f'config:={cfg}', '-p', 'attach:=true',
                             '-p', 'record:=false', '-p', 'run_name:=lan',
                             '-p', 'startup_timeout_s:=60.0']),
                    env=_env(lan['b']), cwd=tmp_path)
    assert trainer.wait(timeout=280) == 0, trainer.output[-4000:]
    out = trainer.output
    assert 'observation timeout' not in out, out[-3000:]
    assert 'training finished (step budget): 2000 steps' in out, out[-3000:]
    rows = (tmp_path / 'runs' / 'lan' / 'episodes.csv').read_text().splitlines()[1:]
    assert rows and all(int(r.split(',')[0]) <= 2000 for r in rows)
    assert sim.popen.poll() is None        # the sim on host A is still serving


def test_env_sh_takes_the_lan_profile_from_uav_dds_profile(tmp_path):
    """``export UAV_DDS_PROFILE=...`` before ``source env.sh`` (the README's step); without
    it the loopback profile."""
    import subprocess
    script = ('source "$1/env.sh" >/dev/null 2>&1; echo "$FASTRTPS_DEFAULT_PROFILES_FILE|'
              '$FASTDDS_DEFAULT_PROFILES_FILE"')
    env = dict(os.environ, UAV_DDS_PROFILE=str(tmp_path / 'lan.xml'))
    out = subprocess.run(['bash', '-c', script, '_', str(ROOT)], env=env, capture_output=True,
                         text=True, timeout=60).stdout.strip()
    assert out == f'{tmp_path / "lan.xml"}|{tmp_path / "lan.xml"}'
    env.pop('UAV_DDS_PROFILE')
    out = subprocess.run(['bash', '-c', script, '_', str(ROOT)], env=env, capture_output=True,
                         text=True, timeout=60).stdout.strip()
    assert out.split('|')[0].endswith('config/fastdds_loopback.xml')
