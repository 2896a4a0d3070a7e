"""Lint as `colcon test` would on a ROS box: flake8 at 99 columns, pep257 docstrings."""
import subprocess
import sys

from conftest import ROOT

PATHS = ['src', 'tests', 'scripts']
# ament_pep257's default ignores (the pep257 convention of ament_lint)
PEP257_IGNORE = 'D100,D101,D102,D103,D104,D105,D106,D107,D203,D212,D404'


def test_flake8_at_99_columns():
    res = subprocess.run([sys.executable, '-m', 'flake8', '--max-line-length', '99',
                          '--exclude', 'build,install,log,__pycache__', *PATHS],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]


def test_pep257_docstrings_of_the_packages():
    res = subprocess.run([sys.executable, '-m', 'pydocstyle', f'--add-ignore={PEP257_IGNORE}',
                          r'--match=(?!setup|test_).*\.py', 'src'],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
