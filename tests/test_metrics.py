import numpy as np
import pytest

import arm2air_opt as ao
from conftest import detour_chain, wall_scenario


def test_straight_chain_through_the_wall_is_infeasible_and_names_the_blocked_hops(wall):
    m = ao.evaluate(wall, ao.straight_chain(wall))
    # relays at x = 5 + 10 k: hop 3 runs x 35 -> 45, hop 4 x 45 -> 55; both cross x in [40, 50]
    assert m.hop_los.tolist() == [True, True, True, False, False, True, True, True]
    assert m.hop_blockers[3] == (0,) and m.hop_blockers[4] == (0,) and m.hop_blockers[0] == ()
    assert not m.feasible and m.c_bot_bps == 0.0 and m.c_eff_bps == 0.0
    assert m.constraints["los"] is False and m.constraints["range"] is True
    reasons = m.violations(wall)
    assert any("hop 3 (relay 3 -> relay 4): no line of sight, blocked by building 0 (wall)" in r for r in reasons)
    assert len([r for r in reasons if "line of sight" in r]) == 2


def test_blocked_hops_numbers_each_blocked_hop_of_each_chain(wall):
    chains = np.stack([detour_chain(wall), ao.straight_chain(wall)])
    hop, part = ao.blocked_hops(wall, chains)
    n_hops = chains.shape[1] - 1
    assert sorted(hop.tolist()) == [n_hops + 3, n_hops + 4] and set(part.tolist()) == {0}   # the second chain's hops 3, 4
    assert ao.blocked_hops(wall, chains[:, :5])[0].tolist() == [4 + 3]    # shorter chains number their own hops
    with pytest.raises(ao.ChainError, match="chains"):
        ao.blocked_hops(wall, chains[0])


def test_metrics_of_a_hand_built_chain(wall):
    chain = detour_chain(wall)
    m = ao.evaluate(wall, chain, prior=ao.straight_chain(wall))
    d = np.linalg.norm(np.diff(chain, axis=0), axis=1)
    ch = wall.channel
    c = ch.bandwidth_hz * np.log2(1 + ch.snr_at_1m / d**ch.pathloss_exponent)
    assert m.feasible, m.violations(wall)
    np.testing.assert_allclose(m.hop_dist_m, d, rtol=1e-14)
    np.testing.assert_allclose(m.hop_capacity_bps, c, rtol=1e-12)
    assert m.c_bot_bps == pytest.approx(c.min(), rel=1e-12)
    assert m.c_eff_bps == m.c_bot_bps
    assert m.delay_s == pytest.approx(np.sum(1e6 / c) + 8 * 2e-3, rel=1e-12)
    assert m.d_max_m == pytest.approx(d.max()) and m.length_m == pytest.approx(d.sum())
    assert m.hop_dist_var_m2 == pytest.approx(np.var(d)) and m.capacity_var_bps2 == pytest.approx(np.var(c))
    straight = ao.straight_chain(wall)
    assert m.move_m == pytest.approx(np.mean(np.linalg.norm(chain[1:-1] - straight[1:-1], axis=1)))
    pair = np.linalg.norm(chain[:, None] - chain[None], axis=2)
    pair[0, -1] = pair[-1, 0] = np.inf
    np.fill_diagonal(pair, np.inf)
    assert m.min_separation_m == pytest.approx(pair.min())


def test_each_hard_constraint_is_flagged(wall):
    base = detour_chain(wall)
    too_high = base.copy()
    too_high[2, 2] = 12.0  # above the corridor top (10) but inside the workspace (16)
    m = ao.evaluate(wall, too_high)
    assert m.relay_altitude_ok.tolist() == [True, False, True, True, True, True, True]
    assert m.relay_in_workspace.all() and not m.feasible

    outside = base.copy()
    outside[4, 1] = 95.0
    m = ao.evaluate(wall, outside)
    assert not m.relay_in_workspace[3] and not m.feasible

    crowded = base.copy()
    crowded[2] = crowded[1] + [0.5, 0.0, 0.0]
    m = ao.evaluate(wall, crowded)
    assert (1, 2) in m.separation_violations and not m.constraints["separation"]

    stretched = base.copy()
    stretched[1] = [15.0, 30.0, 4.0]  # gateway -> relay 1 is sqrt(100 + 225 + 1) > 13.5
    m = ao.evaluate(wall, stretched)
    assert not m.hop_in_range[0] and not m.hop_rate_ok[0] and not m.feasible

    moved_end = base.copy()
    moved_end[-1] += 1.0
    m = ao.evaluate(wall, moved_end)
    assert not m.endpoints_ok and not m.feasible


def test_range_and_rate_tolerances_accept_a_hop_of_exactly_r_max():
    scn = wall_scenario(relays=1, buildings=())
    chain = np.array([scn.gateway, scn.gateway + [13.5, 0.0, 0.0], scn.target])
    m = ao.evaluate(scn, chain)
    assert m.hop_in_range[0] and m.hop_rate_ok[0]
    chain[1, 0] += 1e-3
    m = ao.evaluate(scn, chain)
    assert not m.hop_in_range[0] and not m.hop_rate_ok[0]


def test_batched_equals_looped():
    scn = ao.generate_city("highclutter", 3)
    rng = np.random.default_rng(0)
    base = ao.coarse_chain(scn).chain
    chains = np.repeat(base[None], 64, axis=0)
    scale = np.where(np.arange(64) % 2 == 0, 0.05, 3.0)[:, None, None]  # mild and wild perturbations
    chains[:, 1:-1] += scale * rng.normal(size=chains[:, 1:-1].shape)
    prior = ao.straight_chain(scn)
    batch = ao.evaluate_many(scn, chains, prior)
    assert 0 < batch.feasible.sum() < len(chains)  # both outcomes are exercised
    for k in range(len(chains)):
        assert batch[k] == ao.evaluate(scn, chains[k], prior)


def test_relays_only_are_completed_with_the_endpoints(wall):
    chain = detour_chain(wall)
    assert ao.evaluate(wall, chain[1:-1]) == ao.evaluate(wall, chain)


@pytest.mark.parametrize("bad", [np.zeros((5, 3)), np.zeros((9, 2)), [[0, 0, float("nan")]] * 9, "chain"])
def test_bad_chains_raise_chain_error(wall, bad):
    with pytest.raises(ao.ChainError):
        ao.evaluate(wall, bad)
