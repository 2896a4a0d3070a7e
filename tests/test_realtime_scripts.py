"""The README's real-time figures come from two scripts; both run here on a short setting."""
import json
import re
import subprocess
import sys

import pytest

from conftest import ROOT


@pytest.mark.ros
@pytest.mark.parametrize('agent', [['--agent', 'pid'],
                                   ['--agent', 'policy', '--checkpoint', 'sc0']])
def test_standin_flight_prints_distance_answers_and_latency(agent):
    """Both of the README's commands: ``--agent pid`` and ``--agent policy --checkpoint sc0``."""
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'standin_flight.py'),
                          *agent, '--domain', '88'],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    m = re.search(r'final distance ([\d.]+) m after 20 s; answered (\d+) of (\d+) odometry '
                  r'messages; round trip p50 ([\d.]+) ms, p95 ([\d.]+) ms', res.stdout)
    assert m, res.stdout
    assert float(m.group(1)) <= 0.15 and int(m.group(2)) >= int(m.group(3)) - 2
    assert 'node: ' in res.stdout and 'receive->publish' in res.stdout


@pytest.mark.ros
@pytest.mark.parametrize('gain', [[], ['--integral-gain', '0']])
def test_sim_to_real_writes_its_table_json_and_figure(tmp_path, gain):
    """As packaged (the set-point integrator on) and the raw actor (``--integral-gain 0``,
    the README's last column: sc0's learnt hover offset of ~0.05 m, in lock-step as in real
    time); ``--plot-only`` redraws the figure from the JSON."""
    out = tmp_path / 's2r'
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'sim_to_real.py'),
                          '--starts', '1', '--conditions', '1', '--out', str(out), *gain],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    data = json.loads((tmp_path / 's2r.json').read_text())
    results = data['results']
    assert list(results) == ['lock-step, in-process (trained so)', 'real time, ideal sim']
    # the real-time flight of the same start hovers where the lock-step one does
    ref, rt = results.values()
    assert ref['survival'] == rt['survival'] == 1.0
    assert abs(ref['hover_error'] - rt['hover_error']) < 0.02
    assert (tmp_path / 's2r.png').stat().st_size > 10_000
    assert '| real time, ideal sim | 100 % |' in res.stdout
    assert data['integral_gain'] == (0.0 if gain else None)
    for r in (ref, rt):
        assert (r['hover_error'] > 0.02) if gain else (r['hover_error'] < 0.01), results
    (tmp_path / 's2r.png').unlink()
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'sim_to_real.py'),
                          '--out', str(out), '--plot-only'],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and (tmp_path / 's2r.png').stat().st_size > 10_000
