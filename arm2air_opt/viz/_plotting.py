"""Qualitative figures: a city seen from above and in 3D, with relay chains drawn on it.

Figures are built with ``matplotlib.figure.Figure`` directly (no pyplot, no GUI backend),
so they render headless; matplotlib is imported only when a figure is made.

Drawing conventions, shared by every figure here:

- buildings are grey, light to dark with height (one colorbar per map);
- each chain has one colour (the same in both views, and for the same label in a grid);
  its relays are dots, the gateway a triangle "g", the target a star "t";
- with ``show_blocked``, every hop without line of sight (judged by :func:`evaluate`) is
  dashed red, and the legend gives each chain's status;
- the 3D view shows the altitude corridor as two faint planes at ``z_min`` and ``z_max``,
  draws chains on top of the (translucent) buildings so they are never hidden, cuts
  buildings at the workspace top, and exaggerates the vertical axis of flat maps (the
  z label says by how much).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._errors import ChainError, ScenarioError
from ..scene._geometry import Box, ConvexPolytope, part_footprint, part_triangles
from ..scene._metrics import Metrics, as_chain, evaluate
from ..scene._scenario import Scenario, Workspace

__all__ = ["plot_scenario", "plot_chains_grid"]

# tab10 without red (reserved for blocked hops) and grey (the buildings).
_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#17becf", "#8c564b", "#e377c2", "#bcbd22")
BLOCKED_COLOR = "#d62728"
_CORRIDOR_COLOR = "#4a90d9"
_BLOCKED_GID = "blocked-hop"
_CHAIN_GID = "chain"
_DPI = 200


# ----------------------------------------------------------------------------- public API


def plot_scenario(scenario: Scenario, chains=None, path=None, *, title: str | None = None,
                  show_blocked: bool = True):
    """One map: planar view (left) and 3D view (right), chains drawn on both.

    Args:
        scenario: the map.
        chains: None; one chain, shape (N+2, 3) or relays only (N, 3), metres; or a dict
            ``{label: chain}`` whose insertion order is the legend order.
        path: where to write a PNG (parent folders are created); None writes nothing.
        title: figure title.
        show_blocked: dash hops without line of sight in red and put each chain's status
            (feasible and bottleneck rate, or what is violated) in its legend entry.

    Returns:
        The ``matplotlib.figure.Figure``: axes 0 planar, axes 1 3D, axes 2 the colorbar.
    """
    from matplotlib.figure import Figure

    named = _chain_dict(scenario, chains)
    fig = Figure(figsize=(12.0, 5.6), layout="constrained")
    ax2d = fig.add_subplot(1, 2, 1)
    ax3d = fig.add_subplot(1, 2, 2, projection="3d")
    handles = _draw_map(fig, ax2d, ax3d, scenario, named, _colors(named), show_blocked)
    ax2d.set_title("planar view", fontsize=10)
    ax3d.set_title("3D view", fontsize=10)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 3),
               fontsize=9, frameon=False)
    if title:
        fig.suptitle(title, fontsize=12)
    _save(fig, path)
    return fig


def plot_chains_grid(items, path=None, *, ncols: int = 3, show_blocked: bool = True):
    """Several maps side by side: planar view on top, 3D view below, one column per map.

    Args:
        items: a list of ``(scenario, {label: chain}, title)``; chains as in
            :func:`plot_scenario`. A label keeps its colour across all maps.
        path: where to write a PNG (parent folders are created); None writes nothing.
        ncols: maps per row group; more maps wrap into further (planar, 3D) row pairs.
        show_blocked: as in :func:`plot_scenario`.

    Returns:
        The ``matplotlib.figure.Figure``; each map is one of its subfigures.
    """
    from matplotlib.figure import Figure

    items = list(items)
    if not items:
        raise ChainError("items", items, "needs at least one (scenario, chains, title) entry")
    if int(ncols) < 1:
        raise ChainError("ncols", ncols, "must be >= 1")
    maps = [(scn, _chain_dict(scn, chains), str(title)) for scn, chains, title in items]
    all_labels: dict[str, np.ndarray] = {}
    for _, named, _ in maps:
        all_labels.update(dict.fromkeys(named))
    colors = _colors(all_labels)

    cols = min(len(maps), int(ncols))
    groups = math.ceil(len(maps) / cols)
    fig = Figure(figsize=(4.8 * cols, 7.6 * groups), layout="constrained")
    subfigs = np.atleast_2d(fig.subfigures(groups, cols, squeeze=False))
    for k, (scn, named, title) in enumerate(maps):
        sub = subfigs[k // cols, k % cols]
        rows = sub.add_gridspec(2, 1, height_ratios=(1.0, 0.8))
        ax2d = sub.add_subplot(rows[0])
        ax3d = sub.add_subplot(rows[1], projection="3d")
        handles = _draw_map(sub, ax2d, ax3d, scn, named, colors, show_blocked)
        sub.suptitle(title, fontsize=11)
        sub.legend(handles=handles, loc="outside lower center", ncols=1, fontsize=8, frameon=False)
    _save(fig, path)
    return fig


# ----------------------------------------------------------------------------- inputs


def _chain_dict(scenario: Scenario, chains) -> dict[str, np.ndarray]:
    """``{label: (N+2, 3) chain}`` from None, one array, or a dict of arrays."""
    if chains is None:
        return {}
    if isinstance(chains, dict):
        return {str(label): as_chain(scenario, pts) for label, pts in chains.items()}
    return {"chain": as_chain(scenario, chains)}


def _colors(labels) -> dict[str, str]:
    return {label: _PALETTE[i % len(_PALETTE)] for i, label in enumerate(labels)}


def _status(label: str, metrics: Metrics) -> str:
    """E.g. ``"coarse (feasible, 3.91 Mbit/s)"`` or ``"straight (infeasible, 2 blocked hops)"``."""
    if metrics.feasible:
        return f"{label} (feasible, {metrics.c_bot_bps / 1e6:.2f} Mbit/s)"
    reasons = []
    n_blocked = int(np.count_nonzero(~metrics.hop_los))
    if n_blocked:
        reasons.append(f"{n_blocked} blocked hop" + ("s" if n_blocked > 1 else ""))
    if np.any(metrics.hop_los & ~metrics.hop_rate_ok):  # a blocked hop has rate 0 anyway
        reasons.append("rate")
    reasons += [name for name, ok in metrics.constraints.items() if not ok and name not in ("los", "rate")]
    return f"{label} (infeasible, {', '.join(reasons)})"


# ----------------------------------------------------------------------------- one map


def _draw_map(fig, ax2d, ax3d, scenario, named, colors, show_blocked) -> list:
    """Draw buildings, workspace, corridor, endpoints and chains on both axes.

    ``fig`` (a Figure or SubFigure) receives the height colorbar. Returns legend handles.
    """
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ws = scenario.workspace
    tops = [float(part.aabb[1][2]) for bld in scenario.buildings for part in bld.parts]
    cmap = ListedColormap(_greys(np.linspace(0.15, 0.7, 256)), name="building-greys")
    lo = float(ws.min[2])
    norm = Normalize(lo, max(max(tops, default=float(ws.max[2])), lo + 1.0))

    footprints = _draw_footprints(ax2d, scenario, cmap, norm)
    cbar = fig.colorbar(footprints, ax=ax2d, shrink=0.75, pad=0.02, aspect=25)
    cbar.set_label("building height [m]", fontsize=8)
    cbar.ax.tick_params(labelsize=7)
    _draw_buildings_3d(ax3d, scenario, cmap, norm)
    _draw_corridor_3d(ax3d, ws)
    _style_planar(ax2d, ws)
    _style_3d(ax3d, scenario)

    handles = []
    for i, (label, chain) in enumerate(named.items()):
        blocked = np.zeros(len(chain) - 1, dtype=bool)
        text = label
        if show_blocked:
            metrics = evaluate(scenario, chain)
            blocked = ~metrics.hop_los
            text = _status(label, metrics)
        z = 4 + i
        handles.append(_draw_chain(ax2d, chain[:, :2], blocked, colors[label], label, text, z))
        _draw_chain(ax3d, chain, blocked, colors[label], label, text, z)
    _draw_endpoints(ax2d, ax3d, scenario)

    if show_blocked and any(line.get_gid() == _BLOCKED_GID for line in ax2d.lines):
        handles.append(Line2D([], [], color=BLOCKED_COLOR, ls="--", lw=1.6, label="hop without line of sight"))
    handles.append(Patch(facecolor=_CORRIDOR_COLOR, alpha=0.25, edgecolor=_CORRIDOR_COLOR,
                         label=f"altitude corridor [{ws.z_min:g}, {ws.z_max:g}] m (3D)"))
    return handles


def _greys(values):
    from matplotlib import colormaps

    return colormaps["Greys"](values)


def _draw_footprints(ax, scenario, cmap, norm):
    """Each part's xy convex hull, filled by its top height; tall parts drawn last."""
    from matplotlib.collections import PolyCollection

    polys, tops = [], []
    for bld in scenario.buildings:
        for part in bld.parts:
            polys.append(part_footprint(part))
            tops.append(float(part.aabb[1][2]))
    order = np.argsort(tops, kind="stable")
    coll = PolyCollection([polys[k] for k in order], array=np.asarray(tops)[order], cmap=cmap,
                          norm=norm, edgecolors="0.25", linewidths=0.4, zorder=1)
    ax.add_collection(coll)
    return coll


def _draw_buildings_3d(ax, scenario, cmap, norm) -> None:
    """All parts as one translucent, shaded Poly3DCollection of their faces."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    z_top = float(scenario.workspace.max[2])
    faces, colors = [], []
    for bld in scenario.buildings:
        for part in bld.parts:
            color = cmap(norm(float(part.aabb[1][2])))
            part = _clip_top(part, z_top)
            if part is None:
                continue
            for face in _faces(part):
                faces.append(face)
                colors.append(color)
    if not faces:
        return
    coll = Poly3DCollection(faces, facecolors=colors, edgecolors=(0.2, 0.2, 0.2, 0.35),
                            linewidths=0.3, alpha=0.45, shade=True, zorder=2)
    # No autoscale (the limits are the workspace's, set afterwards): given faces of unequal
    # length, matplotlib pads them with uninitialised memory, which its autoscale reads, and
    # now and then an axis limit came out inf and add_collection3d raised.
    ax.add_collection3d(coll, autolim=False)


def _clip_top(part, z_top: float):
    """The part cut at height ``z_top`` (None when it lies wholly above)."""
    lo, hi = part.aabb
    if hi[2] <= z_top:
        return part
    if lo[2] >= z_top:
        return None
    if isinstance(part, Box):
        return Box(part.min, [part.max[0], part.max[1], z_top])
    tri = part.triangles
    p, q = tri.reshape(-1, 3), tri[:, [1, 2, 0]].reshape(-1, 3)  # every edge, twice
    crossing = (p[:, 2] - z_top) * (q[:, 2] - z_top) < 0
    s = (z_top - p[crossing, 2]) / (q[crossing, 2] - p[crossing, 2])
    cut = p[crossing] + s[:, None] * (q[crossing] - p[crossing])
    below = part.vertices[part.vertices[:, 2] <= z_top]
    try:
        return ConvexPolytope(np.unique(np.vstack([below, cut]).round(9), axis=0))
    except ScenarioError:  # a sliver below z_top: nothing worth drawing
        return None


def _faces(part) -> list[np.ndarray]:
    """Outward-oriented planar faces, (K, 3) each; the bottom face is left out (unseen)."""
    if isinstance(part, Box):
        (x0, y0, z0), (x1, y1, z1) = part.min, part.max
        return [
            np.array([[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]),  # top
            np.array([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]]),  # -y
            np.array([[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]]),  # +x
            np.array([[x1, y1, z0], [x0, y1, z0], [x0, y1, z1], [x1, y1, z1]]),  # +y
            np.array([[x0, y1, z0], [x0, y0, z0], [x0, y0, z1], [x0, y1, z1]]),  # -x
        ]
    # Merge the hull's coplanar triangles into one polygon per facet plane.
    tri = part_triangles(part)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    scale = max(float(np.max(np.ptp(part.vertices, axis=0))), 1.0)
    planes = np.hstack([normals, np.einsum("ij,ij->i", normals, tri[:, 0])[:, None] / scale])
    _, group = np.unique(planes.round(6), axis=0, return_inverse=True)
    faces = []
    for g in np.unique(group):
        members = group.ravel() == g
        n = normals[members][0]
        if n[2] < -0.999:
            continue
        pts = np.unique(tri[members].reshape(-1, 3), axis=0)
        center = pts.mean(axis=0)
        u = pts[0] - center
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        rel = pts - center
        faces.append(pts[np.argsort(np.arctan2(rel @ w, rel @ u))])  # counter-clockwise about n
    return faces


def _draw_corridor_3d(ax, ws: Workspace) -> None:
    """Two faint planes at z_min and z_max over the workspace, with outlines."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    (x0, y0, _), (x1, y1, _) = ws.min, ws.max
    planes = [np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]) for z in (ws.z_min, ws.z_max)]
    ax.add_collection3d(Poly3DCollection(planes, facecolors=_CORRIDOR_COLOR, alpha=0.07,
                                         edgecolors="none", zorder=1), autolim=False)
    for plane in planes:
        ring = np.vstack([plane, plane[:1]])
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=_CORRIDOR_COLOR, lw=0.7, ls=":", zorder=1)
    for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        ax.plot([x, x], [y, y], [ws.z_min, ws.z_max], color=_CORRIDOR_COLOR, lw=0.5, ls=":", zorder=1)


def _draw_chain(ax, pts: np.ndarray, blocked: np.ndarray, color: str, name: str, label: str,
                zorder: float):
    """The chain's LoS hops as one solid line (dots at relays), each blocked hop dashed red.

    ``pts`` is (N+2, 2) for a planar axes or (N+2, 3) for a 3D one; ``name`` goes into the
    line's gid (``"chain:NAME"``), ``label`` into the legend. Returns the chain line.
    """
    rows, relay_rows = [pts[0]], []
    for h in range(len(pts) - 1):
        if blocked[h]:
            rows.append(np.full(pts.shape[1], np.nan))  # break the solid line here
        rows.append(pts[h + 1])
        if h + 1 < len(pts) - 1:
            relay_rows.append(len(rows) - 1)
    line_pts = np.array(rows)
    ms = 4.5 if len(pts) <= 22 else 3.0  # long chains: smaller dots
    (line,) = ax.plot(*line_pts.T, color=color, lw=1.8, marker="o", ms=ms, mec="white", mew=0.5,
                      markevery=relay_rows, label=label, gid=f"{_CHAIN_GID}:{name}", zorder=zorder)
    for h in np.flatnonzero(blocked):
        seg = pts[h : h + 2]
        ax.plot(*seg.T, color=BLOCKED_COLOR, lw=1.6, ls="--", dashes=(3.0, 2.0),
                gid=_BLOCKED_GID, zorder=zorder + 0.5)
    return line


def _draw_endpoints(ax2d, ax3d, scenario) -> None:
    ws = scenario.workspace
    dz = 0.04 * float(ws.size[2])
    for point, marker, size, name in ((scenario.gateway, "^", 9, "g"), (scenario.target, "*", 13, "t")):
        style = dict(marker=marker, ms=size, color="black", mec="white", mew=0.8, ls="none", zorder=20)
        ax2d.plot(point[0], point[1], **style)
        ax2d.annotate(name, point[:2], xytext=(5, 5), textcoords="offset points", fontsize=11,
                      fontweight="bold", zorder=21)
        ax3d.plot([point[0]], [point[1]], [point[2]], **style)
        ax3d.text(point[0], point[1], point[2] + dz, f" {name}", fontsize=11, fontweight="bold", zorder=21)


# ----------------------------------------------------------------------------- axes


def _style_planar(ax, ws: Workspace) -> None:
    from matplotlib.patches import Rectangle

    (x0, y0, _), (x1, y1, _) = ws.min, ws.max
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="black", lw=0.8, ls="--", zorder=3))
    pad = 0.03 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]", fontsize=9)
    ax.set_ylabel("y [m]", fontsize=9)
    ax.tick_params(labelsize=8)


def _style_3d(ax, scenario) -> None:
    from matplotlib.ticker import MaxNLocator

    ws = scenario.workspace
    size = ws.size
    exaggeration = _vertical_exaggeration(size)
    ax.set_xlim(ws.min[0], ws.max[0])
    ax.set_ylim(ws.min[1], ws.max[1])
    ax.set_zlim(ws.min[2], ws.max[2])
    ax.set_box_aspect((size[0], size[1], size[2] * exaggeration), zoom=1.2)
    ax.computed_zorder = False  # chains always on top of the translucent buildings
    direction = scenario.target[:2] - scenario.gateway[:2]
    heading = math.degrees(math.atan2(direction[1], direction[0])) if np.any(direction) else 0.0
    ax.view_init(elev=28, azim=heading - 65)  # look across the gateway-target line
    ax.set_xlabel("x [m]", fontsize=8, labelpad=-2)
    ax.set_ylabel("y [m]", fontsize=8, labelpad=-2)
    zlabel = "z [m]" if exaggeration == 1 else f"z [m] (vertical ×{exaggeration:g})"
    ax.set_zlabel(zlabel, fontsize=8, labelpad=-2)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
        axis._axinfo["grid"].update(color=(0.85, 0.85, 0.85, 1.0), linewidth=0.5)
    ax.tick_params(labelsize=7, pad=0)


def _vertical_exaggeration(size, target_ratio: float = 0.3) -> float:
    """A round factor that lifts a flat map's height to about ``target_ratio`` of its width."""
    ratio = float(size[2]) / float(max(size[0], size[1]))
    if ratio >= target_ratio:
        return 1.0
    wanted = target_ratio / ratio
    nice = [1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0]
    decade = 10.0 ** math.floor(math.log10(wanted))
    return max(d * decade for d in nice if d * decade <= wanted + 1e-12)


def _save(fig, path) -> None:
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, bbox_inches="tight", pad_inches=0.08)  # keeps 3D labels in
