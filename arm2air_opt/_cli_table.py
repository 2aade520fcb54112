"""The table that ``python -m arm2air_opt evaluate`` prints: one row per hop, then the
chain's metrics, its hard constraints and their violations."""

from __future__ import annotations

from .scene._metrics import Metrics
from .scene._scenario import Scenario

__all__ = ["metrics_table"]


def metrics_table(scn: Scenario, label: str, m: Metrics) -> str:
    n = scn.relays

    def name(i: int) -> str:
        return "g" if i == 0 else "t" if i == n + 1 else f"r{i}"

    lines = [f"chain: {label}   N={n}   r_max={scn.r_max:g} m   d_safe={scn.d_safe:g} m   "
             f"c_min={scn.channel.min_rate_bps / 1e6:g} Mbit/s",
             f"{'hop':>4} {'from-to':>8} {'dist m':>9} {'LoS':>4} {'range':>6} {'Mbit/s':>9} {'rate':>5}"]
    for h in range(n + 1):
        lines.append(f"{h:>4} {name(h) + '-' + name(h + 1):>8} {m.hop_dist_m[h]:9.3f} {_yn(m.hop_los[h]):>4} "
                     f"{_yn(m.hop_in_range[h]):>6} {m.hop_capacity_bps[h] / 1e6:9.3f} {_yn(m.hop_rate_ok[h]):>5}")
    lines += [
        "",
        f"feasible            {_yn(m.feasible)}",
        f"bottleneck C_bot    {m.c_bot_bps / 1e6:.3f} Mbit/s   (effective {m.c_eff_bps / 1e6:.3f})",
        f"end-to-end delay    {m.delay_s * 1e3:.2f} ms",
        f"length              {m.length_m:.3f} m",
        f"D_max               {m.d_max_m:.3f} m",
        f"hop-distance var    {m.hop_dist_var_m2:.3f} m^2",
        f"capacity var        {m.capacity_var_bps2 / 1e12:.3f} Mbit^2/s^2",
        f"min separation      {m.min_separation_m:.3f} m",
    ]
    if m.move_m is not None:
        lines.append(f"Move (mean)         {m.move_m:.3f} m")
    lines.append("constraints         " + "  ".join(f"{k}:{_yn(v)}" for k, v in m.constraints.items()))
    violations = m.violations(scn)
    if violations:
        lines += ["", "violations:"] + [f"  - {v}" for v in violations]
    return "\n".join(lines)


def _yn(flag) -> str:
    return "yes" if flag else "NO"
