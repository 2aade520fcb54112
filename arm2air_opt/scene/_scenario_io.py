"""Scenario files: JSON that round-trips exactly (floats are written by ``repr``).

Shape (SI units)::

    {"format": "arm2air-scenario/1",
     "gateway": [x, y, z], "target": [x, y, z], "relays": N,
     "workspace": {"min": [..], "max": [..]}, "altitude": [z_min, z_max],
     "r_max": m, "d_safe": m, "clearance_m": m,          # clearance_m optional (default from r_max)
     "channel": {"bandwidth_hz", "pathloss_exponent", "tx_power_w", "noise_w",
                 "interference_w", "min_rate_bps", "packet_bits", "proc_delay_s", "eps_c_bps"},
     "buildings": [{"box": {"min": [..], "max": [..]}, "name": ".."}
                   | {"vertices": [[x, y, z], ..]}            # their convex hull
                   | {"parts": [{"box": ..} | {"vertices": ..}, ..]}],  # a non-convex building
     "provenance": {"family", "seed", "scale_h", "scale_v", "split", "attempt", "source", "origin"}}

A name ending in ``.npz`` holds the compact form of the same scenario (``_scenario_pack``):
this JSON without "buildings", and the buildings as flat arrays, for cities of thousands.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

from .._errors import ScenarioError, within
from .._validate import array, read_json
from ._channel import ChannelModel
from ._geometry import Box, Building, ConvexPolytope
from ._scenario import MAX_BUILDINGS, MAX_LENGTH_M, Provenance, Scenario, Workspace

__all__ = ["scenario_to_dict", "scenario_from_dict", "save_scenario", "load_scenario", "scenario_to_json"]

FORMAT = "arm2air-scenario/1"
_REQUIRED = ("gateway", "target", "relays", "workspace", "altitude", "r_max", "d_safe", "channel", "buildings")
_OPTIONAL = ("format", "provenance", "clearance_m")


def scenario_to_dict(scn: Scenario) -> dict:
    prov = {f.name: getattr(scn.provenance, f.name) for f in fields(Provenance)}
    if prov["origin"] is not None:
        prov["origin"] = list(prov["origin"])
    return {
        "format": FORMAT,
        "gateway": scn.gateway.tolist(),
        "target": scn.target.tolist(),
        "relays": scn.relays,
        "workspace": {"min": scn.workspace.min.tolist(), "max": scn.workspace.max.tolist()},
        "altitude": [scn.workspace.z_min, scn.workspace.z_max],
        "r_max": scn.r_max,
        "d_safe": scn.d_safe,
        "clearance_m": scn.clearance_m,
        "channel": scn.channel.to_json(),
        "buildings": [_building_to_dict(b) for b in scn.buildings],
        "provenance": prov,
    }


def scenario_to_json(scn: Scenario) -> str:
    """The file text: one building per line, so that large cities stay readable and diffable."""
    data = scenario_to_dict(scn)
    buildings = data.pop("buildings")
    head = json.dumps(data, indent=2)
    rows = ",\n".join("    " + json.dumps(b) for b in buildings)
    body = '  "buildings": [\n' + rows + "\n  ]" if rows else '  "buildings": []'
    return head[:-2] + ",\n" + body + "\n}\n"


def save_scenario(scn: Scenario, path: str | Path) -> Path:
    """Write ``scn`` to ``path``: the readable JSON above, or the compact form where the
    name ends in ``.npz`` (see ``_scenario_pack``: the same scenario, loaded many times faster)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        from ._scenario_pack import save_packed

        return save_packed(scn, path)
    path.write_text(scenario_to_json(scn), encoding="utf-8")
    return path


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file, readable or compact (a zip archive, whatever its name).
    Malformed content raises :class:`ScenarioError`."""
    from ._scenario_pack import is_packed, load_packed

    return load_packed(path) if is_packed(path) else scenario_from_dict(read_json(path))


def scenario_from_dict(data: object) -> Scenario:
    return _scenario(data)


def _scenario(data: object, buildings=None) -> Scenario:
    """The Scenario of a file's JSON form; ``buildings`` given (the compact file's, already
    built) stands for the form's "buildings" list."""
    d = _mapping(data, "", required=_REQUIRED, optional=_OPTIONAL)
    if "format" in d and d["format"] != FORMAT:
        raise ScenarioError("format", d["format"], f"unsupported; expected {FORMAT!r}")
    ws = _mapping(d["workspace"], "workspace", required=("min", "max"))
    altitude = d["altitude"]
    if not isinstance(altitude, list) or len(altitude) != 2:
        raise ScenarioError("altitude", altitude, "must be a list [z_min, z_max]")
    workspace = Workspace(ws["min"], ws["max"], altitude[0], altitude[1])
    channel_names = tuple(f.name for f in fields(ChannelModel))
    ch = _mapping(d["channel"], "channel", required=channel_names)
    with within("channel"):
        channel = ChannelModel(**ch)
    if buildings is None:
        raw_buildings = d["buildings"]
        if not isinstance(raw_buildings, list):
            raise ScenarioError("buildings", raw_buildings, "must be a list")
        if len(raw_buildings) > MAX_BUILDINGS:  # before building any of them
            raise ScenarioError("buildings", f"{len(raw_buildings):,} buildings",
                                f"at most {MAX_BUILDINGS:,} are allowed")
        buildings = tuple(_building_from_dict(b, f"buildings[{i}]") for i, b in enumerate(raw_buildings))
    prov_names = tuple(f.name for f in fields(Provenance))
    prov = _mapping(d.get("provenance", {}), "provenance", optional=prov_names)
    provenance = Provenance(**prov)
    return Scenario(
        gateway=d["gateway"],
        target=d["target"],
        buildings=buildings,
        workspace=workspace,
        relays=d["relays"],
        r_max=d["r_max"],
        d_safe=d["d_safe"],
        channel=channel,
        provenance=provenance,
        clearance_m=d.get("clearance_m"),
    )


def _building_to_dict(bld: Building) -> dict:
    out = bld.parts[0].to_json() if len(bld.parts) == 1 else {"parts": [p.to_json() for p in bld.parts]}
    if bld.name:
        out["name"] = bld.name
    return out


def _building_from_dict(data: object, where: str) -> Building:
    d = _mapping(data, where, optional=("box", "vertices", "parts", "name"))
    kinds = [k for k in ("box", "vertices", "parts") if k in d]
    if len(kinds) != 1:
        raise ScenarioError(where, data, "needs exactly one of 'box', 'vertices', 'parts'")
    if kinds[0] == "parts":
        raw_parts = d["parts"]
        if not isinstance(raw_parts, list) or not raw_parts:
            raise ScenarioError(f"{where}.parts", raw_parts, "must be a non-empty list")
        parts = tuple(_part_from_dict(p, f"{where}.parts[{i}]") for i, p in enumerate(raw_parts))
    else:
        parts = (_part_from_dict({kinds[0]: d[kinds[0]]}, where),)
    with within(where):
        return Building(parts, d.get("name", ""))


def _part_from_dict(data: object, where: str) -> Box | ConvexPolytope:
    d = _mapping(data, where, optional=("box", "vertices"))
    if len(d) != 1:
        raise ScenarioError(where, data, "needs exactly one of 'box', 'vertices'")
    if "box" in d:
        box = _mapping(d["box"], f"{where}.box", required=("min", "max"))
        with within(f"{where}.box"):  # far corners are caught by Scenario, all buildings at once
            return Box(box["min"], box["max"])
    # checked before the hull: qhull and the volume test overflow on far coordinates
    vertices = array(d["vertices"], f"{where}.vertices", (None, 3), bound=MAX_LENGTH_M)
    with within(where):
        return ConvexPolytope(vertices)


def _mapping(data: object, where: str, required: tuple = (), optional: tuple = ()) -> dict:
    """Check a JSON object's keys; ``where=""`` is the top level of the file."""
    if not isinstance(data, dict):
        raise ScenarioError(where or "scenario", data, "must be a JSON object")
    unknown = sorted(set(data) - set(required) - set(optional), key=str)
    if unknown:
        raise ScenarioError(_key(where, unknown[0]), data[unknown[0]], "is not a known key")
    missing = [k for k in required if k not in data]
    if missing:
        raise ScenarioError(_key(where, missing[0]), None, "is missing")
    return data


def _key(where: str, key: object) -> str:
    return f"{where}.{key}" if where else str(key)
