"""The corridor model, its backends, the refinement NLP and solve(), against known optima."""

from __future__ import annotations

import itertools
import json
import logging
import sys

import numpy as np
import pytest
from scipy.optimize import minimize

import arm2air_opt as ao
from arm2air_opt._cli import main as cli

from conftest import box_city_violations, corner_cut_corridors, detour_chain, wall_scenario

logging.getLogger("drake").setLevel(logging.WARNING)

MARGIN = 0.25


def empty_scenario(relays: int = 7) -> ao.Scenario:
    return wall_scenario(relays=relays, buildings=())


def _problem(scn):
    corridors = ao.free_space_corridors(scn, margin_m=MARGIN)
    return corridors, ao.build_corridor_problem(scn, corridors)


def _wall_detour_optimum(scn) -> float:
    """Min over corner points P1 (west/north street overlap) and P2 (north/east overlap) of
    the longest hop when the 8 hops are split k1 + k2 + k3 over g-P1, P1-P2, P2-t; solved
    independently of the corridor model with scipy for every split."""
    g, t = scn.gateway, scn.target
    x_w, x_e, y_n = 40.0 - MARGIN, 50.0 + MARGIN, 60.0 + MARGIN
    z_lo, z_hi = scn.workspace.z_min, scn.workspace.z_max
    best = np.inf
    for k1, k2 in itertools.product(range(1, 7), repeat=2):
        k3 = scn.n_hops - k1 - k2
        if k3 < 1:
            continue

        # minimise D  s.t.  |P1 - g| <= k1 D, |P2 - P1| <= k2 D, |t - P2| <= k3 D  (smooth form)
        cons = [{"type": "ineq", "fun": lambda v, a=a, k=k: (k * v[6]) ** 2 - np.sum((a(v)) ** 2)}
                for a, k in ((lambda v: v[:3] - g, k1), (lambda v: v[3:6] - v[:3], k2), (lambda v: t - v[3:6], k3))]
        x0 = np.array([x_w, y_n, 4.0, x_e, y_n, 4.0, 20.0])
        bounds = [(0, x_w), (y_n, 90), (z_lo, z_hi), (x_e, 90), (y_n, 90), (z_lo, z_hi), (0, 100)]
        res = minimize(lambda v: v[6], x0, method="SLSQP", bounds=bounds, constraints=cons,
                       options={"ftol": 1e-12, "maxiter": 500})
        if res.success:
            best = min(best, res.fun)
    return best


# ------------------------------------------------------------------ corridor model


@pytest.mark.parametrize("backend", ao.BACKENDS)
def test_every_backend_recovers_the_even_straight_chain_of_an_empty_city(backend):
    scn = empty_scenario()
    _, prob = _problem(scn)
    sol = ao.solve_corridor_problem(prob, backend, time_limit=60)
    d_opt = np.linalg.norm(scn.target - scn.gateway) / scn.n_hops
    assert sol.status in (ao.Status.OPTIMAL, ao.Status.FEASIBLE), sol.message
    assert sol.objective == pytest.approx(d_opt, rel=2e-3)
    if sol.bound is not None:
        assert sol.bound <= sol.objective * (1 + 1e-6) + 1e-9
        assert sol.bound <= d_opt * (1 + 1e-6)


@pytest.mark.parametrize("backend", ["scip", "highs", "drake-bnb"])
def test_exact_backends_recover_the_hand_computed_wall_detour(backend):
    scn = wall_scenario()
    _, prob = _problem(scn)
    d_opt = _wall_detour_optimum(scn)
    sol = ao.solve_corridor_problem(prob, backend, time_limit=60)
    assert sol.status is ao.Status.OPTIMAL, sol.message
    assert sol.objective == pytest.approx(d_opt, rel=1e-3)
    assert sol.bound == pytest.approx(d_opt, rel=1e-3)
    # The assigned regions hold both ends of every hop, so every hop keeps line of sight.
    chain = np.vstack([scn.gateway, sol.relays, scn.target])
    m = ao.evaluate(scn, chain)
    assert m.hop_los.all() and m.hop_in_range.all()


@pytest.mark.parametrize("backend", ["scip", "highs"])
def test_a_cutoff_below_the_optimum_proves_no_better_chain_and_one_above_keeps_it(backend):
    scn = wall_scenario()
    _, prob = _problem(scn)
    d_opt = _wall_detour_optimum(scn)
    below = ao.solve_corridor_problem(prob, backend, time_limit=60, options={"cutoff": 0.99 * d_opt})
    assert below.status is ao.Status.INFEASIBLE and below.relays is None
    assert "below the cutoff" in below.message
    above = ao.solve_corridor_problem(prob, backend, time_limit=60, options={"cutoff": 1.01 * d_opt})
    assert above.status is ao.Status.OPTIMAL, above.message
    assert above.objective == pytest.approx(d_opt, rel=1e-3)


def test_a_cutoff_is_refused_by_the_graph_backend():
    _, prob = _problem(wall_scenario())
    with pytest.raises(ao.InputError, match="cutoff"):
        ao.solve_corridor_problem(prob, "gcs", time_limit=60, options={"cutoff": 10.0})


def test_graph_backend_bounds_the_wall_detour_from_below():
    scn = wall_scenario()
    _, prob = _problem(scn)
    d_opt = _wall_detour_optimum(scn)
    sol = ao.solve_corridor_problem(prob, "gcs", time_limit=60)
    assert sol.status in (ao.Status.OPTIMAL, ao.Status.FEASIBLE)
    assert sol.bound <= d_opt * (1 + 1e-6)
    assert sol.objective >= d_opt * (1 - 1e-6)


def test_big_m_and_convex_hull_forms_agree():
    """On polytope regions (box regions make the two forms one model, see test_conic_mip)."""
    scn = wall_scenario()
    corridors, _ = _problem(scn)
    prob = ao.build_corridor_problem(scn, corner_cut_corridors(corridors))
    big_m = ao.solve_corridor_problem(prob, "scip", form="bigm", time_limit=60)
    hull = ao.solve_corridor_problem(prob, "scip", form="hull", time_limit=60)
    assert big_m.status is hull.status is ao.Status.OPTIMAL
    assert big_m.objective == pytest.approx(hull.objective, rel=1e-6)
    assert ao.to_conic_mip(prob, "hull").n_vars > ao.to_conic_mip(prob, "bigm").n_vars


def test_restrictions_keep_the_warm_chains_regions_and_fixing_reproduces_the_optimum():
    scn = wall_scenario()
    corridors, prob = _problem(scn)
    best = ao.solve_corridor_problem(prob, "scip", time_limit=60)
    chain = np.vstack([scn.gateway, best.relays, scn.target])
    near = prob.restrict_near(corridors, chain, window=0)
    assert near.allowed[np.arange(prob.n_hops), best.assignment].all()
    assert near.n_assignments <= prob.n_assignments
    fixed = prob.fix_assignment(best.assignment)
    assert fixed.n_assignments == prob.n_hops
    again = ao.solve_corridor_problem(fixed, "scip", time_limit=60)
    assert again.objective == pytest.approx(best.objective, rel=1e-6)


def test_inferred_assignment_holds_both_ends_of_every_hop():
    scn = wall_scenario()
    corridors, prob = _problem(scn)
    chain = detour_chain(scn)
    assignment = ao.infer_assignment(prob, chain)
    inside = corridors.contains(chain)
    assert inside[np.arange(prob.n_hops), assignment].all() and inside[np.arange(1, prob.n_hops + 1), assignment].all()
    assert ao.infer_assignment(prob, ao.straight_chain(scn)) is None      # the straight line crosses the wall


def _box_problem(lo, hi, chain) -> ao.CorridorProblem:
    """A corridor model of the given boxes (every hop may use every box) for ``chain``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corridors = ao.corridors_from_boxes(lo, hi)
    chain = np.asarray(chain, float)
    return ao.CorridorProblem(gateway=chain[0], target=chain[-1], n_relays=len(chain) - 2, A=corridors.A,
                              b=corridors.b, adjacent=corridors.adjacent,
                              allowed=np.ones((len(chain) - 1, len(lo)), bool), lo=lo.min(axis=0),
                              hi=hi.max(axis=0), region_lo=lo, region_hi=hi, r_max=100.0)


def test_the_repair_gives_consecutive_hops_regions_that_meet():
    """Hop by hop, the middle hop would take the short box 3 (most slack), which meets neither
    neighbour's box: no relay could stand in both, so the polish would be infeasible. The
    repair takes box 1 there (less slack, but it meets boxes 0 and 2)."""
    lo = [[0, -5, 0], [3, -0.05, 0], [5.5, -5, 0], [4.7, -5, 0]]
    hi = [[4, 5, 10], [7, 0.05, 10], [10, 5, 10], [5.1, 5, 10]]
    chain = [[0.5, 0, 5], [4.8, 0, 5], [5.0, 0, 5], [9.5, 0, 5]]
    prob = _box_problem(lo, hi, chain)

    def slack(point, box):      # how far inside the box (negative: outside)
        return min(np.min(np.subtract(point, lo[box])), np.min(np.subtract(hi[box], point)))

    hop_by_hop = [max(range(4), key=lambda r: min(slack(p, r), slack(q, r))) for p, q in zip(chain[:-1], chain[1:])]
    assert hop_by_hop == [0, 3, 2] and not prob.adjacent[0, 3]      # the trap is real
    repaired = ao.nearest_assignment(prob, chain)
    assert repaired.tolist() == [0, 1, 2]
    assert all(prob.adjacent[a, b] for a, b in zip(repaired[:-1], repaired[1:]))
    # a chain inside its regions keeps the hop-by-hop choice (the most slack per hop)
    inside = [[0.5, 0, 5], [3.5, 0.0, 5], [6.0, 0, 5], [9.5, 0, 5]]
    assert ao.nearest_assignment(_box_problem(lo, hi, inside), inside).tolist() == \
        ao.infer_assignment(_box_problem(lo, hi, inside), inside).tolist()


def test_unreachable_hops_come_back_infeasible_with_a_reason():
    scn = wall_scenario()
    _, prob = _problem(scn)
    blocked = prob.with_allowed(np.zeros_like(prob.allowed), "none")
    sol = ao.solve_corridor_problem(blocked, "scip", time_limit=10)
    assert sol.status is ao.Status.INFEASIBLE
    assert "hop" in sol.message


def test_a_missing_backend_becomes_a_status(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyscipopt", None)
    _, prob = _problem(wall_scenario())
    sol = ao.solve_corridor_problem(prob, "scip", time_limit=10)
    assert sol.status is ao.Status.FAILED
    assert "unavailable" in sol.message


def test_bad_backend_and_form_names_are_rejected():
    _, prob = _problem(wall_scenario())
    with pytest.raises(ao.InputError, match="backend"):
        ao.solve_corridor_problem(prob, "gurobi")
    with pytest.raises(ao.InputError, match="form"):
        ao.to_conic_mip(prob, "tight")
    with pytest.raises(ao.InputError, match="compact"):
        ao.solve_corridor_problem(prob, "highs", compact="yes")
    with pytest.raises(ao.InputError, match="topology_compact"):
        ao.RefineOptions(topology_compact=1)


def test_the_topology_search_writes_the_compact_model_and_micp_the_full_one(monkeypatch):
    from arm2air_opt.refine import _context

    written = []
    solve_it = _context.solve_corridor_problem

    def spy(problem, backend, **kw):
        written.append(kw["compact"])
        return solve_it(problem, backend, **kw)

    monkeypatch.setattr(_context, "solve_corridor_problem", spy)
    scn = wall_scenario()
    never_passes = dict(quality_slack=-0.1, learned_slack=None)     # so the search always runs
    res = ao.solve(scn, options=ao.RefineOptions(**never_passes), time_limit=60)
    assert res.solver.topology_search and written and all(written)
    written.clear()
    ao.solve(scn, options=ao.RefineOptions(**never_passes, topology_compact=False), time_limit=60)
    assert written and not any(written)
    written.clear()
    ao.solve(scn, method="micp", time_limit=60)
    assert written == [False]


# ------------------------------------------------------------------ NLP


def _nlp_point(scn, rng):
    nlp = ao.refinement_nlp(scn.relays, 6)
    corridors, prob = _problem(scn)
    sol = ao.solve_corridor_problem(prob, "scip", time_limit=60)
    A, b = prob.region_halfspaces(sol.assignment)
    p = nlp.parameters(scn, sol.relays, A, b, ao.NLPWeights(delay=0.05, move=1e-3))
    w = nlp.initial_point(p, sol.relays + rng.normal(0, 0.3, sol.relays.shape))
    return nlp, p, w, sol, A, b


def test_nlp_gradients_equal_finite_differences():
    import casadi as ca

    scn = wall_scenario()
    nlp, p, w, *_ = _nlp_point(scn, np.random.default_rng(0))
    wv = ca.MX.sym("w", nlp.n_w)
    grad = ca.Function("grad", [wv], [ca.gradient(nlp.f_fun(wv, p), wv)])
    jac = ca.Function("jac_g", [wv], [ca.jacobian(nlp.g_fun(wv, p), wv)])
    G = np.asarray(grad(w)).ravel()
    J = np.asarray(jac(w))
    h = 1e-6
    for k in range(nlp.n_w):
        e = np.zeros(nlp.n_w)
        e[k] = h
        fd_f = (float(nlp.f_fun(w + e, p)) - float(nlp.f_fun(w - e, p))) / (2 * h)
        fd_g = (np.asarray(nlp.g_fun(w + e, p)).ravel() - np.asarray(nlp.g_fun(w - e, p)).ravel()) / (2 * h)
        assert fd_f == pytest.approx(G[k], rel=1e-5, abs=1e-7)
        np.testing.assert_allclose(fd_g, J[:, k], rtol=1e-5, atol=1e-6)


def test_nlp_capacity_is_the_channel_models_shannon_capacity():
    scn = wall_scenario()
    nlp, p, w, *_ = _nlp_point(scn, np.random.default_rng(1))
    chain = np.vstack([scn.gateway, w[:-1].reshape(-1, 3), scn.target])
    d = np.linalg.norm(np.diff(chain, axis=0), axis=1)
    # The NLP smooths d = sqrt(q + 1e-6 m^2) so that it is differentiable at q = 0; at
    # metre-scale hops that shifts the capacity by about 1e-8 relative.
    np.testing.assert_allclose(np.asarray(nlp.cap_fun(w, p)).ravel() * 1e6, scn.channel.capacity_bps(d), rtol=1e-7)


def test_warm_restart_from_the_optimum_converges_in_few_iterations():
    scn = wall_scenario()
    nlp, _, _, sol, A, b = _nlp_point(scn, np.random.default_rng(2))
    cold = nlp.solve(scn, sol.relays + 0.5, sol.relays, A, b)
    assert cold.status is ao.Status.OPTIMAL
    primal = nlp.solve(scn, cold.relays, sol.relays, A, b)
    dual = nlp.solve(scn, cold.relays, sol.relays, A, b, duals=(cold.lam_x, cold.lam_g))
    assert dual.status is ao.Status.OPTIMAL and primal.status is ao.Status.OPTIMAL
    assert dual.iterations <= 10 and dual.iterations < cold.iterations
    # A primal-only restart of an interior-point method gains little; it must still land on
    # the same optimum.
    for again in (dual, primal):
        assert again.objective == pytest.approx(cold.objective, rel=1e-7)
        np.testing.assert_allclose(again.relays, cold.relays, atol=1e-3)


def test_a_start_near_the_optimum_reaches_the_same_optimum_with_a_small_barrier():
    """From the assignment's cone-program chain (how ``arm2air`` starts its polishes), the
    ``near_optimum`` solve lands where the default cold solve does."""
    scn = wall_scenario()
    nlp, _, _, sol, A, b = _nlp_point(scn, np.random.default_rng(3))
    problem = ao.build_corridor_problem(scn, ao.free_space_corridors(scn))
    cone = ao.assignment_bound(problem, sol.assignment)
    default = nlp.solve(scn, cone.relays, cone.relays, A, b)
    near = nlp.solve(scn, cone.relays, cone.relays, A, b, near_optimum=True)
    assert default.status is ao.Status.OPTIMAL and near.status is ao.Status.OPTIMAL
    assert near.objective == pytest.approx(default.objective, rel=1e-7)
    np.testing.assert_allclose(near.relays, default.relays, atol=1e-3)


def test_nlp_weights_are_validated():
    with pytest.raises(ao.InputError, match="weights.delay"):
        ao.NLPWeights(delay=-1.0)


# ------------------------------------------------------------------ solve()


@pytest.mark.parametrize("method", ["arm2air", "micp", "nlp"])
def test_solve_on_an_empty_city_gives_the_even_straight_chain(method):
    scn = empty_scenario()
    res = ao.solve(scn, method=method, warm_start=ao.StraightLineStart(), time_limit=60)
    assert res.status in (ao.Status.OPTIMAL, ao.Status.FEASIBLE), res.message
    d_opt = np.linalg.norm(scn.target - scn.gateway) / scn.n_hops
    assert res.metrics.d_max_m == pytest.approx(d_opt, rel=2e-3)


@pytest.mark.parametrize("method", ["arm2air", "micp"])
def test_solve_on_the_wall_reaches_the_certified_detour(method):
    scn = wall_scenario()
    res = ao.solve(scn, method=method, time_limit=60)
    assert res.feasible, res.message
    d_opt = _wall_detour_optimum(scn)
    # Within 1 % of the certified optimum's bottleneck capacity.
    assert res.metrics.c_bot_bps >= 0.99 * float(scn.channel.capacity_bps(d_opt))
    if method == "micp":
        # The corridor model's optimum is proven; the free hops then go beyond the model, and
        # the verifier's own bound (the detour) leaves a gap: feasible, with both named.
        assert res.solver.certified and res.solver.mi_longest_hop_m == pytest.approx(d_opt, rel=1e-3)
        cert = res.solver.certificate
        assert res.status is ao.Status.FEASIBLE and cert["model"] == "corridor"
        assert cert["bound_m"] == pytest.approx(d_opt, rel=1e-3) and cert["gap"] < 0 < cert["verifier_gap"]
        assert res.metrics.d_max_m < d_opt and cert["verifier_bound"] == "detour"


def test_every_reported_feasible_chain_passes_an_independent_verifier():
    # Judged by a checker written apart from the package (slab clipping against the grown
    # boxes, the rate from the channel's fields), not by the evaluate() that solve() ran.
    scn = ao.generate_city("downtown", 3)
    feasible = 0
    for method, start in (("arm2air", ao.CoarseChainStart()), ("nlp", ao.StraightLineStart()),
                          ("nlp", ao.CoarseChainStart())):
        res = ao.solve(scn, method=method, warm_start=start, time_limit=60)
        assert res.chain is not None and res.metrics is not None, (method, res.message)
        broken = box_city_violations(scn, res.chain)
        reported = res.status in (ao.Status.OPTIMAL, ao.Status.FEASIBLE)
        assert reported == (not broken) == res.feasible, (method, res.status, broken, res.message)
        np.testing.assert_allclose(res.metrics.hop_dist_m, np.linalg.norm(np.diff(res.chain, axis=0), axis=1),
                                   rtol=1e-12)
        feasible += reported
    assert feasible >= 1     # the arm2air pipeline from the coarse chain finds one on this map


def test_a_target_beyond_reach_is_infeasible_with_a_reason():
    scn = wall_scenario(relays=2)
    res = ao.solve(scn, time_limit=10)
    assert res.status is ao.Status.INFEASIBLE
    assert "beyond 3 hops" in res.message
    assert res.chain is None and set(res.timings_s) == {"total"}     # decided before any corridor work


def test_a_warm_start_of_the_wrong_shape_is_rejected():
    class Bad:
        def propose(self, scenario):
            return np.zeros((3, 3))

    with pytest.raises(ao.InputError, match="warm_start"):
        ao.solve(wall_scenario(), warm_start=Bad())
    with pytest.raises(ao.InputError, match="method"):
        ao.solve(wall_scenario(), method="simplex-9d")
    with pytest.raises(ao.InputError, match="time_limit"):
        ao.solve(wall_scenario(), time_limit=0)


def test_default_warm_start_falls_back_to_the_coarse_chain(monkeypatch):
    from conftest import enclosed_gateway_scenario

    import arm2air_opt.refine._warmstart as ws

    monkeypatch.setattr(ws, "entry_points", lambda group: [])
    monkeypatch.setattr(ws, "_registered", None)
    monkeypatch.setattr(ws, "_loaded_once", False)
    start = ws.default_warm_start()
    assert isinstance(start, ao.CoarseChainStart) and ws.default_warm_start_loaded()
    # it proposes the coarse grid chain's relays: a verified chain around the wall
    scn = wall_scenario()
    coarse = ao.coarse_chain(scn)
    assert coarse.status is ao.Status.FEASIBLE
    relays = start.propose(scn)
    np.testing.assert_array_equal(relays, coarse.chain[1:-1])
    assert relays.shape == (scn.relays, 3) and ao.evaluate(scn, ao.as_chain(scn, relays)).feasible
    # where the grid has no route (a walled-in gateway), the straight line
    enclosed = enclosed_gateway_scenario()
    assert ao.coarse_chain(enclosed).chain is None
    np.testing.assert_array_equal(start.propose(enclosed), ao.straight_chain(enclosed)[1:-1])

    class Broken:                                   # a registered provider that cannot load
        name = "broken"

        def load(self):
            raise ImportError("no such module")

    monkeypatch.setattr(ws, "entry_points", lambda group: [Broken()])
    monkeypatch.setattr(ws, "_registered", None)
    with pytest.warns(RuntimeWarning, match="'broken' unavailable"):
        assert isinstance(ws.default_warm_start(), ao.CoarseChainStart)


def test_cli_solve_writes_a_result(tmp_path):
    scn_path = ao.save_scenario(wall_scenario(), tmp_path / "wall.json")
    out = tmp_path / "result.json"
    assert cli(["solve", str(scn_path), "--method", "micp", "--out", str(out)]) == 0
    res = ao.Result.load(out)
    assert res.status is ao.Status.FEASIBLE and res.feasible and res.solver.certified
    assert res.solver.certificate["model"] == "corridor"
    warm = tmp_path / "warm.json"
    warm.write_text(json.dumps(res.chain.tolist()))
    out2 = tmp_path / "warm_result.json"
    assert cli(["solve", str(scn_path), "--warm", str(warm), "--out", str(out2)]) == 0
    assert ao.Result.load(out2).feasible


def test_the_fast_path_takes_a_chain_a_micrometre_outside_its_regions():
    """Backends meet constraints to about 1e-6 (SCIP's optimum of val map 2 sits that far
    outside its regions, the slow test below): such a chain must still count as lying in its
    regions, so that the fast path alone refines it. Here the wall map's optimum, each relay
    that touches a face of its hop's region pushed 1e-6 m out through it."""
    scn = wall_scenario()
    in_regions = ao.RefineOptions(free_hop_rounds=0, topology_steps=())      # the corridor stages alone
    certified = ao.solve(scn, method="micp", time_limit=60, options=in_regions)
    assert certified.solver.certified, certified.message
    problem = ao.build_corridor_problem(scn, ao.free_space_corridors(scn))
    chain = certified.chain.copy()
    assignment = ao.infer_assignment(problem, chain)
    pushed = 0
    for i in range(1, scn.relays + 1):
        a, b = problem.A[assignment[i - 1]], problem.b[assignment[i - 1]]
        real = np.linalg.norm(a, axis=1) > 0
        slack = np.where(real, a @ chain[i] - b, -np.inf)
        j = int(np.argmax(slack))
        if slack[j] > -1e-3:
            normal = a[j] / np.linalg.norm(a[j])
            chain[i] += (1e-6 - slack[j] / np.linalg.norm(a[j])) * normal
            pushed += 1
    assert pushed >= 1
    assert ao.infer_assignment(problem, chain) is not None
    fast = ao.solve(scn, warm_start=ao.ChainStart(chain), time_limit=60, options=in_regions)
    assert fast.feasible, fast.message
    assert "mi" not in fast.solver
    assert fast.metrics.d_max_m == pytest.approx(certified.solver.mi_longest_hop_m, rel=1e-4)


@pytest.mark.slow
def test_the_fast_path_takes_a_mixed_integer_chain_as_it_is():
    # Backends meet constraints to about 1e-6; their chains must still be recognised as
    # lying in their regions, so that the fast path alone refines them. (40 s of SCIP: the
    # test above checks the same on a hand-pushed chain in the default run.)
    family, seed = ao.split_specs("val")[2]        # a map whose optimum sits ~1e-6 outside
    scn = ao.generate_city(family, seed, split="val")
    in_regions = ao.RefineOptions(free_hop_rounds=0, topology_steps=())      # the corridor stages alone
    certified = ao.solve(scn, method="micp", time_limit=60, options=in_regions)
    fast = ao.solve(scn, warm_start=ao.ChainStart(certified.chain), time_limit=60, options=in_regions)
    assert fast.feasible, fast.message
    assert "mi" not in fast.solver                      # no mixed-integer solve was needed
    assert fast.metrics.d_max_m == pytest.approx(certified.solver.mi_longest_hop_m, rel=1e-4)


def test_micp_keeps_time_for_the_polish_of_a_timed_out_incumbent(monkeypatch):
    """The backend gets the budget less a reserve for the polish, so that the incumbent of a
    backend that runs to its limit (which knows no pairwise separation) is still polished
    and verified, not refused at the deadline."""
    from dataclasses import replace as with_fields

    from arm2air_opt.refine import _context

    scn = wall_scenario()
    exact = ao.solve_corridor_problem(ao.build_corridor_problem(scn, ao.free_space_corridors(scn)), "scip",
                                      time_limit=60)
    limits = []

    def runs_to_its_limit(problem, backend, *, form, time_limit, options=None, compact=False):
        limits.append(time_limit)
        return with_fields(exact, status=ao.Status.TIMEOUT, message="time limit reached")

    monkeypatch.setattr(_context, "solve_corridor_problem", runs_to_its_limit)
    res = ao.solve(scn, method="micp", time_limit=5.0)
    assert limits and limits[0] <= 0.9 * 5.0 + 1e-9          # the reserve was kept
    assert res.status is ao.Status.FEASIBLE and res.solver.nlp_solves >= 1 and "ran_out_in" not in res.solver
    assert res.solver.nlp_status[0] == "Solve_Succeeded"           # the incumbent's polish, then free hops
    assert res.solver.certified is False and "time limit reached" in res.message


def test_the_repair_is_the_cheapest_sequence_of_meeting_regions():
    """Against enumeration on random box sets: the repair's regions meet from hop to hop and
    cost no more than any sequence that does (violation weighs _VIOLATION_WEIGHT per metre,
    slack inside earns one)."""
    from arm2air_opt.model._corridor_model import _VIOLATION_WEIGHT, _hop_slack

    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(40):
        lo = rng.uniform(0, 8, size=(6, 3))
        hi = lo + rng.uniform(1, 5, size=(6, 3))
        chain = rng.uniform(0, 10, size=(5, 3))
        prob = _box_problem(lo, hi, chain)
        slack = _hop_slack(prob, chain)
        cost = np.where(slack >= 0, -slack, -_VIOLATION_WEIGHT * slack)
        meeting = [seq for seq in itertools.product(range(6), repeat=prob.n_hops)
                   if all(prob.adjacent[a, b] for a, b in zip(seq[:-1], seq[1:]))]
        if not meeting:
            continue
        checked += 1
        cheapest = min(sum(cost[h, r] for h, r in enumerate(seq)) for seq in meeting)
        repaired = ao.nearest_assignment(prob, chain)
        assert all(prob.adjacent[a, b] for a, b in zip(repaired[:-1], repaired[1:]))
        assert sum(cost[h, r] for h, r in enumerate(repaired)) <= cheapest + 1e-9
    assert checked >= 20


def test_overfly_candidates_fly_at_the_ceiling_displaced_in_growing_steps_to_both_sides():
    from arm2air_opt.refine._pipeline import _candidates

    scn = wall_scenario()
    warm = ao.straight_chain(scn)[1:-1]
    proposals = ao.Proposals(warm[None], ("warm",))
    base = [label for label, _ in _candidates(scn, proposals, warm, 0, lambda: None)]
    got = list(_candidates(scn, proposals, warm, 0, lambda: None, 5))
    assert [label for label, _ in got[:len(base)]] == base
    overfly = got[len(base):]
    assert len(overfly) == 5 and all(label.startswith("overfly ") for label, _ in overfly)
    ceiling = scn.workspace.z_max - 0.3
    side = np.array([0.0, 1.0, 0.0])        # the wall map's gateway-target axis is +x
    mid = scn.relays // 2
    offsets = []
    for _, relays in overfly:
        assert np.allclose(relays[:, 2], ceiling)
        assert np.allclose(relays[:, 0], warm[:, 0])       # displaced sideways only
        offsets.append(float((relays[mid] - warm[mid]) @ side))
    span = float(np.linalg.norm(scn.target - scn.gateway))
    peak = np.sin(np.pi * (mid + 1) / (scn.relays + 1))
    assert np.allclose(np.abs(offsets) / (span * peak), [0.0, 0.06, 0.06, 0.12, 0.12])
    assert offsets[1] * offsets[2] < 0 and offsets[3] * offsets[4] < 0


def test_candidate_counts_must_be_non_negative_integers():
    for name in ("lateral_samples", "overfly_samples", "adjust_rounds", "region_graph_sweeps"):
        for bad in (-1, 1.5, True, "3"):
            with pytest.raises(ao.InputError, match=name):
                ao.RefineOptions(**{name: bad})
    with pytest.raises(ao.InputError, match="region_graph_sweeps"):
        ao.RefineOptions(region_graph_sweeps=0)
