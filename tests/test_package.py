"""Package boundaries of the design: arm2air_opt imports without torch and never imports
the learned side, the baselines or the studies."""

import pathlib
import subprocess
import sys

import arm2air_opt as ao

from conftest import imported_packages, private_imports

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


def test_no_private_imports_across_packages():
    for package in ("arm2air_opt", "arm2air_learn", "baselines", "studies"):
        for path in (ROOT / package).rglob("*.py"):
            assert not private_imports(path, package), (path, private_imports(path, package))


def test_the_private_import_check_can_fail(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from arm2air_opt.refine._solve import solve\nimport arm2air_learn._lora\nfrom ._runs import x\n"
                     "from studies._runs import y\n")
    assert private_imports(probe, "studies") == {"arm2air_opt.refine._pipeline", "arm2air_learn._lora"}


def test_public_api_is_explicit():
    for name in ao.__all__:
        assert hasattr(ao, name), name
    assert len(set(ao.__all__)) == len(ao.__all__)
