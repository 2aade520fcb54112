"""The method registry and the solve context every method works with."""

import time
from importlib.metadata import EntryPoint

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt.refine import _methods

from conftest import wall_scenario

def empty_scenario() -> ao.Scenario:
    return wall_scenario(buildings=())


BASELINES = ("astar-3d", "dijkstra-3d", "dstar-3d", "astar-2d", "dijkstra-2d", "dstar-2d", "rrt", "rrt-connect",
             "rrt-star", "impc-md", "ao-placement")


def test_methods_lists_the_own_methods_first_then_every_installed_baseline():
    names = ao.methods()
    assert names[:3] == ("arm2air", "micp", "nlp")
    assert set(BASELINES) <= set(names)
    assert len(set(names)) == len(names)


def test_an_unknown_method_names_the_field_and_the_choices():
    with pytest.raises(ao.InputError, match="method") as err:
        ao.solve(empty_scenario(), method="simplex-9d")
    assert err.value.field == "method" and "arm2air" in str(err.value)


def test_a_registered_method_gets_the_context_and_its_result_is_verified(monkeypatch):
    monkeypatch.setattr(_methods, "_REGISTRY", dict(_methods._REGISTRY))
    seen = {}

    def straight(ctx: ao.SolveContext) -> ao.Result:
        """The straight chain, verified."""
        seen["ctx"] = ctx
        relays = ao.straight_chain(ctx.scenario)[1:-1]
        return ctx.result(ctx.verify("straight", relays), message="straight")

    ao.register_method("test-straight", straight)
    assert "test-straight" in ao.methods()
    scn = empty_scenario()
    res = ao.solve(scn, method="test-straight", rng=5, method_options={"k": 1}, time_limit=3)
    ctx = seen["ctx"]
    assert isinstance(ctx, ao.SolveContext) and ctx.method_options == {"k": 1}
    assert ctx.rng.integers(1 << 30) == np.random.default_rng(5).integers(1 << 30)
    assert res.method == "test-straight" and res.status is ao.Status.FEASIBLE
    np.testing.assert_allclose(res.chain, ao.straight_chain(scn))
    assert res.metrics.feasible and res.timings_s["total"] > 0


def test_registering_a_taken_name_is_refused(monkeypatch):
    monkeypatch.setattr(_methods, "_REGISTRY", dict(_methods._REGISTRY))
    with pytest.raises(ao.InputError, match="already registered"):
        ao.register_method("micp", lambda ctx: None)


def test_a_plugin_that_fails_to_load_is_a_clear_error(monkeypatch):
    broken = EntryPoint(name="broken-method", value="no_such_module_anywhere:fn", group=ao.METHOD_ENTRY_POINT_GROUP)
    monkeypatch.setattr(_methods, "_PLUGINS", {**_methods._plugins(), "broken-method": broken})
    assert "broken-method" in ao.methods()
    with pytest.raises(ao.InputError, match="failed to load"):
        ao.solve(empty_scenario(), method="broken-method")


def test_result_keeps_the_best_feasible_chain_met_when_the_method_ends_with_none(monkeypatch):
    monkeypatch.setattr(_methods, "_REGISTRY", dict(_methods._REGISTRY))

    def loses_its_chain(ctx):
        ctx.verify("straight", ao.straight_chain(ctx.scenario)[1:-1])
        return ctx.result(None, message="nothing left")

    ao.register_method("test-loses", loses_its_chain)
    res = ao.solve(empty_scenario(), method="test-loses", time_limit=3)
    assert res.status is ao.Status.FEASIBLE and res.feasible
    assert "kept the best feasible chain met: straight" in res.message


def test_a_method_cut_short_by_the_deadline_reports_timeout_with_its_best_chain(monkeypatch):
    monkeypatch.setattr(_methods, "_REGISTRY", dict(_methods._REGISTRY))

    def slow(ctx):
        best = ctx.verify("straight", ao.straight_chain(ctx.scenario)[1:-1])
        while not ctx.out_of_time("a long loop"):
            time.sleep(0.01)
        return ctx.result(best)

    ao.register_method("test-slow", slow)
    res = ao.solve(empty_scenario(), method="test-slow", time_limit=0.05)
    assert res.status is ao.Status.TIMEOUT and res.feasible
    assert "ran out during a long loop" in res.message and res.solver.ran_out_in == "a long loop"


@pytest.mark.parametrize("bad", [True, 0, -1.0, float("nan"), "5"])
def test_time_limit_must_be_a_positive_number(bad):
    with pytest.raises(ao.InputError, match="time_limit"):
        ao.solve(empty_scenario(), method="nlp", time_limit=bad)


@pytest.mark.parametrize("field,kwargs", [("rng", {"rng": "seven"}), ("rng", {"rng": True}),
                                          ("method_options", {"method_options": [1]}),
                                          ("options", {"options": {"margin_m": 1}})])
def test_solve_arguments_are_validated(field, kwargs):
    with pytest.raises(ao.InputError) as err:
        ao.solve(empty_scenario(), method="nlp", **kwargs)
    assert err.value.field == field


def test_polish_repairs_a_chain_whose_hops_lie_outside_every_region():
    """A chain through a building is polished from the regions it violates least, not skipped."""
    scn = wall_scenario()
    ctx = ao.SolveContext(scn, method="nlp", time_limit=30, options=ao.RefineOptions())
    straight = ao.straight_chain(scn)
    assert ao.infer_assignment(ctx.problem, straight) is None          # the straight line is blocked
    assignment = ao.nearest_assignment(ctx.problem, straight)
    assert assignment.shape == (scn.n_hops,) and np.all(ctx.problem.allowed[np.arange(scn.n_hops), assignment])
    cand = ctx.polish("straight, repaired", straight[1:-1])
    assert cand.nlp is not None and ctx.solver.nlp_solves == 1
    assert (~cand.metrics.hop_los).sum() <= (~ao.evaluate(scn, straight).hop_los).sum()


def test_a_default_start_that_cannot_serve_gives_way_to_the_coarse_chain(monkeypatch):
    from arm2air_opt.refine import _context

    class TooFewRelays:
        name = "narrow-model"

        def propose(self, scenario):
            raise ao.InputError("scenario.relays", scenario.relays, "exceeds the model's max_relays=4")

    monkeypatch.setattr(_context, "default_warm_start", lambda: TooFewRelays())
    res = ao.solve(wall_scenario(), method="nlp", time_limit=30)
    assert res.feasible and res.solver.warm_start == "coarse-grid"
    assert "narrow-model" in res.solver.warm_start_fallback and "max_relays" in res.solver.warm_start_fallback


def test_arm2air_repairs_a_start_through_a_building_and_says_what_won():
    res = ao.solve(wall_scenario(), warm_start=ao.StraightLineStart(), time_limit=60)
    assert res.feasible
    assert res.solver.candidates_repaired >= 1 and isinstance(res.solver.topology_search, bool)
    assert res.solver.winner in res.message
    d_lb = res.solver.bounds.straight_line_m
    assert res.solver.bounds.gap_to_straight_line_bound == pytest.approx(res.metrics.d_max_m / d_lb - 1.0)
