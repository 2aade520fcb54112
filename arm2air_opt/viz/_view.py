"""A 3D view of a scenario and its relay chains that opens in any browser: one HTML file.

The scene is built with Drake's Meshcat and written with ``Meshcat.StaticHtml()``: the
viewer's JavaScript (three.js included) and every object are inlined, so the file opens
with no server and no network. Meshcat is started only for the time it takes to build the
scene (a server on the loopback interface that nothing connects to).

What is drawn (the scene tree, "Open Controls" in the page, names every object with its
numbers; a checkbox hides it):

- ``city``: each building as a flat-shaded mesh of its convex parts, grey, darker with
  height (the palette of :func:`plot_scenario`), with dark outlines, on a light ground; in a
  city of more than ``NAMED_MAX`` buildings, merged meshes within the chains' reach and
  bounding boxes beyond it (``_view_city``), so that the file stays small;
- ``corridor``: the altitude corridor ``[z_min, z_max]`` as a translucent slab over the
  workspace, and the workspace box as thin lines;
- ``endpoints``: the gateway (a cube) and the target (an octahedron) on poles;
- ``chains``: each result's chain, named by its method, status and metrics; its relays as
  spheres in the chain's own colour, each hop as a tube coloured by its capacity on one
  viridis scale shared by every chain of the scenario (``c_min`` dark violet to ``C_up``,
  the hop of the evenly spaced straight line, yellow), blocked hops red. Tubes rather than
  ``SetLine`` polylines: WebGL draws lines one pixel wide whatever width is asked for, too
  thin to read a hop's colour at city scale;
- ``hop capacity scale``: the colour bar on the ground beside the workspace; its name gives
  the range;
- ``refinement`` (with ``animate``): the stages of a refinement, each drawn as a chain,
  played one after another as a Meshcat animation that loops.
"""

from __future__ import annotations

import html as _html
import logging
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .._errors import ChainError, InputError, within
from ..scene._metrics import Metrics, as_chain, evaluate
from ..scene._result import Result
from ..scene._scenario import Scenario
from ._plotting import _CORRIDOR_COLOR, _PALETTE, BLOCKED_COLOR
from ._view_city import _seg, draw_buildings

__all__ = ["view", "ENDPOINT_TOL_M"]

ENDPOINT_TOL_M = 1e-6
"""A chain's first and last points must be this close to the scenario's gateway and target."""

_BACKGROUND = (1.0, 1.0, 1.0)
_GROUND = (0.92, 0.92, 0.90)
_EDGE = (0.22, 0.22, 0.22)
_WORKSPACE_EDGE = (0.55, 0.55, 0.55)
_ENDPOINT = (0.08, 0.08, 0.08)
_POLE = (0.45, 0.45, 0.45)
_CORRIDOR_ALPHA = 0.08
_ELEVATION_DEG = 58.0
_AMBIENT, _SUN, _SUN_FROM = 0.9, 2.0, (-3.0, -5.0, 10.0)
_STAGE_SECONDS = 1.5  # how long each refinement stage stays on screen
_FPS = 10.0
_SCALE_STEPS = 24
_REFINEMENT_COLOR = "#e377c2"  # the animated chain's relays, apart from the static chains' colours
_REPEAT = 1_000_000  # loop the refinement for as long as the page is open


def view(scenario: Scenario, results=None, out=None, *, animate=None) -> str:
    """Write a scenario and its chains as one self-contained, interactive HTML file.

    Args:
        scenario: the map.
        results: a mapping ``{name: Result or chain}``; a chain is (N+2, 3) or the N relays
            alone, metres. None or empty draws the map alone. Every chain is judged by the
            verifier (:func:`evaluate`) for its colours and names.
        out: where to write the HTML (parent folders are created); None writes nothing.
        animate: a list of ``(label, chain)`` stages of one refinement (e.g. prior,
            prediction, each polish, final), recorded as an animation in the same file; a
            stage ``(label, chain, stage_scenario)`` is judged on its own scenario (a track's
            step: the same map with that step's gateway and target).

    Returns:
        The HTML text.

    Raises:
        InputError: a chain that does not belong to the scenario (another relay count, or
            endpoints other than its gateway and target), a Result without a chain, or a
            malformed ``results``/``animate``; the field names the result or the stage.
    """
    if not isinstance(scenario, Scenario):
        raise InputError("scenario", type(scenario).__name__, "must be a Scenario")
    chains = _result_chains(scenario, results)
    stages = _stages(scenario, animate)
    evaluated = {name: (status, method, evaluate(scenario, chain)) for name, (status, method, chain) in chains.items()}
    stage_metrics = [(label, evaluate(scn, chain)) for label, chain, scn in stages]
    scale = _CapacityScale.of(scenario)

    scene = _Scene(_new_meshcat(), scenario)
    try:
        scene.setup()
        scene.city([m.chain for _, _, m in evaluated.values()] + [m.chain for _, m in stage_metrics])
        scene.corridor()
        scene.endpoints()
        scene.capacity_scale(scale)
        for k, (name, (status, method, metrics)) in enumerate(evaluated.items()):
            color = _rgb(_PALETTE[k % len(_PALETTE)])
            label = name if method == name else f"{name} ({method})"
            scene.chain("/chains/" + _seg(f"{label}: {_summary(metrics, status)}"), metrics, color, scale)
        if stage_metrics:
            scene.animation(stage_metrics, scale)
        text = scene.mc.StaticHtml()
    finally:
        scene.mc = None  # the last reference: Meshcat's destructor stops its server
    title = _html.escape(f"Arm2Air view: {_describe(scenario)}")
    text = text.replace("<title>Drake MeshCat</title>", f"<title>{title}</title>", 1)
    if out is not None:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return text


# ----------------------------------------------------------------------------- inputs


def _result_chains(scenario: Scenario, results) -> dict[str, tuple[str | None, str, np.ndarray]]:
    """``{name: (status, method, chain)}``; status is None for a bare chain."""
    if results is None:
        return {}
    if not isinstance(results, Mapping):
        raise InputError("results", type(results).__name__, "must map a name to a Result or a chain")
    out = {}
    for name, value in results.items():
        name = str(name)
        field = f"results[{name!r}]"
        if isinstance(value, Result):
            if value.chain is None:
                raise InputError(field, value.status.value, f"the {value.method} Result holds no chain")
            out[name] = (value.status.value, value.method,
                         _own_chain(scenario, value.chain, field, relays_only=False))
        else:
            out[name] = (None, name, _own_chain(scenario, value, field, relays_only=True))
    return out


def _stages(scenario: Scenario, animate) -> list[tuple[str, np.ndarray, Scenario]]:
    if animate is None:
        return []
    try:
        stages = list(animate)
    except TypeError:
        raise InputError("animate", type(animate).__name__, "must be a list of (label, chain) stages") from None
    if not stages:
        raise InputError("animate", stages, "needs at least one (label, chain) stage")
    out = []
    for k, stage in enumerate(stages):
        if not (isinstance(stage, (tuple, list)) and len(stage) in (2, 3)):
            raise InputError(f"animate[{k}]", stage, "must be a (label, chain) pair or (label, chain, scenario)")
        label, chain = stage[:2]
        own = stage[2] if len(stage) == 3 else scenario
        if not isinstance(own, Scenario):
            raise InputError(f"animate[{k}][2]", type(own).__name__, "must be a Scenario")
        out.append((str(label), _own_chain(own, chain, f"animate[{k}] ({label})", relays_only=True), own))
    return out


def _own_chain(scenario: Scenario, points, field: str, *, relays_only: bool) -> np.ndarray:
    """The (N+2, 3) chain, checked to belong to ``scenario``: its relay count, its ends."""
    n = scenario.relays
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise ChainError(field, points, "must be an array of 3D points") from None
    if pts.ndim == 2 and pts.shape[1] == 3 and not (relays_only and len(pts) == n) and len(pts) != n + 2:
        raise ChainError(f"{field}.chain", list(pts.shape),
                         f"has {max(len(pts) - 2, 0)} relays; the scenario has N={n} (a result of another scenario?)")
    with within(field):
        chain = as_chain(scenario, pts)
    for k, (end, name) in ((0, (scenario.gateway, "gateway")), (n + 1, (scenario.target, "target"))):
        if not np.allclose(chain[k], end, rtol=0.0, atol=ENDPOINT_TOL_M):
            raise ChainError(f"{field}.chain[{k}]", chain[k].tolist(),
                             f"is not the scenario's {name} {end.tolist()} (a result of another scenario?)")
    return chain


# ----------------------------------------------------------------------------- colours, names


class _CapacityScale:
    """Hop capacity -> colour on viridis, from ``c_min`` (dark violet) to ``C_up`` (yellow).

    ``C_up`` is the capacity of a hop of ``|g - t| / (N + 1)``, the evenly spaced straight
    line: no chain's bottleneck can exceed it (its hops sum to at least ``|g - t|``). One
    scale per scenario, whatever chains are shown; shorter, stronger hops are clipped.
    """

    def __init__(self, lo: float, hi: float):
        from matplotlib import colormaps

        self.lo, self.hi = lo, hi
        self._cmap = colormaps["viridis"]

    @classmethod
    def of(cls, scenario: Scenario) -> "_CapacityScale":
        lo = float(scenario.channel.min_rate_bps)
        even_hop = float(np.linalg.norm(scenario.target - scenario.gateway)) / scenario.n_hops
        up = float(scenario.channel.capacity_bps(max(even_hop, 1e-3)))
        return cls(lo, up if up > lo * 1.01 else lo * 1.5)

    def color(self, capacity_bps: float) -> tuple[float, float, float]:
        s = (capacity_bps - self.lo) / (self.hi - self.lo)
        return tuple(float(c) for c in self._cmap(float(np.clip(s, 0.0, 1.0)))[:3])

    @property
    def name(self) -> str:
        return (f"hop capacity scale: c_min {self.lo / 1e6:.2f} Mbps (dark violet) to C_up {self.hi / 1e6:.2f} Mbps "
                "(yellow, the evenly spaced straight line's hop), red = no line of sight")


def _rgb(hex_color: str) -> tuple[float, float, float]:
    h = hex_color.lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))


def _summary(m: Metrics, status: str | None = None) -> str:
    """E.g. ``"optimal, C_bot 4.23 Mbps, D_max 9.46 m, delay 19.8 ms, length 72.7 m"``: the
    method's status (when known), the verifier's verdict where it adds to it, the metrics."""
    parts = [] if status is None else [status]
    if not m.feasible and status != "infeasible":
        parts.append("INFEASIBLE")
    elif m.feasible and status is None:
        parts.append("feasible")
    blocked = int(np.count_nonzero(~m.hop_los))
    if blocked:
        parts.append(f"{blocked} blocked hop" + ("s" if blocked > 1 else ""))
    parts += [f"C_bot {m.c_bot_bps / 1e6:.2f} Mbps", f"D_max {m.d_max_m:.2f} m", f"delay {m.delay_s * 1e3:.1f} ms",
              f"length {m.length_m:.1f} m"]
    return ", ".join(parts)


def _describe(scenario: Scenario) -> str:
    p = scenario.provenance
    if p.family == "cityjson":
        return f"{p.source} ({len(scenario.buildings)} buildings)"
    seed = "" if p.seed is None else f" seed {p.seed}"
    return f"{p.family}{seed} ({len(scenario.buildings)} buildings)"


def _node(i: int, n: int) -> str:
    return "g" if i == 0 else "t" if i == n + 1 else f"r{i}"


# ----------------------------------------------------------------------------- the scene


def _new_meshcat():
    from pydrake.geometry import Meshcat, MeshcatParams

    # Meshcat announces its (unused) server URL at INFO level; keep the command line quiet.
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        return Meshcat(MeshcatParams(host="localhost"))
    finally:
        logger.setLevel(level)


class _Scene:
    def __init__(self, meshcat, scenario: Scenario):
        self.mc = meshcat
        self.scn = scenario
        ws = scenario.workspace
        self.extent = float(max(ws.size[0], ws.size[1]))
        d = float(np.linalg.norm(scenario.target[:2] - scenario.gateway[:2]))
        plan = float(np.linalg.norm(ws.size[:2]))
        self.span = min(plan, max(1.8 * d, 0.3 * plan))  # what the camera frames first
        self.r = 0.011 * self.span  # relay sphere radius

    # --- pydrake shorthands
    def _rgba(self, rgb, alpha: float = 1.0):
        from pydrake.geometry import Rgba

        return Rgba(*rgb, alpha)

    def _put(self, path: str, shape, rgb, xyz, alpha: float = 1.0, rotation=None) -> None:
        from pydrake.math import RigidTransform

        self.mc.SetObject(path, shape, self._rgba(rgb, alpha))
        pose = RigidTransform(np.asarray(xyz, dtype=float)) if rotation is None else \
            RigidTransform(rotation, np.asarray(xyz, dtype=float))
        self.mc.SetTransform(path, pose)

    def _segments(self, path: str, starts: np.ndarray, ends: np.ndarray, rgb, width: float = 1.0) -> None:
        if len(starts):
            self.mc.SetLineSegments(path, np.asfortranarray(starts.T), np.asfortranarray(ends.T), width,
                                    self._rgba(rgb))

    # --- parts of the scene
    def setup(self) -> None:
        from pydrake.geometry import Meshcat

        mc, ws = self.mc, self.scn.workspace
        mc.SetProperty("/Grid", "visible", False)
        mc.SetProperty("/Axes", "visible", False)
        mc.SetProperty("/Background", "top_color", list(_BACKGROUND))
        mc.SetProperty("/Background", "bottom_color", list(_BACKGROUND))
        # Meshcat's point and spot lights sit near the origin and fade within metres, which
        # spots a city-sized scene; its directional light shines sideways (dark roofs). One
        # light from above and to the side, plus ambient light, shades every face evenly.
        for light in ("PointLightNegativeX", "PointLightPositiveX", "SpotLight"):
            mc.SetProperty(f"/Lights/{light}/<object>", "intensity", 0.0)
        mc.SetProperty("/Lights/AmbientLight/<object>", "intensity", _AMBIENT)
        mc.SetProperty("/Lights/FillLight/<object>", "intensity", _SUN)
        mc.SetProperty("/Lights/FillLight/<object>", "position", list(_SUN_FROM))
        diag = float(np.linalg.norm(ws.size))
        mc.SetCamera(Meshcat.PerspectiveCamera(fov=40.0, near=0.002 * diag, far=20.0 * diag))
        # Frame the gateway-target stretch (the whole map when it spans most of it), seen
        # from above and across the line, where the chain's detours show.
        g, t = self.scn.gateway, self.scn.target
        d = t[:2] - g[:2]
        centre = np.array([*(g[:2] + t[:2]) / 2, (ws.z_min + ws.z_max) / 2])
        heading = math.atan2(d[1], d[0]) if np.any(d) else 0.0
        azimuth, elevation = heading - math.radians(70.0), math.radians(_ELEVATION_DEG)
        eye = centre + 1.5 * self.span * np.array([math.cos(elevation) * math.cos(azimuth),
                                               math.cos(elevation) * math.sin(azimuth), math.sin(elevation)])
        mc.SetCameraPose(eye, centre)

    def city(self, chains: list[np.ndarray]) -> None:
        draw_buildings(self, chains)
        from pydrake.geometry import Box as DrakeBox

        ws = self.scn.workspace
        size = ws.size
        thick = 0.004 * self.extent
        self._put("/city/ground", DrakeBox(size[0] * 1.04, size[1] * 1.04, thick), _GROUND,
                  [*(ws.min[:2] + ws.max[:2]) / 2, ws.min[2] - thick / 2 - 1e-3 * self.extent])

    def _mesh(self, path: str, verts: np.ndarray, tris: np.ndarray, rgba) -> None:
        if len(tris):
            self.mc.SetTriangleMesh(path, np.asfortranarray(verts.T), np.asfortranarray(tris.T), rgba)

    def _outlines(self, faces: list[np.ndarray]) -> None:
        if faces:
            self._segments("/city/outlines", np.vstack(faces), np.vstack([np.roll(f, -1, axis=0) for f in faces]),
                           _EDGE)

    def corridor(self) -> None:
        from pydrake.geometry import Box as DrakeBox

        ws = self.scn.workspace
        size = ws.size
        self._put(f"/corridor/altitude z {ws.z_min:g} to {ws.z_max:g} m",
                  DrakeBox(size[0], size[1], ws.z_max - ws.z_min), _rgb(_CORRIDOR_COLOR),
                  [*(ws.min[:2] + ws.max[:2]) / 2, (ws.z_min + ws.z_max) / 2], alpha=_CORRIDOR_ALPHA)
        corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
        pts = ws.min + corners * size
        a, b = [], []
        for i in range(8):
            for j in range(i + 1, 8):
                if np.count_nonzero(corners[i] != corners[j]) == 1:
                    a.append(pts[i])
                    b.append(pts[j])
        self._segments(f"/corridor/workspace {size[0]:.0f} x {size[1]:.0f} x {size[2]:.0f} m",
                       np.array(a), np.array(b), _WORKSPACE_EDGE)

    def endpoints(self) -> None:
        from pydrake.geometry import Box as DrakeBox
        from pydrake.geometry import Cylinder

        ground = float(self.scn.workspace.min[2])
        s = 2.4 * self.r
        for name, point in (("gateway", self.scn.gateway), ("target", self.scn.target)):
            where = ", ".join(f"{x:.1f}" for x in point)
            path = f"/endpoints/{name} ({where})"
            if name == "gateway":
                self._put(f"{path}/marker", DrakeBox(s, s, s), _ENDPOINT, point)
            else:
                self._octahedron(f"{path}/marker", point, 0.8 * s, _ENDPOINT)
            height = float(point[2]) - ground
            if height > 1e-6:
                self._put(f"{path}/pole", Cylinder(0.15 * self.r, height), _POLE,
                          [point[0], point[1], ground + height / 2])

    def _octahedron(self, path: str, centre, radius: float, rgb) -> None:
        v = np.vstack([np.eye(3), -np.eye(3)]) * radius + np.asarray(centre)
        faces = [(0, 1, 2), (1, 3, 2), (3, 4, 2), (4, 0, 2), (1, 0, 5), (3, 1, 5), (4, 3, 5), (0, 4, 5)]
        tri = v[np.array(faces)].reshape(-1, 3)  # unshared vertices: flat shading
        self.mc.SetTriangleMesh(path, np.asfortranarray(tri.T),
                                np.asfortranarray(np.arange(len(tri), dtype=np.int32).reshape(-1, 3).T),
                                self._rgba(rgb))

    def capacity_scale(self, scale: _CapacityScale) -> None:
        """A flat colour bar on the ground, just outside the workspace's lower y edge."""
        from pydrake.geometry import Box as DrakeBox

        ws = self.scn.workspace
        width = 0.5 * float(ws.size[0])
        step = width / _SCALE_STEPS
        y = float(ws.min[1]) - 0.05 * self.extent
        z = float(ws.min[2]) + 0.002 * self.extent
        path = f"/{_seg(scale.name)}"
        for k in range(_SCALE_STEPS):
            capacity = scale.lo + (scale.hi - scale.lo) * k / (_SCALE_STEPS - 1)
            x = float(ws.min[0]) + (k + 0.5) * step
            self._put(f"{path}/{capacity / 1e6:.2f} Mbps", DrakeBox(step, 0.03 * self.extent, 0.004 * self.extent),
                      scale.color(capacity), [x, y, z])

    def chain(self, path: str, metrics: Metrics, rgb, scale: _CapacityScale) -> None:
        from pydrake.geometry import Cylinder, Sphere
        from pydrake.math import RotationMatrix

        pts = metrics.chain
        n = len(pts) - 2
        for h in range(n + 1):
            a, b = pts[h], pts[h + 1]
            d = b - a
            length = float(np.linalg.norm(d))
            cap = float(metrics.hop_capacity_bps[h])
            name = f"hop {h} {_node(h, n)}-{_node(h + 1, n)}: {length:.2f} m, "
            if not metrics.hop_los[h]:
                name += "BLOCKED (no line of sight)"
                color = _rgb(BLOCKED_COLOR)
            else:
                name += f"{cap / 1e6:.2f} Mbps" + ("" if metrics.hop_rate_ok[h] else " (below c_min)")
                color = scale.color(cap)
            if length < 1e-9:
                continue
            self._put(f"{path}/hops/{name}", Cylinder(0.45 * self.r, length), color, (a + b) / 2,
                      rotation=RotationMatrix.MakeFromOneVector(d, 2))
        for i in range(1, n + 1):
            where = ", ".join(f"{x:.1f}" for x in pts[i])
            self._put(f"{path}/relays/r{i} ({where})", Sphere(self.r), rgb, pts[i])

    def animation(self, stages: list[tuple[str, Metrics]], scale: _CapacityScale) -> None:
        """Each stage drawn once, shown in turn: a loop of visibility keyframes."""
        paths = []
        color = _rgb(_REFINEMENT_COLOR)
        for k, (label, metrics) in enumerate(stages):
            path = "/refinement/" + _seg(f"{k} {label}: {_summary(metrics)}")
            self.chain(path, metrics, color, scale)
            paths.append(path)
        for k, path in enumerate(paths):  # the page's first frame, before the animation starts
            self.mc.SetProperty(path, "visible", k == 0)
        mc = self.mc
        mc.StartRecording(frames_per_second=_FPS, set_visualizations_while_recording=False)
        last = len(paths) - 1
        for k, path in enumerate(paths):  # a boolean track holds its value until the next key
            mc.SetProperty(path, "visible", k == 0, 0.0)
            if k > 0:
                mc.SetProperty(path, "visible", True, _STAGE_SECONDS * k)
            if k < last:
                mc.SetProperty(path, "visible", False, _STAGE_SECONDS * (k + 1))
        # the final stage stays two periods before the loop starts again
        mc.SetProperty(paths[last], "visible", True, _STAGE_SECONDS * (last + 2))
        mc.StopRecording()
        recording = mc.get_mutable_recording()
        recording.set_repetitions(_REPEAT)
        mc.PublishRecording()
