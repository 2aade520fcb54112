"""The paper's figures from study outputs: representative chains, search cost, metric boxes.

Studies call these with their result rows (dicts, e.g. read back from a results CSV, so
values may be strings; blanks and non-numbers are skipped) and get a
``matplotlib.figure.Figure`` back (headless, no pyplot); with ``out`` the PNG is written.

- :func:`plot_representative`: several maps side by side, planar row over 3D row, every
  method's chain on each (the paper's "Representative Arm2Air chains"); it lays its input out
  for :func:`plot_chains_grid`, which draws it.
- :func:`plot_search_cost`: median planning time of paired 2D and 3D searches per map scale
  and method, logarithmic axis (the paper's Fig. 2), optionally a second panel of expanded
  states.
- :func:`plot_metric_boxes`: one box plot per communication metric, one box per method.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._errors import InputError
from ..scene._scenario import Scenario
from ._plotting import _DPI, _PALETTE, plot_chains_grid

__all__ = ["METRIC_LABELS", "plot_representative", "plot_search_cost", "plot_metric_boxes"]

METRIC_LABELS: dict[str, tuple[str, float]] = {
    # row key: (axis label, factor from the row's SI value to the unit in the label)
    "c_bot_bps": ("$C_\\mathrm{bot}$ [Mbit/s]", 1e-6),
    "c_eff_bps": ("effective $C_\\mathrm{bot}$ [Mbit/s]", 1e-6),
    "capacity_var_bps2": ("$\\sigma_C^2$ [Mbit$^2$/s$^2$]", 1e-12),
    "d_max_m": ("$D_\\mathrm{max}$ [m]", 1.0),
    "hop_dist_var_m2": ("$\\sigma_D^2$ [m$^2$]", 1.0),
    "move_m": ("Move [m]", 1.0),
    "delay_s": ("delay [ms]", 1e3),
    "length_m": ("length [m]", 1.0),
    "time_s": ("median time [s]", 1.0),
    "expanded": ("median expanded states", 1.0),
}
"""How :func:`plot_metric_boxes` and :func:`plot_search_cost` label (and scale) known keys;
any other key is plotted as it is, labelled by its name."""

_DIMS = ("2d", "3d")


# ----------------------------------------------------------------------------- (a) chains


def plot_representative(scenarios, chains_by_method, out=None, *, titles=None, ncols: int | None = None,
                        show_blocked: bool = True):
    """Representative chains: one column per map, planar view over 3D view, every method's
    chain on each map (a method keeps its colour across maps).

    Args:
        scenarios: the maps, a sequence of :class:`Scenario`.
        chains_by_method: ``{method: [chain per map]}``, each list as long as ``scenarios``;
            a chain is (N+2, 3) or the N relays; None where the method returned no chain.
        out: PNG to write (parent folders are created); None writes nothing.
        titles: one title per map; default the map's family and seed (or CityJSON source).
        ncols: maps per row pair (default: all maps in one row pair).
        show_blocked: dash blocked hops red and give each chain's status in the legend.

    Returns:
        The Figure (one subfigure per map; each holds a planar and a 3D axes).
    """
    scenarios = list(scenarios)
    if not scenarios or not all(isinstance(s, Scenario) for s in scenarios):
        raise InputError("scenarios", scenarios, "must be a non-empty list of Scenarios")
    if not isinstance(chains_by_method, dict) or not chains_by_method:
        raise InputError("chains_by_method", chains_by_method, "must map each method to a list of chains")
    for method, chains in chains_by_method.items():
        if len(chains) != len(scenarios):
            raise InputError(f"chains_by_method[{method!r}]", len(chains),
                             f"must hold one chain (or None) per map: {len(scenarios)}")
    if titles is None:
        titles = [_map_title(s) for s in scenarios]
    titles = list(titles)
    if len(titles) != len(scenarios):
        raise InputError("titles", titles, f"must hold one title per map: {len(scenarios)}")
    items = []
    for k, scn in enumerate(scenarios):
        chains = {m: chains[k] for m, chains in chains_by_method.items() if chains[k] is not None}
        items.append((scn, chains, titles[k]))
    return plot_chains_grid(items, out, ncols=len(scenarios) if ncols is None else ncols,
                            show_blocked=show_blocked)


def _map_title(scn: Scenario) -> str:
    p = scn.provenance
    if p.family == "cityjson":
        return str(p.source)
    return p.family + ("" if p.seed is None else f" {p.seed}")


# ----------------------------------------------------------------------------- (b) search cost


def plot_search_cost(rows, out=None, *, values=("time_s", "expanded"), method_key: str = "method",
                     scale_key: str = "scale", dim_key: str = "dim"):
    """Median cost of paired 2D and 3D searches against map scale, log vertical axis.

    Args:
        rows: dicts with the method, the scale factor, the dimension and the values. The
            dimension is ``row[dim_key]`` ("2d"/"3d", or 2/3) or, without that key, the
            method name's suffix (``astar-2d``, ``astar-3d``).
        out: PNG to write; None writes nothing.
        values: the row keys to plot, one panel each (top to bottom); keys no row has are
            left out (e.g. ``expanded`` for a study that counts no states).

    Returns:
        The Figure: one axes per plotted value, sharing a (logarithmic) scale axis; per method
        one colour, 3D solid with circles, 2D dashed with squares.
    """
    from matplotlib.figure import Figure

    rows = list(rows)
    groups: dict[str, dict[tuple[str, str, float], list[float]]] = {v: {} for v in values}
    for i, row in enumerate(rows):
        method, dim = _method_dim(row, i, method_key, dim_key)
        scale = _number(row.get(scale_key))
        if scale is None:
            raise InputError(f"rows[{i}].{scale_key}", row.get(scale_key), "must be a number (the map scale)")
        for v in values:
            x = _number(row.get(v))
            if x is not None and x > 0:  # a log axis shows positive values only
                groups[v].setdefault((method, dim, scale), []).append(x)
    shown = [v for v in values if groups[v]]
    if not shown:
        raise InputError("rows", len(rows), f"hold no positive values of {list(values)}")

    methods = list(dict.fromkeys(m for v in shown for m, _, _ in groups[v]))
    colors = {m: _PALETTE[i % len(_PALETTE)] for i, m in enumerate(methods)}
    fig = Figure(figsize=(5.2, 2.9 * len(shown) + 0.6), layout="constrained")
    axes = fig.subplots(len(shown), 1, sharex=True, squeeze=False)[:, 0]
    for ax, v in zip(axes, shown):
        label, factor = METRIC_LABELS.get(v, (v, 1.0))
        for m in methods:
            for dim, style in (("3d", dict(ls="-", marker="o")), ("2d", dict(ls="--", marker="s", mfc="white"))):
                pts = sorted((s, float(np.median(xs)) * factor) for (mm, d, s), xs in groups[v].items()
                             if mm == m and d == dim)
                if pts:
                    xs, ys = zip(*pts)
                    ax.plot(xs, ys, color=colors[m], lw=1.6, ms=5, label=f"{m} {dim.upper()}", **style)
        ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, which="major", color="0.88", lw=0.6)
        ax.grid(True, which="minor", axis="y", color="0.95", lw=0.4)
    from matplotlib.ticker import NullLocator

    scales = sorted({s for v in shown for _, _, s in groups[v]})
    if scales[0] > 0:  # scales such as 1, 2, 5, 10, 20 spread evenly on a log axis
        axes[-1].set_xscale("log")
        axes[-1].xaxis.set_minor_locator(NullLocator())
    axes[-1].set_xticks(scales, [f"{s:g}x" for s in scales])
    axes[-1].set_xlabel("map scale")
    axes[0].legend(fontsize=8, ncols=2, frameon=False)
    _save(fig, out)
    return fig


def _method_dim(row: dict, i: int, method_key: str, dim_key: str) -> tuple[str, str]:
    if not isinstance(row, dict) or method_key not in row:
        raise InputError(f"rows[{i}].{method_key}", row, "is missing")
    method = str(row[method_key])
    if dim_key in row and str(row[dim_key]).strip():
        dim = str(row[dim_key]).strip().lower()
        dim = {"2": "2d", "3": "3d"}.get(dim, dim)
    else:
        base, _, dim = method.rpartition("-")
        method = base if dim.lower() in _DIMS else method
        dim = dim.lower()
    if dim not in _DIMS:
        raise InputError(f"rows[{i}].{dim_key}", row.get(dim_key, method),
                         "must be 2d or 3d (or the method name must end in -2d/-3d)")
    return method, dim


# ----------------------------------------------------------------------------- (c) metric boxes


def plot_metric_boxes(rows, metric_names, out=None, *, method_key: str = "method", methods=None):
    """Box plots of communication metrics: one axes per metric, one box per method.

    Args:
        rows: dicts with ``row[method_key]`` and the metric values (SI units, as the
            verifier writes them; :data:`METRIC_LABELS` converts the known ones for display).
        metric_names: the row keys to plot, left to right.
        out: PNG to write; None writes nothing.
        methods: the methods and their order (default: as they first appear in ``rows``).

    Returns:
        The Figure; its axes in ``metric_names`` order, each with one box per method that
        has a value (a method without any is left out of that axes).
    """
    from matplotlib.figure import Figure

    rows = list(rows)
    metric_names = [str(m) for m in metric_names]
    if not metric_names:
        raise InputError("metric_names", metric_names, "must name at least one metric")
    for i, row in enumerate(rows):
        if not isinstance(row, dict) or method_key not in row:
            raise InputError(f"rows[{i}].{method_key}", row, "is missing")
    order = list(dict.fromkeys(str(r[method_key]) for r in rows)) if methods is None else [str(m) for m in methods]
    if not order:
        raise InputError("rows", rows, "holds no rows")
    values = {(m, k): [] for m in order for k in metric_names}
    for row in rows:
        method = str(row[method_key])
        for k in metric_names:
            x = _number(row.get(k))
            if x is not None and (method, k) in values:
                values[(method, k)].append(x)
    if not any(values.values()):
        raise InputError("rows", len(rows), f"hold no numeric values of {metric_names}")

    colors = {m: _PALETTE[i % len(_PALETTE)] for i, m in enumerate(order)}
    ncols = len(metric_names)
    fig = Figure(figsize=(max(2.3 * ncols, 4.0), 3.2), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    for ax, k in zip(axes, metric_names):
        label, factor = METRIC_LABELS.get(k, (k, 1.0))
        present = [m for m in order if values[(m, k)]]
        data = [np.asarray(values[(m, k)]) * factor for m in present]
        if data:
            boxes = ax.boxplot(data, tick_labels=present, patch_artist=True, widths=0.6,
                               medianprops=dict(color="black", lw=1.2), flierprops=dict(ms=3))
            for patch, m in zip(boxes["boxes"], present):
                patch.set_facecolor(colors[m])
                patch.set_alpha(0.55)
        ax.set_title(label, fontsize=10)
        ax.tick_params(axis="x", labelrotation=30 if len(present) > 2 else 0, labelsize=8)
        ax.tick_params(axis="y", labelsize=8)
        ax.grid(True, axis="y", color="0.9", lw=0.6)
    _save(fig, out)
    return fig


# ----------------------------------------------------------------------------- helpers


def _number(value) -> float | None:
    """A finite float from a number or a numeric string; None for blanks and the rest."""
    if isinstance(value, bool) or value is None:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _save(fig, out) -> None:
    if out is None:
        return
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI)
