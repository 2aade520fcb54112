"""Shared fixtures: small hand-built scenarios whose answers can be worked out by hand."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

import arm2air_opt as ao

# The property tests draw the same examples on every run, so that a test run (and CI) is
# repeatable; HYPOTHESIS_PROFILE=explore draws fresh ones to look for new failures.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


def wall_scenario(relays: int = 7, **changes) -> ao.Scenario:
    """90 m x 90 m, one wall x in [40, 50], y in [30, 60], 20 m tall, across the g-t line."""
    values = dict(
        gateway=[5.0, 45.0, 3.0],
        target=[85.0, 45.0, 5.0],
        buildings=(ao.Building.box([40.0, 30.0, 0.0], [50.0, 60.0, 20.0], "wall"),),
        workspace=ao.Workspace([0.0, 0.0, 0.0], [90.0, 90.0, 16.0], 3.0, 10.0),
        relays=relays,
        r_max=13.5,
        d_safe=1.5,
        channel=ao.ChannelModel.paper(13.5),
    )
    values.update(changes)
    return ao.Scenario(**values)


def enclosed_gateway_scenario() -> ao.Scenario:
    """The wall map with the gateway (5, 45, 3) walled in on four sides, 20 m tall (above the
    corridor's 10 m): no collision-free path, and no hop, leaves it."""
    walls = (
        ao.Building.box([1.0, 41.0, 0.0], [2.0, 49.0, 20.0], "west"),
        ao.Building.box([8.0, 41.0, 0.0], [9.0, 49.0, 20.0], "east"),
        ao.Building.box([1.0, 41.0, 0.0], [9.0, 42.0, 20.0], "south"),
        ao.Building.box([1.0, 48.0, 0.0], [9.0, 49.0, 20.0], "north"),
    )
    return wall_scenario(buildings=wall_scenario().buildings + walls)


@pytest.fixture
def wall() -> ao.Scenario:
    return wall_scenario()


def detour_chain(scn: ao.Scenario) -> np.ndarray:
    """A hand-made feasible chain around the wall's y = 60 end (8 hops, all < 13.5 m)."""
    relays = np.array([
        [15.0, 50.0, 4.0], [25.0, 56.0, 5.0], [35.0, 62.0, 5.0], [45.0, 64.0, 5.0],
        [55.0, 62.0, 5.0], [65.0, 56.0, 5.0], [75.0, 50.0, 5.0],
    ])
    return ao.as_chain(scn, relays)


def corner_cut_corridors(boxes) -> "ao.Corridors":
    """Box corridors with a corner cut off each box (x + y <= its top corner's sum - 1 m):
    polytopes that their bounding boxes do not describe."""
    from arm2air_opt.corridors._corridors import corridors_from_halfspaces

    return corridors_from_halfspaces([
        (np.vstack([boxes.A[r], [1.0, 1.0, 0.0]]), np.append(boxes.b[r], boxes.hi[r, 0] + boxes.hi[r, 1] - 1.0))
        for r in range(boxes.n_regions)])


def box_city_violations(scn: ao.Scenario, chain) -> list[str]:
    """An independent verifier for cities of boxes, written without the package's geometry:
    each hop clipped by slabs against every box grown by the clearance (blocked when it runs
    inside over more than 1e-6 m), the Shannon rate from the channel's fields, and range,
    altitude, workspace and separation with the documented 1e-6 m tolerance."""
    tol = 1e-6
    chain = np.asarray(chain, dtype=float)
    out = []
    if not (np.array_equal(chain[0], scn.gateway) and np.array_equal(chain[-1], scn.target)):
        out.append("endpoints")
    boxes = []
    for b in scn.buildings:
        for part in b.parts:
            assert isinstance(part, ao.Box), "box cities only"
            boxes.append((part.min - scn.clearance_m, part.max + scn.clearance_m))
    ch = scn.channel
    for h, (p, q) in enumerate(zip(chain[:-1], chain[1:])):
        d = q - p
        length = float(np.sqrt(d @ d))
        if length > scn.r_max + tol:
            out.append(f"range {h}")
        snr = ch.tx_power_w / ((ch.noise_w + ch.interference_w) * max(length, 1e-3) ** ch.pathloss_exponent)
        if ch.bandwidth_hz * np.log2(1.0 + snr) < ch.min_rate_bps * (1 - 1e-6):
            out.append(f"rate {h}")
        for lo, hi in boxes:
            t0, t1 = 0.0, 1.0
            for k in range(3):
                if d[k] == 0.0:
                    if not lo[k] < p[k] < hi[k]:
                        t0, t1 = 1.0, 0.0
                else:
                    a, c = (lo[k] - p[k]) / d[k], (hi[k] - p[k]) / d[k]
                    t0, t1 = max(t0, min(a, c)), min(t1, max(a, c))
            if (t1 - t0) * length > tol:
                out.append(f"los {h}")
                break
    ws = scn.workspace
    for r, x in enumerate(chain[1:-1], start=1):
        if not ws.z_min - tol <= x[2] <= ws.z_max + tol:
            out.append(f"altitude {r}")
        if np.any(x < ws.min - tol) or np.any(x > ws.max + tol):
            out.append(f"workspace {r}")
    last = len(chain) - 1
    for i in range(len(chain)):
        for j in range(i + 1, len(chain)):
            if (i, j) != (0, last) and np.linalg.norm(chain[i] - chain[j]) < scn.d_safe - tol:
                out.append(f"separation {i} {j}")
    return out


def json_paths(node, prefix=()):
    """Every path (tuple of keys and indices) into a JSON-like value, the root's () first."""
    yield prefix
    if isinstance(node, dict):
        for key, child in node.items():
            yield from json_paths(child, prefix + (key,))
    elif isinstance(node, list):
        for i, child in enumerate(node):
            yield from json_paths(child, prefix + (i,))


def private_imports(path: Path, own: str) -> set[str]:
    """Private modules of a top-level package other than ``own`` that a source file imports
    by absolute name (``from arm2air_opt._x import``, ``import arm2air_learn._y``)."""
    found = set()
    for node in ast.walk(ast.parse(Path(path).read_text())):
        modules = ([a.name for a in node.names] if isinstance(node, ast.Import)
                   else [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module
                   else [])
        for module in modules:
            parts = module.split(".")
            if parts[0] != own and any(p.startswith("_") for p in parts[1:]):
                found.add(module)
    return found


def imported_packages(path: Path) -> set[str]:
    """Top-level packages a source file imports; a relative import counts as "relative"."""
    names = set()
    for node in ast.walk(ast.parse(Path(path).read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module.split(".")[0] if node.level == 0 and node.module else "relative")
    return names
