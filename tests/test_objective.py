"""J is written once (refine/_objective.py): the refinement NLP's objective and the verified
score of a chain must agree, term by term and weight by weight."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt.refine._nlp import _DIST_EPS_M2
from arm2air_opt.refine._objective import MBIT, objective_value

# Scenarios of several families, relay counts and scales (each scale has its own channel).
MAPS = [
    ("uniform", 0, {}),
    ("grid", 1, {}),
    ("downtown", 2, {"relays": 5}),
    ("highclutter", 3, {}),
    ("canyon", 4, {"relays": 9, "scale_h": 2.0}),
]
WEIGHTS = [ao.NLPWeights(), ao.NLPWeights(0.0, 0.0), ao.NLPWeights(0.7, 0.0), ao.NLPWeights(0.0, 0.05),
           ao.NLPWeights(3.0, 0.2)]


@pytest.fixture(scope="module", params=MAPS, ids=lambda m: f"{m[0]}-{m[1]}")
def solved(request):
    family, seed, kwargs = request.param
    scn = ao.generate_city(family, seed, **kwargs)
    res = ao.solve(scn, time_limit=60)
    assert res.chain is not None
    return scn, res.chain[1:-1]


def _nlp_and_verified(scn, relays, prior, weights):
    """f_NLP at (relays, s = verified c_bot), the verified J, and the verified metrics."""
    nlp = ao.refinement_nlp(scn.relays, 6)
    # The objective reads no region rows: none are given (the NLP pads them with 0.x <= 1).
    p = nlp.parameters(scn, prior, np.zeros((scn.n_hops, 0, 3)), np.zeros((scn.n_hops, 0)), weights)
    m = ao.evaluate(scn, relays)
    f = float(nlp.f_fun(np.append(np.ravel(relays), m.c_bot_bps / MBIT), p))
    return f, objective_value(m.c_bot_bps, m.delay_s, relays, prior, weights), m


def _offset(scn, weights) -> float:
    """The constant the NLP leaves out: the weighted processing delay of N+1 hops."""
    return weights.delay * scn.n_hops * scn.channel.proc_delay_s


def _smoothing_tol(scn, m, weights) -> float:
    """The NLP's d = sqrt(d^2 + eps) overstates a hop by at most eps / (2 d^2) relative, which
    changes c_h (and so L / c_h) by at most alpha times that; the rest is float rounding."""
    rel = scn.channel.pathloss_exponent * _DIST_EPS_M2 / (2 * float(np.min(m.hop_dist_m)) ** 2)
    return 1.01 * rel * weights.delay * m.delay_s


def _los_chains(scn, relays, rng, want=12, tries=300):
    """The solved relays and random perturbations of them, those whose every hop has line of
    sight and a capacity above eps_c (where the NLP's delay is the verifier's, see _objective)."""
    out = [relays]
    for _ in range(tries):
        if len(out) > want:
            break
        moved = rng.random(len(relays)) < rng.uniform(0.2, 1.0)    # some relays, or all
        cand = relays + moved[:, None] * rng.normal(0.0, rng.uniform(0.02, 0.6), relays.shape)
        m = ao.evaluate(scn, cand)
        if m.hop_los.all() and np.all(m.hop_capacity_bps > scn.channel.eps_c_bps):
            out.append(cand)
    return out


def test_nlp_objective_at_the_verified_bottleneck_is_the_verified_j(solved):
    scn, relays = solved
    rng = np.random.default_rng(0)
    chains = _los_chains(scn, relays, rng)
    assert len(chains) > 12
    for chain in chains:
        prior = chain + rng.normal(0.0, 0.5, chain.shape)
        for w in WEIGHTS + [ao.NLPWeights(float(rng.uniform(0, 2)), float(rng.uniform(0, 0.1)))]:
            f, J, m = _nlp_and_verified(scn, chain, prior, w)
            scale = m.c_bot_bps / MBIT + w.delay * m.delay_s + w.move * float(np.sum((chain - prior) ** 2))
            assert abs(f + _offset(scn, w) - J) <= 1e-12 * scale + _smoothing_tol(scn, m, w), (w, f, J)
            # The allowance itself is small: at most 1e-6 of the delay term on these hops.
            assert _smoothing_tol(scn, m, w) <= 1e-6 * abs(w.delay * m.delay_s)


def test_with_no_secondary_weight_both_are_minus_the_bottleneck_in_mbit_per_s(solved):
    scn, relays = solved
    f, J, m = _nlp_and_verified(scn, relays, relays + 1.0, ao.NLPWeights(0.0, 0.0))
    assert m.c_bot_bps > 0
    assert f == -m.c_bot_bps / 1e6
    assert J == -m.c_bot_bps / 1e6


@pytest.mark.parametrize("name", ["delay", "move"])
def test_each_weight_moves_both_sides_together(solved, name):
    """Raising one weight raises the NLP's objective and J by the same term times the step: a
    weight dropped (or doubled) on either side fails here."""
    scn, relays = solved
    rng = np.random.default_rng(7)
    prior = relays + rng.normal(0.0, 0.5, relays.shape)
    base = ao.NLPWeights()
    values = [0.0, 0.02, 0.5, 4.0]
    f, J, tol = [], [], []
    for value in values:
        w = replace(base, **{name: value})
        fi, Ji, m = _nlp_and_verified(scn, relays, prior, w)
        f.append(fi + _offset(scn, w))
        J.append(Ji)
        tol.append(1e-12 * (abs(Ji) + 1) + _smoothing_tol(scn, m, w))
        assert abs(f[-1] - J[-1]) <= tol[-1]
    term = m.delay_s if name == "delay" else float(np.sum((relays - prior) ** 2))
    assert term > 0.1  # the term a dropped weight would lose is not negligible
    for k in range(1, len(values)):
        step = values[k] - values[0]
        assert abs((J[k] - J[0]) - step * term) <= 1e-12 * (abs(J[k]) + abs(J[0]) + 1)
        assert abs((f[k] - f[0]) - step * term) <= tol[k] + tol[0]


def test_objective_value_measures_movement_from_the_prior_only_when_given(solved):
    scn, relays = solved
    m = ao.evaluate(scn, relays)
    w = ao.NLPWeights(0.1, 0.3)
    no_prior = objective_value(m.c_bot_bps, m.delay_s, relays, None, w)
    assert no_prior == objective_value(m.c_bot_bps, m.delay_s, relays, relays, w)
    assert no_prior == -m.c_bot_bps / 1e6 + 0.1 * m.delay_s
    moved = relays.copy()
    moved[0] += [3.0, 4.0, 0.0]
    assert objective_value(m.c_bot_bps, m.delay_s, relays, moved, w) == pytest.approx(no_prior + 0.3 * 25.0, rel=1e-14)


def test_the_solve_context_scores_a_candidate_by_the_shared_j(solved):
    scn, relays = solved
    options = ao.RefineOptions(weights=ao.NLPWeights(0.4, 0.03))
    ctx = ao.SolveContext(scn, method="arm2air", time_limit=10.0, options=options)
    prior = relays + 0.5
    for given in (prior, None):
        cand = ctx.verify("given", relays, given)
        J = objective_value(cand.metrics.c_bot_bps, cand.metrics.delay_s, relays, given, options.weights)
        assert cand.score == J
