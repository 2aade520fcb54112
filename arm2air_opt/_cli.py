"""``python -m arm2air_opt``: generate, import-cityjson, evaluate, solve, plot."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ._cities import FAMILIES, SPLITS, TARGET_SCALE, generate_city, split_specs
from ._coarse import coarse_chain
from ._errors import ChainError, InputError
from ._metrics import Metrics, as_chain, evaluate, straight_chain
from ._mi_backends import BACKENDS
from ._refine import METHODS
from ._result import Result, Status
from ._scenario import Scenario
from ._scenario_io import load_scenario, save_scenario
from ._validate import read_json


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, PermissionError) as err:
        print(f"error: {err.filename}: {err.strerror}", file=sys.stderr)
        return 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m arm2air_opt", description=__doc__)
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
    c.add_argument("city", type=Path, help="CityJSON file (versions 1.0, 1.1, 2.0)")
    c.add_argument("--out", type=Path, required=True, help="scenario file to write")
    c.add_argument("--gateway", type=_point, help="x,y,z in local metres (default: chosen automatically)")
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
    e.add_argument("--json", action="store_true", help="print a Result as JSON instead of a table")
    e.set_defaults(run=_evaluate)

    so = sub.add_parser("solve", help="refine a relay chain and write a Result (chain, status, metrics, timings)")
    so.add_argument("scenario", type=Path)
    so.add_argument("--warm", type=Path, help="warm-start chain: Result JSON or list of points "
                    "(default: the best start available)")
    so.add_argument("--prior", type=Path, help="prior chain X0 of the movement term (default: the warm start)")
    so.add_argument("--method", choices=METHODS, default="arm2air", help="(default %(default)s)")
    so.add_argument("--backend", choices=BACKENDS, help="mixed-integer backend (default scip)")
    so.add_argument("--time-limit", type=float, default=30.0, help="seconds for the whole solve (default %(default)s)")
    so.add_argument("--out", type=Path, required=True, help="Result JSON to write")
    so.set_defaults(run=_solve)

    pl = sub.add_parser("plot", help="PNG with the planar and the 3D view of a scenario and chains")
    pl.add_argument("scenario", type=Path)
    _chain_source(pl, multiple=True)
    pl.add_argument("--out", type=Path, required=True, help="PNG file to write")
    pl.add_argument("--title", help="figure title")
    pl.set_defaults(run=_plot)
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
        for i, (family, seed) in enumerate(split_specs(args.split)):
            scn = generate_city(family, seed, relays=args.relays, scale_h=args.scale_h,
                                scale_v=args.scale_v, split=args.split)
            path = save_scenario(scn, out / f"{args.split}_{i:03d}_{family}_{seed}.json")
            print(f"{path}  ({len(scn.buildings)} buildings)")
        return 0
    if not args.family or args.seed is None:
        raise InputError("--family", args.family, "give --family and --seed, or --split")
    scn = generate_city(args.family, args.seed, relays=args.relays, scale_h=args.scale_h, scale_v=args.scale_v)
    path = save_scenario(scn, args.out or Path(f"{args.family}_{args.seed}.json"))
    print(f"{path}  ({len(scn.buildings)} buildings, N={scn.relays}, r_max={scn.r_max:g} m)")
    return 0


def _import_cityjson(args) -> int:
    from ._cityjson import import_cityjson

    scn = import_cityjson(args.city, gateway=args.gateway, target=args.target, crop=args.crop,
                          relays=args.relays, r_max=args.r_max, d_safe=args.d_safe, altitude=args.altitude)
    path = save_scenario(scn, args.out)
    size = scn.workspace.size
    print(f"{path}  ({len(scn.buildings)} buildings, {size[0]:.0f} m x {size[1]:.0f} m, "
          f"gateway {np.round(scn.gateway, 2).tolist()}, target {np.round(scn.target, 2).tolist()})")
    return 0


def _evaluate(args) -> int:
    scn = load_scenario(args.scenario)
    chains = _chains(args, scn)
    if len(chains) != 1:
        raise InputError("--chain", [name for name, _ in chains],
                         "give exactly one of --chain FILE, --straight-line, --coarse")
    (label, chain), = chains
    prior = None if args.prior is None else _read_chain(args.prior, scn)
    metrics = evaluate(scn, chain, prior)
    result = Result(label, Status.FEASIBLE if metrics.feasible else Status.INFEASIBLE, metrics.chain, metrics,
                    message="; ".join(metrics.violations(scn)))
    print(result.to_json() if args.json else _table(scn, label, metrics))
    return 0


def _solve(args) -> int:
    from ._refine import solve
    from ._warmstart import ChainStart

    scn = load_scenario(args.scenario)
    warm = None if args.warm is None else ChainStart(_read_chain(args.warm, scn), name=args.warm.stem)
    prior = None if args.prior is None else _read_chain(args.prior, scn)
    result = solve(scn, prior=prior, warm_start=warm, method=args.method, backend=args.backend,
                   time_limit=args.time_limit)
    result.to_json(args.out)
    m = result.metrics
    summary = "" if m is None else (f", C_bot {m.c_bot_bps / 1e6:.3f} Mbit/s, D_max {m.d_max_m:.3f} m, "
                                    f"delay {m.delay_s * 1e3:.1f} ms")
    print(f"{args.out}  ({result.method}: {result.status.value}{summary}, "
          f"{result.timings_s.get('total', 0.0):.3f} s)  {result.message}")
    return 0 if result.feasible else 1


def _plot(args) -> int:
    from ._plotting import plot_scenario

    scn = load_scenario(args.scenario)
    chains = dict(_chains(args, scn))
    plot_scenario(scn, chains or None, args.out, title=args.title)
    print(args.out)
    return 0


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
        if "chain" not in data or data["chain"] is None:
            raise InputError(f"{path}.chain", None, "the Result holds no chain")
        data = data["chain"]
    return as_chain(scn, data)


def _table(scn: Scenario, label: str, m: Metrics) -> str:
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
