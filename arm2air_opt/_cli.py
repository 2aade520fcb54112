"""``python -m arm2air_opt``: generate, import-cityjson, evaluate, solve, track, plot, view, demo."""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ._cli_table import metrics_table as _table
from ._errors import ChainError, InputError, within
from ._validate import check_time_limit, read_json
from .cities._generator import FAMILIES, SPLITS, TARGET_SCALE, generate_city, split_specs
from .model.backends import BACKENDS
from .refine._coarse import coarse_chain
from .refine._methods import methods
from .refine._track import TRACK_FORMAT, Track
from .scene._metrics import as_chain, evaluate, straight_chain
from .scene._result import Result, Status
from .scene._scenario import Scenario
from .scene._scenario_io import FORMAT as _SCENARIO_FORMAT
from .scene._scenario_io import load_scenario, save_scenario


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help (0), or a usage error already printed in one line (2)
        return 0 if done.code is None else done.code if isinstance(done.code, int) else 2
    try:
        return args.run(args)
    except InputError as err:
        print(_one_line(f"error: {err}"), file=sys.stderr)
        return 2
    except OSError as err:  # a file that cannot be read or written, named by the system
        print(_one_line(f"error: {err.filename}: {err.strerror}" if err.filename else f"error: {err}"),
              file=sys.stderr)
        return 2


def _one_line(text: str) -> str:
    """Escape line breaks and other unprintable characters (a key or a file name may hold them)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line, ``error: ...`` and where to find help, exit status 2
    (argparse prints a usage block of several lines first)."""

    def error(self, message: str):
        self.exit(2, f"error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m arm2air_opt", description=__doc__)
    sub = p.add_subparsers(required=True, metavar="COMMAND")

    g = sub.add_parser("generate", help="write procedurally generated scenario files")
    g.add_argument("--family", choices=FAMILIES, help="map family (with --seed)")
    g.add_argument("--seed", type=int, help="layout seed (with --family)")
    g.add_argument("--split", choices=sorted(SPLITS), help="write every map of a named split instead")
    g.add_argument("--scale-h", type=float, default=TARGET_SCALE[0], help="horizontal scale (default %(default)s)")
    g.add_argument("--scale-v", type=float, default=TARGET_SCALE[1], help="vertical scale (default %(default)s)")
    g.add_argument("--relays", type=int, default=7, help="relay count N (default %(default)s)")
    g.add_argument("--out", type=Path, help="scenario file (with --family/--seed) or folder (with --split)")
    g.set_defaults(run=_generate)

    c = sub.add_parser("import-cityjson", help="turn a CityJSON city model into a scenario file")
    c.add_argument("city", type=Path, help="CityJSON file (versions 1.0, 1.1, 2.0) or CityJSONSeq stream (.jsonl)")
    c.add_argument("--out", type=Path, required=True, help="scenario file to write")
    c.add_argument("--gateway", type=_point, help="x,y,z in local metres (default: chosen automatically; "
                   "write --gateway=-1,2,3 when the first value is negative)")
    c.add_argument("--target", type=_point, help="x,y,z in local metres (default: chosen automatically)")
    c.add_argument("--crop", type=_floats(4), help="xmin,ymin,xmax,ymax in the city's own coordinates")
    c.add_argument("--relays", type=int, default=7, help="relay count N (default %(default)s)")
    c.add_argument("--r-max", type=float, default=13.5, help="hop range, m (default %(default)s)")
    c.add_argument("--d-safe", type=float, default=1.5, help="separation, m (default %(default)s)")
    c.add_argument("--altitude", type=_floats(2), help="z_min,z_max of the relay corridor, local m")
    c.set_defaults(run=_import_cityjson)

    e = sub.add_parser("evaluate", help="verify a chain: every metric and every hard constraint")
    e.add_argument("scenario", type=Path)
    _chain_source(e, multiple=False)
    e.add_argument("--prior", type=Path, help="prior chain (for Move): Result JSON or list of points")
    e.add_argument("--json", action="store_true", help="print a Result as JSON instead of a table (its method: "
                   "the chain file's Result method, 'custom' for a list of points, or the chain option)")
    e.add_argument("--check", action="store_true", help="exit with status 1 when the chain is infeasible")
    e.set_defaults(run=_evaluate)

    so = sub.add_parser("solve", help="refine a relay chain and write a Result (chain, status, metrics, timings)")
    so.add_argument("scenario", type=Path)
    so.add_argument("--warm", type=Path, help="warm-start chain: Result JSON or list of points "
                    "(default: the best start available)")
    so.add_argument("--prior", type=Path, help="prior chain X0 of the movement term (default: the warm start)")
    so.add_argument("--method", default="arm2air",
                    help="a registered method: " + ", ".join(methods()) + " (default %(default)s)")
    so.add_argument("--seed", type=int, default=0, help="seed of the methods that sample (default %(default)s)")
    so.add_argument("--backend", choices=BACKENDS, help="mixed-integer backend: of micp (default scip) and of "
                    "arm2air's topology search (default highs)")
    so.add_argument("--time-limit", type=float, default=30.0,
                    help="seconds for reading the scenario and the solve (default %(default)s)")
    so.add_argument("--out", type=Path, required=True, help="Result JSON to write")
    so.add_argument("--verbose", action="store_true", help="show the solvers' own output and log lines on stderr")
    so.set_defaults(run=_solve)

    tr = sub.add_parser("track", help="follow a moving target: re-plan the chain at every step, write a Track JSON")
    tr.add_argument("scenario", type=Path)
    tr.add_argument("path", type=Path, help="the target's positions: a JSON list of [x, y, z] points, one per step")
    tr.add_argument("--dt", type=float, required=True, help="seconds between two steps")
    tr.add_argument("--v-max", type=float, required=True, help="each relay's top speed, m/s")
    tr.add_argument("--gateway-path", type=Path, help="the gateway's positions, one per step (default: fixed)")
    tr.add_argument("--method", default="arm2air", help="a registered method (default %(default)s)")
    tr.add_argument("--time-limit-per-step", type=float, help="seconds per step after the first (default: dt, "
                    "at most 0.25)")
    tr.add_argument("--seed", type=int, default=0, help="seed of the methods that sample (default %(default)s)")
    tr.add_argument("--out", type=Path, required=True, help="Track JSON to write")
    tr.set_defaults(run=_track)

    pl = sub.add_parser("plot", help="PNG with the planar and the 3D view of a scenario and chains")
    pl.add_argument("scenario", type=Path)
    _chain_source(pl, multiple=True)
    pl.add_argument("--out", type=Path, required=True, help="PNG file to write")
    pl.add_argument("--title", help="figure title")
    pl.set_defaults(run=_plot)

    vw = sub.add_parser("view", help="interactive 3D view of a scenario and chains: one HTML file, no server")
    vw.add_argument("scenario", type=Path)
    vw.add_argument("results", type=Path, nargs="*", metavar="RESULT",
                    help="Result JSON (or a JSON list of points) of this scenario; repeatable")
    vw.add_argument("--straight-line", action="store_true", help="add relays evenly on the gateway-target line")
    vw.add_argument("--animate", action="store_true",
                    help="play the first RESULT's refinement: the stages in its solver.method_stats['stages'] "
                         "(a list of {label, chain}), or else straight line -> its chain; a Track JSON "
                         "(python -m arm2air_opt track) plays its steps, one frame each")
    vw.add_argument("--out", type=Path, required=True, help="HTML file to write")
    vw.set_defaults(run=_view)

    dm = sub.add_parser("demo", help="a shipped real city: import it, place a relay chain, write view, PNG, Result")
    dm.add_argument("city", choices=_DEMO_CITIES, help="shipped CityJSON model")
    dm.add_argument("--out", type=Path, default=Path("runs/demo"), help="folder to write (default %(default)s)")
    dm.add_argument("--relays", type=int, default=7, help="relay count N (default %(default)s)")
    dm.add_argument("--time-limit", type=float, default=30.0, help="seconds for the solve (default %(default)s)")
    dm.set_defaults(run=_demo)
    return p


def _chain_source(p: argparse.ArgumentParser, multiple: bool) -> None:
    group = p.add_argument_group("chains" if multiple else "chain (one of)")
    group.add_argument("--chain", type=Path, action="append" if multiple else "store",
                       help="Result JSON, or a JSON list of N+2 points (or of the N relays)"
                       + (" (repeatable)" if multiple else ""))
    group.add_argument("--straight-line", action="store_true", help="relays evenly on the gateway-target line")
    group.add_argument("--coarse", action="store_true", help="the coarse grid-path chain")


# ------------------------------------------------------------------ commands

def _generate(args) -> int:
    if args.split:
        if args.family or args.seed is not None:
            raise InputError("--split", args.split, "give either --split or --family/--seed")
        out = args.out or Path(args.split)
        _check_out(out, folder=True)
        for i, (family, seed) in enumerate(split_specs(args.split)):
            scn = generate_city(family, seed, relays=args.relays, scale_h=args.scale_h,
                                scale_v=args.scale_v, split=args.split)
            path = save_scenario(scn, out / f"{args.split}_{i:03d}_{family}_{seed}.json")
            print(f"{path}  ({len(scn.buildings)} buildings)")
        return 0
    if not args.family or args.seed is None:
        raise InputError("--family", args.family, "give --family and --seed, or --split")
    out = args.out or Path(f"{args.family}_{args.seed}.json")
    _check_out(out)
    scn = generate_city(args.family, args.seed, relays=args.relays, scale_h=args.scale_h, scale_v=args.scale_v)
    path = save_scenario(scn, out)
    print(f"{path}  ({len(scn.buildings)} buildings, N={scn.relays}, r_max={scn.r_max:g} m)")
    return 0


def _import_cityjson(args) -> int:
    from .cities._cityjson import import_cityjson

    _check_out(args.out)
    try:
        scn = import_cityjson(args.city, gateway=args.gateway, target=args.target, crop=args.crop,
                              relays=args.relays, r_max=args.r_max, d_safe=args.d_safe, altitude=args.altitude)
    except InputError as err:  # a field of the file's content: say which file (a stream's already does)
        head = err.field.split(".")[0].split("[")[0]
        if head in _CITYJSON_CONTENT and not err.field.startswith(args.city.name):
            raise type(err)(f"{args.city.name}: {err.field}", err.value, err.problem) from None
        raise
    path = save_scenario(scn, args.out)
    size = scn.workspace.size
    print(f"{path}  ({len(scn.buildings)} buildings, {size[0]:.0f} m x {size[1]:.0f} m, "
          f"gateway {np.round(scn.gateway, 2).tolist()}, target {np.round(scn.target, 2).tolist()})")
    return 0


# The fields of a CityJSON file's own content (the others name an option or an endpoint).
_CITYJSON_CONTENT = ("type", "version", "CityObjects", "vertices", "transform", "metadata")


def _evaluate(args) -> int:
    scn = load_scenario(args.scenario)
    chains = _chains(args, scn)
    if len(chains) != 1:
        raise InputError("--chain", [name for name, _ in chains],
                         "give exactly one of --chain FILE, --straight-line, --coarse")
    (label, chain), = chains
    prior = None if args.prior is None else _read_chain(args.prior, scn)
    metrics = evaluate(scn, chain, prior)
    method = _chain_method(args.chain) if args.chain else label
    result = Result(method, Status.FEASIBLE if metrics.feasible else Status.INFEASIBLE, metrics.chain, metrics,
                    message="; ".join(metrics.violations(scn)))
    print(result.to_json() if args.json else _table(scn, label, metrics))
    return 1 if args.check and not metrics.feasible else 0


_DEFAULT_START_METHODS = ("arm2air", "nlp")     # the methods that take the default warm start


def _solve(args) -> int:
    from .refine._solve import solve
    from .refine._warmstart import ChainStart

    check_time_limit(args.time_limit, "--time-limit")
    _check_out(args.out)  # before the solve, not after it
    if args.warm is None and args.method in _DEFAULT_START_METHODS:
        # The default start's first load (imports, seconds) is the process's start-up, as the
        # other imports are; --time-limit is then the files' reading and the solve's.
        from .refine._warmstart import default_warm_start

        default_warm_start()
    start = time.perf_counter()
    scn = load_scenario(args.scenario)
    warm = None if args.warm is None else ChainStart(_read_chain(args.warm, scn), name=args.warm.stem)
    prior = None if args.prior is None else _read_chain(args.prior, scn)
    load_s = time.perf_counter() - start
    if args.verbose:  # the backends show their output when the package logger is at DEBUG
        import logging

        logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
        logging.getLogger("arm2air_opt").setLevel(logging.DEBUG)
    if load_s >= args.time_limit:
        result = Result(args.method, Status.TIMEOUT, None, None, {"load": load_s, "total": load_s},
                        message=f"the time limit of {args.time_limit:g} s ran out while reading the files "
                                f"({load_s:.3f} s)")
    else:
        result = solve(scn, prior=prior, warm_start=warm, method=args.method, backend=args.backend,
                       time_limit=args.time_limit - load_s, rng=args.seed)
        timings = {"load": load_s, **result.timings_s}
        timings["total"] = time.perf_counter() - start  # reading and solving: what --time-limit bounds
        result = replace(result, timings_s=timings)
    result.to_json(args.out)
    m = result.metrics
    summary = "" if m is None else (f", C_bot {m.c_bot_bps / 1e6:.3f} Mbit/s, D_max {m.d_max_m:.3f} m, "
                                    f"delay {m.delay_s * 1e3:.1f} ms")
    print(f"{args.out}  ({result.method}: {result.status.value}{summary}, "
          f"{result.timings_s.get('total', 0.0):.3f} s)  {result.message}")
    return 0 if result.feasible else 1


def _plot(args) -> int:
    from .viz._plotting import plot_scenario

    _check_out(args.out)
    scn = load_scenario(args.scenario)
    chains = dict(_chains(args, scn))
    plot_scenario(scn, chains or None, args.out, title=args.title)
    print(args.out)
    return 0


_DEMO_CITIES = ("delft", "rotterdam", "denhaag")


def _view(args) -> int:
    from .viz._view import view

    _check_out(args.out)
    scn = load_scenario(args.scenario)
    results: dict[str, object] = {}
    stages, tracked = None, False
    for k, path in enumerate(args.results):
        data = read_json(path, ChainError)
        if isinstance(data, dict) and data.get("format") == TRACK_FORMAT:
            if not (args.animate and k == 0):
                raise InputError(f"results[{path.name!r}]", "a track", "plays only as the first RESULT with --animate")
            stages, tracked = _track_stages(scn, Track.from_dict(data)), True
            continue
        value = Result.from_dict(data) if isinstance(data, dict) else data
        name = path.stem if path.stem not in results else f"{path.stem} ({k + 1})"
        results[name] = value
        if args.animate and k == 0:
            stages = _view_stages(scn, name, value)
    if args.animate and stages is None:
        raise InputError("--animate", None, "needs a RESULT whose refinement to play")
    if args.straight_line:
        results["straight line"] = straight_chain(scn)
    view(scn, results, args.out, animate=stages)
    played = "track" if tracked else f"refinement of {args.results[0].stem}"
    extra = f", {played} in {len(stages)} {'steps' if tracked else 'stages'}" if stages else ""
    print(f"{args.out}  ({len(results)} chain{'s' if len(results) != 1 else ''}{extra}; open it in a browser)")
    return 0


def _track_stages(scn: Scenario, tr) -> list[tuple[str, object, Scenario]]:
    """A track's steps as frames: each step's chain on the map with that step's endpoints."""
    from dataclasses import replace

    if tr.chains.shape[1] != scn.relays + 2:
        raise InputError("track.chains", list(tr.chains.shape), f"has not N={scn.relays} relays (another scenario?)")
    return [(f"step {k} ({k * tr.dt:.1f} s): {r.status.value}", chain, replace(scn, gateway=g, target=t))
            for k, (r, chain, g, t) in enumerate(zip(tr.results, tr.chains, tr.gateways, tr.targets))]


def _track(args) -> int:
    from .refine._track import track

    _check_out(args.out)
    scn = load_scenario(args.scenario)
    with within("path"):
        targets = _points(args.path)
    gateways = None
    if args.gateway_path is not None:
        with within("gateway_path"):
            gateways = _points(args.gateway_path)
    if args.method in _DEFAULT_START_METHODS:
        from .refine._warmstart import default_warm_start

        default_warm_start()        # its first load is the process's start-up, not the deployment's
    tr = track(scn, targets, dt=args.dt, v_max=args.v_max, gateway_path=gateways, method=args.method,
               time_limit_per_step=args.time_limit_per_step, rng=args.seed)
    tr.to_json(args.out)
    s = tr.summary()
    print(f"{args.out}  ({tr.method}: {s['connected']}/{s['steps']} steps connected, re-plan median "
          f"{s['replan_median_s'] * 1e3:.1f} ms, p99 {s['replan_p99_s'] * 1e3:.1f} ms, bottleneck median "
          f"{s['bottleneck_median_bps'] / 1e6:.3f} Mbit/s, top relay speed {s['speed_max_mps']:.2f} m/s)")
    return 0 if s["connected"] == s["steps"] else 1


def _points(path: Path) -> np.ndarray:
    data = read_json(path, InputError)
    if isinstance(data, dict) and "points" in data:
        data = data["points"]
    try:
        pts = np.asarray(data, dtype=float)
    except (TypeError, ValueError):
        raise InputError("file", str(path), "must hold a JSON list of [x, y, z] points") from None
    if pts.ndim != 2 or pts.shape[1:] != (3,):
        raise InputError("file", str(path), f"must hold a JSON list of [x, y, z] points (got shape {list(pts.shape)})")
    return pts


def _view_stages(scn: Scenario, name: str, value) -> list[tuple[str, object]]:
    """The stages a Result recorded (``solver.method_stats["stages"]``: ``[{"label", "chain"}, ...]`` or
    ``[[label, chain], ...]``), or the straight line and the final chain."""
    if not isinstance(value, Result):
        return [("straight line", straight_chain(scn)), (name, value)]
    recorded = value.solver.method_stats.get("stages")
    if recorded:
        if not isinstance(recorded, list):
            raise InputError(f"{name}.solver.stages", recorded, "must be a list of {label, chain} stages")
        stages = []
        for k, stage in enumerate(recorded):
            if isinstance(stage, dict) and "chain" in stage:
                stages.append((str(stage.get("label", f"stage {k}")), stage["chain"]))
            elif isinstance(stage, (list, tuple)) and len(stage) == 2:
                stages.append((str(stage[0]), stage[1]))
            else:
                raise InputError(f"{name}.solver.stages[{k}]", stage, "must be {label, chain} or [label, chain]")
        return stages
    if value.chain is None:
        raise InputError(f"results[{name!r}]", value.status.value, f"the {value.method} Result holds no chain")
    return [("straight line", straight_chain(scn)), (f"{value.method} {value.status.value}", value.chain)]


def _demo(args) -> int:
    from .cities._cityjson import import_cityjson, shipped_city
    from .refine._solve import solve
    from .viz._plotting import plot_scenario
    from .viz._view import view

    check_time_limit(args.time_limit, "--time-limit")
    _check_out(args.out, folder=True)
    scn = import_cityjson(shipped_city(args.city), relays=args.relays)
    result = solve(scn, method="arm2air", time_limit=args.time_limit)
    out = args.out
    paths = {"scenario": save_scenario(scn, out / f"{args.city}.json"), "result": out / "result.json"}
    result.to_json(paths["result"])
    shown: dict[str, object] = {"straight line": straight_chain(scn)}
    if result.chain is not None:
        shown[result.method] = result
    paths["view"] = out / "view.html"
    view(scn, shown, paths["view"])
    paths["png"] = out / f"{args.city}.png"
    chains = {name: value.chain if isinstance(value, Result) else value for name, value in shown.items()}
    m = result.metrics
    plot_scenario(scn, chains, paths["png"], title=f"{args.city}: {len(scn.buildings)} buildings, "
                  f"N={scn.relays} relays, {result.method} {result.status.value}")
    summary = "" if m is None else (f", C_bot {m.c_bot_bps / 1e6:.3f} Mbit/s, D_max {m.d_max_m:.3f} m, "
                                    f"delay {m.delay_s * 1e3:.1f} ms")
    print(f"{args.city}: {len(scn.buildings)} buildings, N={scn.relays}; {result.method}: "
          f"{result.status.value}{summary}, {result.timings_s.get('total', 0.0):.1f} s")
    for what, path in paths.items():
        print(f"  {what:<8} {path}")
    return 0 if result.feasible else 1


# ------------------------------------------------------------------ helpers

def _chains(args, scn: Scenario) -> list[tuple[str, np.ndarray]]:
    out = []
    files = args.chain if isinstance(args.chain, list) else [args.chain] if args.chain else []
    for path in files:  # evaluate takes one --chain, plot a list
        out.append((path.stem, _read_chain(path, scn)))
    if args.straight_line:
        out.append(("straight-line", straight_chain(scn)))
    if args.coarse:
        res = coarse_chain(scn)
        if res.chain is None:
            raise InputError("--coarse", str(args.scenario), res.message)
        out.append(("coarse-grid", res.chain))
    return out


def _read_chain(path: Path, scn: Scenario) -> np.ndarray:
    data = read_json(path, ChainError)
    if isinstance(data, dict):
        if "buildings" in data or data.get("format") == _SCENARIO_FORMAT:
            raise ChainError("file", str(path), "is a scenario file, not a chain: give a Result JSON "
                             "or a JSON list of points")
        if "chain" not in data:
            raise ChainError("file", str(path), "is a JSON object without 'chain': give a Result "
                             "JSON or a JSON list of points")
        if data["chain"] is None:
            raise ChainError(f"{path}.chain", None, f"the Result holds no chain (status {data.get('status')!r}"
                             + (f": {data['message']}" if isinstance(data.get("message"), str) and data["message"]
                                else "") + ")")
        data = data["chain"]
    with within(str(path)):
        return as_chain(scn, data)


def _chain_method(path: Path) -> str:
    """The method named in a Result file; "custom" for a plain list of points."""
    data = read_json(path, ChainError)
    method = data.get("method") if isinstance(data, dict) else None
    return method if isinstance(method, str) and method else "custom"


def _check_out(path: Path, folder: bool = False) -> None:
    """Refuse an output path that cannot be written before any work is done: a folder where
    a file is wanted (or the reverse), or a path below a regular file."""
    if not folder and path.is_dir():
        raise InputError("--out", str(path), "is a folder; give a file name")
    if folder and path.exists() and not path.is_dir():
        raise InputError("--out", str(path), "is a file; give a folder")
    for parent in path.parents:  # the nearest existing ancestor must be a writable folder
        if parent.exists():
            if not parent.is_dir():
                raise InputError("--out", str(path), f"{parent} is a file, not a folder")
            if not os.access(parent, os.W_OK):
                raise InputError("--out", str(path), f"the folder {parent} is not writable")
            return


def _floats(count: int):
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(x) for x in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}") from None
        if len(values) != count:
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}")
        return values
    return parse


_point = _floats(3)
