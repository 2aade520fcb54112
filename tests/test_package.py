"""Package boundaries of the design: arm2air_opt imports without torch and never imports
the learned side, the baselines or the studies."""

import ast
import json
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
    assert private_imports(probe, "studies") == {"arm2air_opt.refine._solve", "arm2air_learn._lora"}


def test_public_api_is_explicit():
    for name in ao.__all__:
        assert hasattr(ao, name), name
    assert len(set(ao.__all__)) == len(ao.__all__)


SUBPACKAGE_FLOORS = ["scene", "planning", "cities", "corridors", "model", "bounds", "refine", "viz"]


def _subpackage_imports(path: pathlib.Path) -> set[str]:
    """The arm2air_opt subpackages a module of arm2air_opt imports (relative imports resolved)."""
    own = path.relative_to(ROOT / "arm2air_opt").parts[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(own[: len(own) - (node.level - 1)]) if node.level - 1 <= len(own) else []
            parts = base + (node.module.split(".") if node.module else [a.name for a in node.names][:1])
            if parts and parts[0] in SUBPACKAGE_FLOORS:
                found.add(parts[0])
    return found


def test_subpackages_import_only_the_floors_below_them():
    for floor, name in enumerate(SUBPACKAGE_FLOORS):
        for path in (ROOT / "arm2air_opt" / name).rglob("*.py"):
            above = {p for p in _subpackage_imports(path) if SUBPACKAGE_FLOORS.index(p) > floor}
            assert not above, (path, above)


def test_the_floor_check_can_fail(tmp_path):
    fake = ROOT / "arm2air_opt" / "scene" / "_probe_for_the_floor_check.py"
    try:
        fake.write_text("from ..refine._solve import solve\nfrom . import _geometry\n")
        assert _subpackage_imports(fake) == {"refine", "scene"}
    finally:
        fake.unlink()


def test_every_public_name_of_the_release_still_imports():
    names = json.loads((ROOT / "tests" / "data" / "public_names_0.1.json").read_text())
    assert not set(names) - set(ao.__all__)
    for name in names:
        assert getattr(ao, name) is not None, name


def test_no_module_of_the_library_is_over_500_lines():
    long = {str(p): n for p in (ROOT / "arm2air_opt").rglob("*.py") if (n := len(p.read_text().splitlines())) > 500}
    assert not long
