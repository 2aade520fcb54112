"""The qualitative figure: files, axes, one line per chain, and blocked hops drawn as the
verifier reports them."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from matplotlib.colors import to_rgb  # noqa: E402
from matplotlib.image import imread  # noqa: E402

from arm2air_opt import (  # noqa: E402
    Box, Building, ChainError, ChannelModel, ConvexPolytope, Scenario, Workspace, evaluate, straight_chain,
)
from arm2air_opt.viz._plotting import plot_chains_grid, plot_scenario  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    """A wall across the gateway-target line and a hexagonal tower on it."""
    wall = Building((Box([40, 20, 0], [48, 70, 14]),), "wall")
    ang = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    base = np.c_[70 + 5 * np.cos(ang), 45 + 5 * np.sin(ang), np.zeros(6)]
    roof = np.c_[70 + 3 * np.cos(ang), 45 + 3 * np.sin(ang), np.full(6, 12.0)]
    tower = Building((ConvexPolytope(np.vstack([base, roof])),), "tower")
    return Scenario(
        gateway=[5, 45, 3], target=[85, 45, 5], buildings=(wall, tower),
        workspace=Workspace([0, 0, 0], [90, 90, 16], 3, 10), relays=7, r_max=13.5, d_safe=1.5,
        channel=ChannelModel.paper(),
    )


def _resample(waypoints, n_relays: int) -> np.ndarray:
    """n_relays + 2 points evenly spaced by arc length along a polyline."""
    way = np.asarray(waypoints, dtype=float)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(way, axis=0), axis=1))]
    q = np.linspace(0.0, s[-1], n_relays + 2)
    return np.stack([np.interp(q, s, way[:, k]) for k in range(3)], axis=1)


@pytest.fixture(scope="module")
def chains(scenario) -> dict[str, np.ndarray]:
    detour = _resample([scenario.gateway, [30, 66, 6], [44, 74, 8], [56, 70, 8], scenario.target], scenario.relays)
    return {"straight": straight_chain(scenario), "detour": detour}


def _chain_lines(ax):
    return [line for line in ax.lines if str(line.get_gid()).startswith("chain:")]


def _red_dashed(ax):
    out = []
    for line in ax.lines:
        r, g, b = to_rgb(line.get_color())
        if line.get_linestyle() == "--" and r > 0.7 and g < 0.3 and b < 0.3:
            out.append(line)
    return out


def test_fixture_has_a_blocked_and_a_feasible_chain(scenario, chains):
    straight = evaluate(scenario, chains["straight"])
    detour = evaluate(scenario, chains["detour"])
    assert np.count_nonzero(~straight.hop_los) == 3
    assert not straight.feasible
    assert detour.feasible


def test_png_is_written_and_readable(scenario, chains, tmp_path):
    path = tmp_path / "deep" / "folder" / "map.png"
    plot_scenario(scenario, chains, path, title="test map")
    assert path.is_file()
    data = path.read_bytes()
    assert len(data) > 10_000
    assert data[:8] == PNG_MAGIC
    img = imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert 500 <= img.shape[0] <= 4000 and 1000 <= img.shape[1] <= 6000
    assert img.shape[1] > img.shape[0]  # two panels side by side
    assert float(img[..., :3].std()) > 0.05  # not a blank canvas


def test_axes_lines_and_blocked_hops_match_the_verifier(scenario, chains):
    fig = plot_scenario(scenario, chains)
    assert len(fig.axes) == 3  # planar, 3D, colorbar
    ax2d, ax3d, cbar = fig.axes
    assert ax2d.name == "rectilinear" and ax3d.name == "3d"
    assert "height" in cbar.get_ylabel()

    lines = _chain_lines(ax2d)
    assert [line.get_gid() for line in lines] == [f"chain:{label}" for label in chains]
    assert len({line.get_color() for line in lines}) == len(chains)
    assert len(_chain_lines(ax3d)) == len(chains)

    n_blocked = sum(int(np.count_nonzero(~evaluate(scenario, c).hop_los)) for c in chains.values())
    assert n_blocked > 0
    assert len(_red_dashed(ax2d)) == n_blocked
    assert len(_red_dashed(ax3d)) == n_blocked
    for line in _red_dashed(ax2d):  # each dashed segment is one hop
        assert len(line.get_xdata()) == 2

    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend[0] == "straight (infeasible, 3 blocked hops)"
    assert legend[1].startswith("detour (feasible, ") and legend[1].endswith(" Mbit/s)")

    footprints = ax2d.collections[0]
    assert len(footprints.get_paths()) == sum(len(b.parts) for b in scenario.buildings)


def test_without_blocked_marking_labels_are_plain(scenario, chains):
    fig = plot_scenario(scenario, chains, show_blocked=False)
    ax2d, ax3d = fig.axes[:2]
    assert _red_dashed(ax2d) == [] and _red_dashed(ax3d) == []
    assert [line.get_label() for line in _chain_lines(ax2d)] == list(chains)


def test_accepts_one_chain_relays_only_and_none(scenario, chains):
    relays_only = chains["detour"][1:-1]
    fig = plot_scenario(scenario, relays_only)
    (line,) = _chain_lines(fig.axes[0])
    assert np.allclose(line.get_xdata(), chains["detour"][:, 0])  # endpoints were added
    fig = plot_scenario(scenario, None)
    assert _chain_lines(fig.axes[0]) == []
    with pytest.raises(ChainError):
        plot_scenario(scenario, np.zeros((5, 3)))


def test_grid_has_a_planar_and_a_3d_view_per_map(scenario, chains, tmp_path):
    path = tmp_path / "grid.png"
    items = [(scenario, chains, "map A"), (scenario, {"detour": chains["detour"]}, "map B")]
    fig = plot_chains_grid(items, path)
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert len(fig.subfigs) == 2
    for sub in fig.subfigs:
        names = sorted(ax.name for ax in sub.axes)
        assert names.count("3d") == 1 and names.count("rectilinear") == 2  # planar + colorbar
    # A label keeps its colour across maps.
    first = {line.get_gid(): line.get_color() for line in _chain_lines(fig.subfigs[0].axes[0])}
    second = {line.get_gid(): line.get_color() for line in _chain_lines(fig.subfigs[1].axes[0])}
    assert second["chain:detour"] == first["chain:detour"]


def test_importing_the_module_does_not_import_matplotlib():
    code = "import sys, arm2air_opt.viz._plotting; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_buildings_of_unequal_faces_draw_whatever_memory_matplotlib_pads_them_with(scenario, chains, monkeypatch):
    """matplotlib pads the faces of unequal length (the tower's hexagon beside quads) with
    np.empty memory and its 3D autoscale read it: a huge value there overflowed its margins
    to an infinite axis limit, and add_collection3d raised, now and then. Here every fresh
    float array is full of the most negative float, every time."""
    real_empty = np.empty

    def poisoned(shape, dtype=float, *args, **kwargs):
        out = real_empty(shape, dtype, *args, **kwargs)
        if np.issubdtype(out.dtype, np.floating):
            out.fill(-np.finfo(out.dtype).max)
        return out

    monkeypatch.setattr(np, "empty", poisoned)
    fig = plot_scenario(scenario, chains)
    ax3d = fig.axes[1]
    ws = scenario.workspace
    assert ax3d.get_zlim() == pytest.approx((ws.min[2], ws.max[2]))
    assert ax3d.get_xlim() == pytest.approx((ws.min[0], ws.max[0]))
