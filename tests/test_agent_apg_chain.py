"""scripts/plot_apg_chain.py: a chain of train_apg.py runs' checks on one iteration axis."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'scripts' / 'plot_apg_chain.py'


def _module():
    sys.path.insert(0, str(ROOT / 'scripts'))
    try:
        import plot_apg_chain
    finally:
        sys.path.remove(str(ROOT / 'scripts'))
    return plot_apg_chain


def _run(path, rows, best, val=200):
    path.mkdir()
    (path / 'curve.csv').write_text('iteration,successes,spl\n' + ''.join(
        f'{i},{s},{spl}\n' for i, s, spl in rows))
    (path / 'summary.json').write_text(json.dumps({'val': val, 'best_iteration': best}))
    return path


def test_each_run_is_drawn_after_the_previous_runs_selected_iteration(tmp_path):
    plot_apg_chain = _module()
    a = _run(tmp_path / 'a', [(0, 190, 0.80), (50, 191, 0.81), (100, 189, 0.82)], best=50)
    b = _run(tmp_path / 'b', [(0, 191, 0.81), (50, 192, 0.83)], best=50)
    c = _run(tmp_path / 'c', [(0, 96, 0.83)], best=0, val=100)
    points = [p for _, p in plot_apg_chain.chain([a, b, c])]
    assert points[0] == [(0, 95.0, 80.0), (50, 95.5, 81.0), (100, 94.5, 82.0)]
    assert points[1] == [(50, 95.5, 81.0), (100, 96.0, 83.0)]     # after a's iteration 50
    assert points[2] == [(100, 96.0, 83.0)]                       # after b's iteration 50
    out = tmp_path / 'chain.png'
    done = subprocess.run([sys.executable, str(SCRIPT), str(a), str(b), str(c), '--out',
                           str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f'wrote {out}: 3 runs' in done.stdout
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_a_run_without_its_checks_is_named(tmp_path):
    unfinished = tmp_path / 'unfinished'
    unfinished.mkdir()
    (unfinished / 'curve.csv').write_text('iteration,successes,spl\n0,190,0.8\n')
    done = subprocess.run([sys.executable, str(SCRIPT), str(unfinished), '--out',
                           str(tmp_path / 'x.png')], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 1
    assert f'{unfinished}: not a finished train_apg.py run (FileNotFoundError' in done.stderr
    assert not (tmp_path / 'x.png').exists()


def test_a_run_whose_curve_holds_no_check_is_named(tmp_path):
    empty = _run(tmp_path / 'empty', [], best=0)
    done = subprocess.run([sys.executable, str(SCRIPT), str(empty), '--out',
                           str(tmp_path / 'x.png')], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 1 and f'{empty}: curve.csv holds no check' in done.stderr


def test_alternatives_from_one_start_are_each_drawn_from_iteration_0(tmp_path):
    """``--alternatives``: runs from one actor (other seeds), not a chain; each from 0."""
    plot_apg_chain = _module()
    a = _run(tmp_path / 's4', [(0, 150, 0.62), (50, 154, 0.65), (100, 161, 0.69)], best=100)
    b = _run(tmp_path / 's5', [(0, 150, 0.62), (50, 148, 0.63)], best=0)
    runs = plot_apg_chain.alternatives([a, b])
    assert runs[0][1:] == ([(0, 75.0), (50, 77.0), (100, 80.5)], 100)
    assert runs[1][1:] == ([(0, 75.0), (50, 74.0)], 0)             # not after a's 100
    out = tmp_path / 'seeds.png'
    done = subprocess.run([sys.executable, str(SCRIPT), str(a), str(b), '--alternatives',
                           '--out', str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f'wrote {out}: 2 runs' in done.stdout
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
