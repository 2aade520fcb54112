"""Package boundaries of the design: arm2air_opt imports without torch and never imports
the learned side, the baselines or the studies."""

import pathlib
import subprocess
import sys

import arm2air_opt as ao

from conftest import imported_packages

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_arm2air_opt_imports_without_torch():
    code = ("import sys; sys.modules['torch'] = None; import arm2air_opt as ao; "
            "ao.evaluate(ao.generate_city('grid', 1), ao.straight_chain(ao.generate_city('grid', 1))); "
            "assert 'torch' not in [m for m in sys.modules if sys.modules[m] is not None]")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr


def test_no_upward_imports():
    forbidden = {"arm2air_opt": {"arm2air_learn", "baselines", "studies", "torch"},
                 "arm2air_learn": {"baselines", "studies"},
                 "baselines": {"arm2air_learn", "studies"}}
    for package, banned in forbidden.items():
        for path in (ROOT / package).rglob("*.py"):
            assert not (imported_packages(path) & banned), (path, imported_packages(path) & banned)


def test_public_api_is_explicit():
    for name in ao.__all__:
        assert hasattr(ao, name), name
    assert len(set(ao.__all__)) == len(ao.__all__)
