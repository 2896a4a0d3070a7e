"""scripts/soup_actors.py: the mean of several train_apg.py runs' best actors, checked in
PyBullet and packaged as a train_apg.py output is."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'scripts' / 'soup_actors.py'


def _run(path, shift, val=4, **args):
    """A train_apg.py output from sc2apgb: its actor shifted by ``shift``, checked on ``val``
    draws; ``args`` change its recorded train_apg.py options."""
    from uav_agent.checkpoint import load_actor, replace_actor
    actor, _, _, meta = load_actor('sc2apgb')
    with torch.no_grad():
        for p in actor.parameters():
            p += shift
    meta['apg']['args'].update(val=val, out=str(path), **args)
    path.mkdir()
    replace_actor('sc2apgb', path / 'actor.pt', actor, meta=meta)
    (path / 'summary.json').write_text(json.dumps(
        {'start': 'sc2apg', 'best_iteration': 200, 'best_successes': 3, 'best_spl': 0.5,
         'val': val, 'checks': [{'iteration': 0, 'successes': 2, 'spl': 0.4}]}))
    return path


def _soup(*argv):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, argv)], capture_output=True,
                          text=True, timeout=300)


def test_a_soup_of_two_runs_is_their_mean_actor_checked_and_packaged(tmp_path):
    from uav_agent.checkpoint import load_actor, POLICY_DIR
    a = _run(tmp_path / 'a', 0.01, seed=300000)
    b = _run(tmp_path / 'b', -0.03, seed=400000)
    # the start the runs flew (train_apg.py writes it where --boost changed it)
    (a / 'start.pt').write_bytes((POLICY_DIR / 'sc2apgb.pt').read_bytes())
    out = tmp_path / 'soup'
    done = _soup(a, b, '--out', out)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f'soup of 2 actors: {a} (iteration 200, 3/4), {b} (iteration 200, 3/4)' in done.stdout
    soup, cfg, _, meta = load_actor(out / 'actor.pt')
    base, base_cfg, _, _ = load_actor('sc2apgb')
    for (name, got), want in zip(soup.state_dict().items(), base.state_dict().values()):
        torch.testing.assert_close(got, want - 0.01, msg=name)
    assert cfg == base_cfg
    assert [(i['run'], i['seed'], i['successes']) for i in meta['soup']['ingredients']] == [
        (str(a), 300000, 3), (str(b), 400000, 3)]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['checks'][0] == {'iteration': 0, 'successes': 2, 'spl': 0.4}
    assert 0 <= summary['best_successes'] <= 4 and summary['val'] == 4
    assert (f'check of the soup: {summary["best_successes"]}/4 successes' in done.stdout
            and 'draws seeded 900000..' in done.stdout)
    assert (out / 'start.pt').read_bytes() == (a / 'start.pt').read_bytes()
    # packaged as train_apg.py outputs are, its card naming the soup and its check
    cards = tmp_path / 'cards'
    done = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'package_policy.py'), str(out),
                           '--apg', '--name', 'soup', '--command', 'soup it', '--out-dir',
                           str(cards), '--episodes', '2'], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    card = (cards / 'soup.md').read_text()
    assert card.startswith('# Packaged policy `soup`: SC2, the mean of 2 tunings of `sc2apg`')
    assert meta['soup']['differ'] == ['seed']
    assert (f'| method | a model soup (`scripts/soup_actors.py`): the mean of the weights of the '
            f'best actors of 2 runs from one start, of one recipe but for `--seed`: `{a}` (seed '
            f'300000, iteration 200, 3/4), `{b}` (seed 400000, iteration 200, 3/4); each run: '
            'analytic policy gradients') in card
    assert (f"| selection | the soup flown on the runs' 4 check draws (seeds 900000..) in "
            f"PyBullet: {summary['best_successes']}/4 (the start 2) |") in card


@pytest.mark.parametrize('change, named', [
    ({'boost': 0.0}, '--boost'), ({'policy': 'sc3apg'}, '--policy'), ({'val': 8}, '--val')])
def test_runs_from_another_start_or_checked_otherwise_are_refused(tmp_path, change, named):
    a = _run(tmp_path / 'a', 0.0)
    val = change.pop('val', 4)
    b = _run(tmp_path / 'b', 0.0, val=val, **change)
    done = _soup(a, b, '--out', tmp_path / 'soup')
    assert done.returncode == 1
    assert f'{b}: started otherwise than {a} ({named} differ)' in done.stderr
    assert not (tmp_path / 'soup').exists()


def test_a_directory_that_is_no_train_apg_output_is_named(tmp_path):
    a = _run(tmp_path / 'a', 0.0)
    empty = tmp_path / 'empty'
    empty.mkdir()
    done = _soup(a, empty, '--out', tmp_path / 'soup')
    assert done.returncode == 1
    assert f'{empty}: no actor.pt (not an output directory of train_apg.py)' in done.stderr
    done = _soup(a, '--out', tmp_path / 'soup')
    assert done.returncode == 2 and 'a soup takes two or more runs' in done.stderr


def test_a_checkpoint_written_by_train_apg_is_an_ingredient_checked_first(tmp_path):
    from uav_agent.checkpoint import load_actor
    a = _run(tmp_path / 'a', 0.01, seed=300000)
    c = _run(tmp_path / 'c', -0.03, seed=500000) / 'actor.pt'     # the file alone, no summary
    out = tmp_path / 'soup'
    done = _soup(a, c, '--out', out)
    assert done.returncode == 0, done.stderr[-3000:]
    soup, _, _, meta = load_actor(out / 'actor.pt')
    base = load_actor('sc2apgb')[0]
    for (name, got), want in zip(soup.state_dict().items(), base.state_dict().values()):
        torch.testing.assert_close(got, want - 0.01, msg=name)
    checked = meta['soup']['ingredients'][1]
    assert (checked['run'], checked['seed'], checked['val']) == (str(c), 500000, 4)
    assert f'check of {c}: {checked["successes"]}/4 successes' in done.stdout
    assert 0 <= checked['successes'] <= 4
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['checks'][0] == {'iteration': 0, 'successes': 2, 'spl': 0.4}


def test_checkpoints_alone_or_not_from_train_apg_are_refused(tmp_path):
    a = _run(tmp_path / 'a', 0.0)
    b = _run(tmp_path / 'b', 0.0)
    done = _soup(a / 'actor.pt', b / 'actor.pt', '--out', tmp_path / 'soup')
    assert done.returncode == 1
    assert 'no run directory among the ingredients' in done.stderr
    done = _soup(a, 'sc0', '--out', tmp_path / 'soup')
    assert done.returncode == 1
    assert 'sc0: not written by train_apg.py (no apg metadata)' in done.stderr
    done = _soup(a, 'no_such_policy', '--out', tmp_path / 'soup')
    assert done.returncode == 1
    assert 'no_such_policy: no such checkpoint file, and no packaged policy' in done.stderr
    assert not (tmp_path / 'soup').exists()
