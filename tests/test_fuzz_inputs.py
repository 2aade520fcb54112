"""Fuzzing the readers: thousands of mutated scenario files, chains and Result files, each
either accepted (and then usable) or rejected with the project's InputError; nothing else
may escape. Plus the named library reproducers of bad input."""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import arm2air_opt as ao
from arm2air_opt._cli import main
from arm2air_opt._validate import check_time_limit
from conftest import detour_chain, json_paths, wall_scenario

FUZZ = settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FUZZ_CHAINS = settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FUZZ_FILES = settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _valid_scenario() -> ao.Scenario:
    return wall_scenario(relays=3, buildings=(
        ao.Building.box([40.0, 30.0, 0.0], [50.0, 60.0, 20.0], "wall"),
        ao.Building((ao.ConvexPolytope([[60, 10, 0], [70, 10, 0], [65, 20, 0], [65, 15, 12]]),)),
        ao.Building((ao.Box([10, 70, 0], [20, 75, 8]), ao.Box([10, 75, 0], [14, 85, 8])), "L"),
    ), provenance=ao.Provenance(family="custom", seed=3, source="hand", origin=(1.0, 2.0, 3.0)))


SCENARIO = _valid_scenario()
SCENARIO_DICT = ao.scenario_to_dict(SCENARIO)
SCENARIO_TEXT = ao.scenario_to_json(SCENARIO)
CHAIN = detour_chain(wall_scenario())  # for the 7-relay wall scenario
WALL = wall_scenario()
_metrics = ao.evaluate(WALL, CHAIN, prior=ao.straight_chain(WALL))
RESULT_DICT = ao.Result("arm2air", ao.Status.FEASIBLE, _metrics.chain, _metrics, {"total": 0.5},
                        {"iterations": 3, "backend": "scip"}, "ok").to_dict()


# --- building blocks of mutations ---------------------------------------------------------------


def _deep(depth: int, leaf: object = 1.0) -> object:
    for _ in range(depth):
        leaf = [leaf]
    return leaf


NASTY_NUMBERS = st.sampled_from([
    0, -1, -0.0, 1e-320, 5e-324, 1e-300, 1e300, -1e300, 1.7976931348623157e308, -1.7976931348623157e308,
    math.inf, -math.inf, math.nan, 2**63, -(2**63), 10**30, 10**400, -(10**400), 10**5000, 1_000_000_000, 100_000,
])
NASTY_VALUES = st.one_of(
    NASTY_NUMBERS,
    st.integers(),
    st.floats(),
    st.booleans(),
    st.none(),
    st.sampled_from(["", "1", "1.5", "-3", "nan", "inf", "1e308", "box", "\x00", "\u00e9" * 3]),
    st.text(max_size=6),
    st.sampled_from([[], {}, [[]], [None], [1.0, 2.0], [1, 2, 3, 4], [[1, 2, 3]], [math.nan] * 3, ["1", "2", "3"]])
    .map(copy.deepcopy),  # a fresh object per draw: mutations must not alter the constants
    st.lists(st.floats() | st.integers() | st.booleans(), max_size=5),
    st.dictionaries(st.text(max_size=4), st.integers() | st.floats() | st.none() | st.text(max_size=3), max_size=3),
    st.integers(min_value=2, max_value=40).map(_deep),
    st.integers(min_value=900, max_value=5000).map(_deep),  # past the recursion limit
)
FACTORS = st.sampled_from([0.0, -1.0, 1e300, 1e-300, 1e6, 1.0 + 1e-9, 1e200, -1e-200])


def _parent(data, path):
    node = data
    for key in path[:-1]:
        node = node[key]
    return node


def _apply(data, op):
    """One mutation; a path that an earlier mutation removed is skipped."""
    kind, path, arg = op
    if not path:
        return data if kind != "wrap" else [data]
    try:
        parent = _parent(data, path)
        key = path[-1]
        old = parent[key]
    except (KeyError, IndexError, TypeError):
        return data
    if not isinstance(parent, (list, dict)):  # e.g. a string that replaced the list above it
        return data
    if kind == "set":
        parent[key] = arg
    elif kind == "delete":
        del parent[key]
    elif kind == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
        parent[key] = old * arg if abs(old) < 1e300 else arg  # an int beyond float range cannot be scaled
    elif kind == "wrap":
        parent[key] = [old]
    elif kind == "unwrap" and isinstance(old, list) and old:
        parent[key] = old[0]
    elif kind == "append" and isinstance(old, list):
        old.append(arg)
    elif kind == "repeat" and isinstance(old, list):
        parent[key] = old * 5
    elif kind == "stringify" and not isinstance(old, str):
        try:
            parent[key] = json.dumps(old)
        except (ValueError, RecursionError):  # too deep or too large to write: leave it
            pass
    elif kind == "rename" and isinstance(parent, dict):
        parent[str(arg)[:8] or "x"] = parent.pop(key)
    return data


def _ops(paths: list[tuple]):
    path = st.sampled_from(paths)
    return st.lists(st.one_of(
        st.tuples(st.just("set"), path, NASTY_VALUES),
        st.tuples(st.just("delete"), path, st.none()),
        st.tuples(st.just("scale"), path, FACTORS),
        st.tuples(st.sampled_from(["wrap", "unwrap", "repeat", "stringify"]), path, st.none()),
        st.tuples(st.just("append"), path, NASTY_VALUES),
        st.tuples(st.just("rename"), path, st.text(max_size=6)),
    ), min_size=1, max_size=4)


def _mutated(base: dict | list, ops) -> object:
    data = copy.deepcopy(base)
    for op in ops:
        data = _apply(data, op)
    return data


def _check_error(err: ao.InputError) -> None:
    """The library's error names a field first (the CLI prints it on one line)."""
    assert isinstance(err.field, str) and err.field
    assert str(err).startswith(f"{err.field}: ") and "(got " in str(err)


@contextlib.contextmanager
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ao.RangeWarning)  # accepted on purpose, with a warning
        yield


# --- scenario readers -------------------------------------------------------------------------

SCENARIO_PATHS = list(json_paths(SCENARIO_DICT))


@FUZZ
@given(_ops(SCENARIO_PATHS))
def test_mutated_scenarios_are_accepted_or_raise_scenario_error(ops):
    data = _mutated(SCENARIO_DICT, ops)
    try:
        with _quiet():
            scn = ao.scenario_from_dict(data)
    except ao.ScenarioError as err:
        _check_error(err)
        return
    _check_accepted_scenario(scn)


def _check_accepted_scenario(scn: ao.Scenario) -> None:
    """An accepted scenario is one like any other: within the documented bounds, written and
    read back unchanged, and its straight chain can be verified."""
    assert 1 <= scn.relays <= ao.MAX_RELAYS and 0 < scn.r_max <= ao.MAX_LENGTH_M
    assert len(scn.buildings) <= ao.MAX_BUILDINGS
    with _quiet():
        assert ao.scenario_from_dict(json.loads(ao.scenario_to_json(scn))) == scn
    m = ao.evaluate(scn, ao.straight_chain(scn))
    assert m.hop_dist_m.shape == (scn.relays + 1,) and np.all(np.isfinite(m.hop_dist_m))


def _text_edit(text: str, edit) -> str:
    kind, at, arg = edit
    at = at % (len(text) + 1)
    if kind == "truncate":
        return text[:at]
    if kind == "delete":
        return text[:at] + text[at + 1:]
    if kind == "insert":
        return text[:at] + arg + text[at:]
    return text[:at] + arg + text[at + len(arg):]  # overwrite


TEXT_EDITS = st.lists(st.tuples(
    st.sampled_from(["truncate", "delete", "insert", "overwrite"]),
    st.integers(min_value=0, max_value=10**6),
    st.sampled_from(list('{}[],:"-+.eE0123456789 \\') + ["\x00", "\ufffd", "NaN", "Infinity", "-Infinity", "null",
                                                         "true", "9" * 5000, "[" * 100_000, '"\\ud800"', "1e999"]),
), min_size=1, max_size=3)


@FUZZ_FILES
@given(TEXT_EDITS)
def test_mutated_scenario_files_are_accepted_or_raise_scenario_error(edits):
    text = SCENARIO_TEXT
    for edit in edits:
        text = _text_edit(text, edit)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "s.json"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            with _quiet():
                scn = ao.load_scenario(path)
        except ao.ScenarioError as err:
            _check_error(err)
            return
    _check_accepted_scenario(scn)
    # the file holds the JSON text as written (edits add ASCII and U+FFFD only): the dict reader's
    # scenario, and the unedited one where the edits left the JSON value as it was
    data = json.loads(text)
    with _quiet():
        assert ao.scenario_from_dict(data) == scn
    if data == json.loads(SCENARIO_TEXT):
        assert scn == SCENARIO


@FUZZ_FILES
@given(_ops(SCENARIO_PATHS))
def test_mutated_scenario_files_through_the_cli_give_a_table_or_one_error_line(ops):
    data = _mutated(SCENARIO_DICT, ops)
    rc, out, err = _evaluate_file(data, "--straight-line")
    if rc == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), err
    else:
        assert rc == 0 and "feasible            " in out


def _evaluate_file(data, *args: str, scenario: Path | None = None) -> tuple[int, str, str]:
    """``evaluate`` in-process on ``data`` written as JSON: as the scenario, or as the
    --chain file of ``scenario``; rc None when json.dumps cannot write ``data``."""
    try:
        text = json.dumps(data)
    except (ValueError, RecursionError):  # no file to read
        return 0, "feasible            (not written)", ""
    out, err = io.StringIO(), io.StringIO()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "f.json"
        path.write_text(text)
        argv = ["evaluate", str(path), *args] if scenario is None else ["evaluate", str(scenario), "--chain", str(path)]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), _quiet():
            rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


# --- chain and Result readers -----------------------------------------------------------------

CHAIN_LIST = CHAIN.tolist()
CHAIN_PATHS = list(json_paths(CHAIN_LIST))


@FUZZ_CHAINS
@given(_ops(CHAIN_PATHS))
def test_mutated_chains_are_accepted_or_raise_chain_error(ops):
    data = _mutated(CHAIN_LIST, ops)
    try:
        chain = ao.as_chain(WALL, data)
    except ao.ChainError as err:
        _check_error(err)
        return
    assert chain.shape == (WALL.relays + 2, 3) and chain.dtype == np.float64 and np.all(np.isfinite(chain))
    ao.evaluate(WALL, chain)


RESULT_PATHS = list(json_paths(RESULT_DICT))


@FUZZ_CHAINS
@given(_ops(RESULT_PATHS))
def test_mutated_results_are_accepted_or_raise_input_error(ops):
    data = _mutated(RESULT_DICT, ops)
    try:
        res = ao.Result.from_dict(data)
    except ao.InputError as err:
        _check_error(err)
        return
    # accepted: the fields as given, and a Result that keeps the verifier's promise
    assert res.status is ao.Status(data["status"].lower()) and res.method == data["method"]
    assert res.message == data.get("message", "") and res.timings_s == data.get("timings_s", {})
    if data["chain"] is None:
        assert res.chain is None
    else:
        assert res.chain.ndim == 2 and len(res.chain) >= 2 and res.chain.shape[1] == 3
        assert np.all(np.isfinite(res.chain)) and np.array_equal(res.chain, np.array(data["chain"], dtype=float))
    if res.metrics is not None:
        hops = len(res.metrics.chain) - 1
        assert res.metrics.hop_dist_m.shape == res.metrics.hop_los.shape == (hops,)
        if res.status in (ao.Status.OPTIMAL, ao.Status.FEASIBLE):   # never a failed chain reported feasible
            assert res.metrics.feasible
    try:
        json.dumps(data)
    except (ValueError, RecursionError):  # an int beyond the digit limit, or deep nesting under a key
        return  # that the reader ignores: no JSON file could hold this dict
    text = res.to_json()
    again = ao.Result.from_json(text)  # what was read can be written and read back, unchanged
    assert again.status is res.status and again.method == res.method
    assert (again.chain is None) == (res.chain is None) and (again.metrics is None) == (res.metrics is None)
    assert again.to_json() == text


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_a_non_finite_timing_is_refused_or_survives_the_round_trip(value):
    data = copy.deepcopy(RESULT_DICT)
    data["timings_s"]["total"] = value
    try:
        res = ao.Result.from_json(json.dumps(data))
    except ao.InputError as err:    # refused on reading: as good as a round trip
        assert err.field == "result.timings_s.total"
        return
    again = ao.Result.from_json(res.to_json())
    assert again.to_json() == res.to_json()


@pytest.fixture(scope="module")
def wall_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("fuzz") / "wall.json"
    ao.save_scenario(WALL, path)
    return path


@FUZZ_FILES
@given(st.sampled_from(["chain", "result"]).flatmap(
    lambda kind: st.tuples(st.just(kind), _ops(CHAIN_PATHS if kind == "chain" else RESULT_PATHS))))
def test_mutated_chain_files_through_the_cli_give_a_table_or_one_error_line(wall_file, case):
    kind, ops = case
    data = _mutated(CHAIN_LIST if kind == "chain" else RESULT_DICT, ops)
    rc, out, err = _evaluate_file(data, scenario=wall_file)
    if rc == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), err
    else:
        assert rc == 0 and "feasible            " in out


# --- named library reproducers ----------------------------------------------------------------


def _kwargs(**changes) -> dict:
    base = dict(gateway=WALL.gateway, target=WALL.target, buildings=WALL.buildings, workspace=WALL.workspace,
                relays=7, r_max=13.5, d_safe=1.5, channel=WALL.channel)
    return {**base, **changes}


@pytest.mark.parametrize("changes,field,needle", [
    ({"buildings": None}, "buildings", "sequence of Building"),
    ({"buildings": 3}, "buildings", "sequence of Building"),
    ({"buildings": "wall"}, "buildings", "sequence of Building"),
    ({"buildings": ("wall",)}, "buildings[0]", "must be a Building, a Box or a ConvexPolytope"),
    ({"relays": ao.MAX_RELAYS + 1}, "relays", "<= 1,000"),
    ({"relays": 10**5000}, "relays", "<= 1,000"),
    ({"r_max": 1e308}, "r_max", "<= 1e+08"),
    ({"d_safe": 1e9}, "d_safe", "<= 1e+08"),
    ({"buildings": (ao.Building.box([2e8, 0, 0], [2e8 + 1, 1, 1]),)}, "buildings[0]", "within +-1e+08"),
    ({"workspace": "box"}, "workspace", "must be a Workspace"),
    ({"channel": "paper"}, "channel", "must be a ChannelModel"),  # None: the default, ChannelModel.paper(r_max)
])
def test_scenario_construction_errors_name_the_field(changes, field, needle):
    with pytest.raises(ao.ScenarioError) as err:
        ao.Scenario(**_kwargs(**changes))
    assert err.value.field == field and needle in str(err.value)


def test_workspace_coordinates_are_bounded():
    with pytest.raises(ao.ScenarioError) as err:
        ao.Workspace([0, 0, 0], [1e9, 10, 10], 1, 5)
    assert err.value.field == "workspace.max" and "1e+08" in str(err.value)


def test_a_building_list_over_the_bound_is_refused_before_it_is_built():
    data = copy.deepcopy(SCENARIO_DICT)
    data["buildings"] = [None] * (ao.MAX_BUILDINGS + 1)  # would fail one by one if it were read
    with pytest.raises(ao.ScenarioError) as err:
        ao.scenario_from_dict(data)
    assert err.value.field == "buildings" and "at most 250,000" in str(err.value)


def test_far_building_coordinates_in_a_file_name_the_part():
    data = copy.deepcopy(SCENARIO_DICT)
    data["buildings"][1]["vertices"][0][0] = 1e300
    with pytest.raises(ao.ScenarioError) as err:
        ao.scenario_from_dict(data)
    assert err.value.field == "buildings[1].vertices" and "+-1e+08" in str(err.value)


def test_r_max_beyond_the_channel_range_warns_and_a_matched_channel_does_not():
    with pytest.warns(ao.RangeWarning, match=r"r_max = 20 m exceeds the channel's range 13.5 m"):
        ao.Scenario(**_kwargs(r_max=20.0, channel=ao.ChannelModel.paper(13.5)))
    assert issubclass(ao.RangeWarning, UserWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ao.Scenario(**_kwargs(r_max=20.0, channel=ao.ChannelModel.paper(20.0)))
        ao.Scenario(**_kwargs(r_max=10.0, channel=ao.ChannelModel.paper(13.5)))  # the rate reaches further
        ao.generate_city("grid", 4)


def test_range_for_rate_survives_extreme_rates():
    ch = ao.ChannelModel.paper(13.5)
    assert ch.range_for_rate_m(ch.min_rate_bps) == pytest.approx(13.5, rel=1e-12)
    assert ch.range_for_rate_m(1e300) == 0.0 and ch.range_for_rate_m(1e-300) == math.inf


def test_import_cityjson_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ao.ScenarioError) as err:
        ao.import_cityjson(tmp_path / "nope.json")
    assert err.value.field == "file" and "does not exist" in str(err.value)
    with pytest.raises(ao.ScenarioError) as err:
        ao.import_cityjson(tmp_path)
    assert err.value.field == "file" and "is a folder" in str(err.value)


def test_deep_and_huge_json_files_are_input_errors(tmp_path):
    (tmp_path / "deep.json").write_text("[" * 200_000 + "]" * 200_000)
    (tmp_path / "big.json").write_text("[" + "9" * 5000 + "]")
    for path in (tmp_path / "deep.json", tmp_path / "big.json"):
        for read, error in ((ao.load_scenario, ao.ScenarioError), (ao.Result.load, ao.InputError)):
            with pytest.raises(error) as err:
                read(path)
            assert err.value.field == "file"
    with pytest.raises(ao.InputError) as err:
        ao.Result.from_json("[" * 200_000)
    assert err.value.field == "result"


@pytest.mark.parametrize("scale", [1e-300, 0.0099, 1001.0, math.inf, -1.0])
def test_generator_scales_are_checked_where_they_are_given(scale):
    for name in ("scale_h", "scale_v"):
        with pytest.raises(ao.ScenarioError) as err:
            ao.generate_city("grid", 4, **{name: scale})
        assert err.value.field == name


@pytest.mark.parametrize("kwargs,field", [({"relays": 1_000_000_000}, "relays"),
                                          ({"n_buildings": ao.MAX_BUILDINGS + 1}, "n_buildings")])
def test_generator_counts_are_bounded(kwargs, field):
    with pytest.raises(ao.ScenarioError) as err:
        ao.generate_city("uniform", 4, **kwargs)
    assert err.value.field == field and "<=" in str(err.value)


@pytest.mark.parametrize("r_max", [1e-300, 1e300])
def test_paper_channel_names_r_max_not_the_power(r_max):
    with pytest.raises(ao.ScenarioError) as err:
        ao.ChannelModel.paper(r_max)
    assert err.value.field == "r_max_m" and "[1e-100, 1e+100]" in str(err.value)


@pytest.mark.parametrize("chain", [
    [[str(x) for x in p] for p in CHAIN_LIST],
    [[True, 1.0, 2.0]] + CHAIN_LIST[1:],
    np.array(CHAIN_LIST, dtype=object).astype(str),
    np.ones((9, 3), dtype=bool),
])
def test_chains_of_strings_or_booleans_are_refused(chain):
    with pytest.raises(ao.ChainError) as err:
        ao.as_chain(WALL, chain)
    assert err.value.field == "chain" and "only numbers" in str(err.value)


def test_numeric_arrays_of_any_kind_are_still_chains():
    assert np.array_equal(ao.as_chain(WALL, np.asarray(CHAIN, dtype=np.float32)), CHAIN.astype(np.float32))
    assert np.array_equal(ao.as_chain(WALL, [tuple(p) for p in CHAIN_LIST]), CHAIN)
    assert np.array_equal(ao.as_chain(WALL, list(np.asarray(CHAIN))), CHAIN)


@pytest.mark.parametrize("value", [True, False, 0, -1.0, math.nan, math.inf, "30", None, [5], 10**400])
def test_check_time_limit_refuses(value):
    with pytest.raises(ao.InputError) as err:
        check_time_limit(value)
    assert err.value.field == "time_limit"


def test_check_time_limit_accepts_positive_seconds():
    assert check_time_limit(30) == 30.0 and check_time_limit(np.float32(0.5)) == 0.5
    assert check_time_limit(1e-9, "--time-limit") == 1e-9
