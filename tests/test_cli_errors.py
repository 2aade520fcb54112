"""Bad input on the command line, run in-process through ``main()``: every case is exactly
one line ``error: ...`` on stderr and exit status 2, never a traceback; ``evaluate --check``
exit codes; ``import-cityjson`` with its ``--crop`` and ``--gateway`` parsers."""

from __future__ import annotations

import json

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt._cli import main
from conftest import detour_chain, wall_scenario


def cli(capsys, *args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, err: str, *needles: str) -> None:
    lines = err.splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    for needle in needles:
        assert needle in lines[0], (needle, err)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A folder with a valid scenario and the malformed files of the reproducers."""
    folder = tmp_path_factory.mktemp("cli_errors")
    scn = wall_scenario()
    ao.save_scenario(scn, folder / "s.json")
    base = ao.scenario_to_dict(scn)
    for name, change in {"relays_1e9": {"relays": 1_000_000_000}, "relays_1e5": {"relays": 100_000},
                         "r_max_1e308": {"r_max": 1e308}, "gateway_far": {"gateway": [1e300, 45.0, 3.0]},
                         "relays_true": {"relays": True}}.items():
        (folder / f"{name}.json").write_text(json.dumps({**base, **change}))
    (folder / "deep.json").write_text("[" * 200_000 + "]" * 200_000)
    (folder / "bigint.json").write_text('{"relays": ' + "9" * 5000 + "}")
    (folder / "not_json.json").write_text("{ gateway: [1, 2")
    chain = ao.straight_chain(scn)
    (folder / "strings.json").write_text(json.dumps([[str(x) for x in p] for p in chain.tolist()]))
    (folder / "bools.json").write_text(json.dumps([[True, 1.0, 2.0]] * len(chain)))
    (folder / "short.json").write_text(json.dumps(chain[:3].tolist()))
    (folder / "nan.json").write_text(json.dumps(chain.tolist()).replace("45.0", "NaN", 1))
    (folder / "points.json").write_text(json.dumps(chain.tolist()))
    (folder / "object.json").write_text(json.dumps({"points": chain.tolist()}))
    no_chain = ao.Result("micp", ao.Status.INFEASIBLE, None, None, message="no free region is within reach")
    no_chain.to_json(folder / "no_chain.json")
    m = ao.evaluate(scn, detour_chain(scn))
    ao.Result("arm2air", ao.Status.FEASIBLE, m.chain, m).to_json(folder / "detour.json")
    (folder / "a_file").write_text("not a folder")
    (folder / "folder").mkdir()
    return folder


# --- every reproducer: one line, exit 2 ---------------------------------------------------------

REPRODUCERS = [
    # bounds on what a scenario may ask for
    (("generate", "--family", "grid", "--seed", 1, "--relays", 1_000_000_000), ("relays", "<= 1,000")),
    (("generate", "--family", "grid", "--seed", 1, "--relays", 0), ("relays", ">= 1")),
    (("evaluate", "relays_1e9.json", "--straight-line"), ("relays", "<= 1,000")),
    (("evaluate", "relays_1e5.json", "--straight-line"), ("relays", "<= 1,000")),
    (("evaluate", "relays_true.json", "--straight-line"), ("relays", "integer")),
    (("evaluate", "gateway_far.json", "--straight-line"), ("workspace",)),
    # the misleading fields, now the real ones
    (("evaluate", "r_max_1e308.json", "--straight-line"), ("r_max:", "<= 1e+08")),
    (("solve", "r_max_1e308.json", "--out", "r.json"), ("r_max:", "<= 1e+08")),
    (("generate", "--family", "grid", "--seed", 1, "--scale-h", 1e-300), ("scale_h", "[0.01, 1000]")),
    (("generate", "--family", "grid", "--seed", 1, "--scale-v", 1e9), ("scale_v", "[0.01, 1000]")),
    # files that are not what they should be
    (("evaluate", "deep.json", "--straight-line"), ("file:", "too deeply")),
    (("evaluate", "s.json", "--chain", "deep.json"), ("file:", "too deeply")),
    (("evaluate", "bigint.json", "--straight-line"), ("file:", "not valid JSON")),
    (("evaluate", "not_json.json", "--straight-line"), ("file:", "not valid JSON")),
    (("evaluate", "missing.json", "--straight-line"), ("missing.json", "does not exist")),
    (("evaluate", "folder", "--straight-line"), ("folder", "is a folder")),
    (("import-cityjson", "missing.json", "--out", "g.json"), ("missing.json", "does not exist")),
    # chains and Results
    (("evaluate", "s.json", "--chain", "strings.json"), ("strings.json.chain", "only numbers")),
    (("evaluate", "s.json", "--chain", "bools.json"), ("only numbers",)),
    (("evaluate", "s.json", "--chain", "short.json"), ("chain", "shape")),
    (("evaluate", "s.json", "--chain", "nan.json"), ("chain", "finite")),
    (("evaluate", "s.json", "--chain", "s.json"), ("s.json", "is a scenario file")),
    (("evaluate", "s.json", "--chain", "object.json"), ("object.json", "without 'chain'")),
    (("evaluate", "s.json", "--chain", "no_chain.json"), ("holds no chain", "infeasible", "no free region")),
    (("solve", "s.json", "--warm", "no_chain.json", "--out", "r.json"), ("holds no chain",)),
    (("evaluate", "s.json", "--straight-line", "--prior", "strings.json"), ("only numbers",)),
    (("evaluate", "s.json", "--straight-line", "--coarse"), ("--chain", "exactly one")),
    # --out where nothing can be written, refused before any work
    (("generate", "--family", "grid", "--seed", 1, "--out", "s.json/x.json"), ("--out", "is a file, not a folder")),
    (("generate", "--split", "val", "--out", "a_file"), ("--out", "is a file; give a folder")),
    (("solve", "s.json", "--out", "s.json/x"), ("--out", "is a file, not a folder")),
    (("solve", "s.json", "--out", "folder"), ("--out", "is a folder")),
    (("solve", "relays_1e9.json", "--out", "folder"), ("--out",)),  # --out is checked first
    (("plot", "s.json", "--straight-line", "--out", "s.json/x.png"), ("--out", "is a file, not a folder")),
    (("plot", "s.json", "--out", "folder"), ("--out", "is a folder")),
    (("import-cityjson", "s.json", "--out", "a_file/g.json"), ("--out", "is a file, not a folder")),
    # --time-limit
    (("solve", "s.json", "--out", "r.json", "--time-limit", 0), ("--time-limit", "positive")),
    (("solve", "s.json", "--out", "r.json", "--time-limit", -1), ("--time-limit",)),
    (("solve", "s.json", "--out", "r.json", "--time-limit", "nan"), ("--time-limit",)),
    (("solve", "s.json", "--out", "r.json", "--time-limit", "inf"), ("--time-limit",)),
    # usage errors from argparse, in one line with a pointer to --help
    (("evaluate", "s.json", "--bogus"), ("unrecognized arguments: --bogus", "--help")),
    (("evaluate",), ("required: scenario", "evaluate --help")),
    (("frobnicate",), ("invalid choice", "--help")),
    ((), ("required",)),
    (("generate", "--relays", "seven"), ("--relays", "invalid int")),
    (("generate", "--family", "suburb", "--seed", 1), ("--family", "invalid choice")),
    (("solve", "s.json"), ("--out",)),
    (("solve", "s.json", "--out", "r.json", "--time-limit", "soon"), ("--time-limit", "invalid float")),
    (("import-cityjson", "s.json", "--out", "g.json", "--crop", "1,2,3"), ("--crop", "4 comma-separated")),
    (("import-cityjson", "s.json", "--out", "g.json", "--gateway", "a,b,c"), ("--gateway", "3 comma-separated")),
    (("import-cityjson", "s.json", "--out", "g.json", "--altitude", "3"), ("--altitude", "2 comma-separated")),
]


@pytest.mark.parametrize("args,needles", REPRODUCERS, ids=[" ".join(map(str, a)) or "(none)" for a, _ in REPRODUCERS])
def test_bad_input_is_one_line_and_exit_2(capsys, files, monkeypatch, args, needles):
    monkeypatch.chdir(files)
    rc, out, err = cli(capsys, *args)
    assert_one_line_error(rc, err, *needles)
    assert "Traceback" not in err and out == ""
    assert not (files / "r.json").exists() and not (files / "g.json").exists()


def test_nothing_was_written_where_out_was_refused(files):
    assert (files / "s.json").is_file() and (files / "a_file").read_text() == "not a folder"
    assert list((files / "folder").iterdir()) == []


def test_help_still_exits_0(capsys):
    rc, out, err = cli(capsys, "evaluate", "--help")
    assert rc == 0 and "--check" in out and err == ""


# --- evaluate: --check, the method of --json, the digits of a violation ------------------------


@pytest.mark.parametrize("chain,feasible", [("--straight-line", False), ("detour.json", True),
                                            ("points.json", False)])
def test_evaluate_check_exit_codes(capsys, files, monkeypatch, chain, feasible):
    monkeypatch.chdir(files)
    source = [chain] if chain.startswith("--") else ["--chain", chain]
    rc, out, _ = cli(capsys, "evaluate", "s.json", *source)
    assert rc == 0 and ("feasible            yes" in out) == feasible
    rc, out, _ = cli(capsys, "evaluate", "s.json", *source, "--check")
    assert rc == (0 if feasible else 1)
    rc, out, _ = cli(capsys, "evaluate", "s.json", *source, "--check", "--json")
    assert rc == (0 if feasible else 1) and json.loads(out)["status"] == ("feasible" if feasible else "infeasible")


@pytest.mark.parametrize("source,method", [(("--chain", "detour.json"), "arm2air"),
                                           (("--chain", "points.json"), "custom"),
                                           (("--straight-line",), "straight-line"),
                                           (("--coarse",), "coarse-grid")])
def test_evaluate_json_names_the_method_not_the_file(capsys, files, monkeypatch, source, method):
    monkeypatch.chdir(files)
    rc, out, _ = cli(capsys, "evaluate", "s.json", *source, "--json")
    assert rc == 0 and json.loads(out)["method"] == method


def test_a_hop_just_over_r_max_shows_the_overrun(capsys, files, monkeypatch, tmp_path):
    monkeypatch.chdir(files)
    scn = wall_scenario()
    chain = detour_chain(scn).copy()
    over = 4e-6  # past LENGTH_TOL_M = 1e-6, invisible at 3 decimals
    step = chain[1] - chain[0]
    chain[1] = chain[0] + step / np.linalg.norm(step) * (scn.r_max + over)
    path = tmp_path / "over.json"
    path.write_text(json.dumps(chain.tolist()))
    m = ao.evaluate(scn, chain)
    assert not m.hop_in_range[0] and m.hop_in_range[1:].all()
    rc, out, _ = cli(capsys, "evaluate", "s.json", "--chain", path)
    line = next(s for s in out.splitlines() if "exceeds r_max" in s)
    # the first precision that tells them apart: 13.500004 (6 decimals) against 13.500000
    assert line.strip() == "- hop 0 (gateway -> relay 1): 13.500004 m exceeds r_max 13.500000 m", line


# --- import-cityjson on a shipped city, with --crop, --gateway and --target --------------------


def test_import_cityjson_with_crop_and_endpoints(capsys, tmp_path):
    city = ao.shipped_city("rotterdam")
    full = ao.import_cityjson(city)
    crop = (90900.0, 435600.0, 91010.0, 435700.0)
    origin = np.array(full.provenance.origin)
    # oracle: the buildings whose horizontal bounding box meets the crop rectangle
    inside = sorted(b.name for b in full.buildings
                    if np.all(b.aabb[0][:2] + origin[:2] <= crop[2:]) and np.all(b.aabb[1][:2] + origin[:2] >= crop[:2]))
    assert 0 < len(inside) < len(full.buildings)
    out = tmp_path / "city" / "g.json"
    rc, stdout, err = cli(capsys, "import-cityjson", city, "--out", out, "--crop", ",".join(map(str, crop)),
                          "--gateway", "5,50,4", "--target", "108,50,4.5", "--relays", 9)
    assert rc == 0, err
    scn = ao.load_scenario(out)
    assert scn.gateway.tolist() == [5.0, 50.0, 4.0] and scn.target.tolist() == [108.0, 50.0, 4.5]
    assert scn.workspace.size[:2] == pytest.approx([110.0, 100.0], abs=1e-9)
    assert scn.provenance.origin[:2] == pytest.approx(crop[:2], abs=1e-9)
    assert sorted(b.name for b in scn.buildings) == inside and scn.relays == 9
    assert str(out) in stdout and f"{len(inside)} buildings" in stdout


@pytest.mark.parametrize("extra,needles", [
    (("--crop", "91010,435600,90900,435700"), ("crop", "xmin < xmax")),
    (("--crop", "0,0,10,10"), ("crop", "keeps no building")),
    (("--gateway", "5,50,4"), ("target", "both")),
    (("--gateway=-5,50,4", "--target", "108,50,4"), ("gateway", "outside the workspace")),
    (("--relays", 1_000_000_000), ("relays", "<= 1,000")),
])
def test_import_cityjson_bad_options_are_one_line(capsys, tmp_path, extra, needles):
    crop = ["--crop", "90900,435600,91010,435700"] if "--crop" not in extra else []
    rc, _, err = cli(capsys, "import-cityjson", ao.shipped_city("rotterdam"), "--out", tmp_path / "g.json",
                     *crop, *extra)
    assert_one_line_error(rc, err, *needles)
    assert not (tmp_path / "g.json").exists()


def test_import_cityjson_names_the_file_and_field_of_bad_content(capsys, tmp_path):
    doc = json.loads(ao.shipped_city("rotterdam").read_text())
    key = next(k for k, o in doc["CityObjects"].items() if o.get("geometry"))
    doc["CityObjects"][key]["geometry"][0]["boundaries"] = [[[[10 ** 9]]]]
    (tmp_path / "bad.city.json").write_text(json.dumps(doc))
    rc, _, err = cli(capsys, "import-cityjson", tmp_path / "bad.city.json", "--out", tmp_path / "g.json")
    assert_one_line_error(rc, err, f"bad.city.json: CityObjects.{key}.geometry", "vertex indices")
