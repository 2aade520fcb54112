"""The refinement NLP of Eq. (objective), in CasADi, solved by IPOPT.

Decision variables: the relays X (N, 3) and s, the bottleneck capacity (epigraph).

    minimise    -s + lambda_tau * sum_h L / c_h(X) + lambda_m * sum_i ||x_i - x0_i||^2
    subject to  c_h(X) >= s >= c_min             (bottleneck and minimum rate, every hop)
                ||x_{h+1} - x_h||^2 <= r_max^2   (range)
                A_h x_h <= b_h, A_h x_{h+1} <= b_h (LoS: both ends in the hop's free region)
                (1-s_k) a_k.x_h + s_k a_k.x_{h+1} <= e_k (optional pivot rows: one point of the hop)
                ((x_{h+1} - x_h) x (c_k - x_h)) . d_k >= 0 (optional edge rows: the hop's line passes an edge)
                ||x_i - x_j||^2 >= d_safe^2      (separation, every node pair but g-t)
                lo <= x_i <= hi                  (workspace box and altitude corridor)
                ||x_i - p_i||^2 <= R^2           (speed limit; only the ``speed_limit`` build)

with the exact Shannon capacity c_h = B log2(1 + SNR_1m / d_h^alpha). The paper's penalty
terms for range, altitude, separation, LoS and bounds are hard constraints here, so any
point IPOPT accepts satisfies them; and since c_h >= c_min > eps_c on that set, the clipped
delay L / max(c_h, eps_c) equals L / c_h. Units inside: Mbit/s, Mbit, seconds, metres.
The objective is J of ``_objective`` (where it meets the verified metrics) less its constant
processing-delay term lambda_tau (N+1) tau.

Pivot rows keep one point of a hop (at its parameter s_k) beyond a building's plane: the
free-hop refinement's linearised clearance, which lets a hop turn about a building's corner.
An edge row is exact where a hop passes a box's edge: seen along the edge (direction d_k, its
sign the side the box lies on), the hop's line keeps the edge's point c_k on the box's side;
with the box's nearest feature that edge, the line then misses the box whatever the turn.

The problem is built once per (N, region rows, pivot rows) as a parametric ``nlpsol`` and
re-solved with new data (endpoints, prior, regions, channel, weights); primal and primal-dual warm starts
are supported. A tracking step keeps every relay within R of where it was (p_i): that build
(``speed_limit=True``) has the anchors and R as parameters besides and is pooled apart, so
the plain solve keeps its own, smaller problem.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .._errors import InputError
from ..scene._result import Status
from ..scene._scenario import Scenario
from ._objective import MBIT, objective

__all__ = ["NLPWeights", "NLPSolution", "RefinementNLP", "borrow_refinement_nlp", "refinement_nlp"]

_MAX_WALL_S = 10.0
_DIST_EPS_M2 = 1e-6        # d = sqrt(q + eps): smooth at q = 0, 1e-3 m floor like the channel


@dataclass(frozen=True)
class NLPWeights:
    """Weights of the secondary terms, in Mbit/s per unit: delay (per second of end-to-end
    delay) and movement (per square metre of displacement from the prior). The bottleneck
    capacity has weight 1; the defaults are small so that it dominates (they were not
    selected on the validation split)."""

    delay: float = 0.02
    move: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("delay", "move"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise InputError(f"weights.{name}", value, "must be a finite number >= 0")


@dataclass(frozen=True, eq=False)
class NLPSolution:
    status: Status
    relays: np.ndarray | None
    objective: float | None
    iterations: int
    time_s: float
    return_status: str
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    stats: dict = field(default_factory=dict)
    blocks: dict = field(default_factory=dict)     # the build's constraint blocks: name -> slice of lam_g

    @property
    def success(self) -> bool:
        return self.status in (Status.OPTIMAL, Status.FEASIBLE)

    @property
    def duals(self) -> tuple | None:
        """(lam_x, lam_g, the constraint blocks of the build that gave them), for a warm start."""
        return None if self.lam_g is None else (self.lam_x, self.lam_g, self.blocks)


# IPOPT return status -> Status; a local optimum is "optimal for the NLP" only.
_IPOPT_STATUS = {
    "Solve_Succeeded": Status.OPTIMAL,
    "Solved_To_Acceptable_Level": Status.FEASIBLE,
    "Feasible_Point_Found": Status.FEASIBLE,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
    "Maximum_CpuTime_Exceeded": Status.TIMEOUT,
    "Maximum_WallTime_Exceeded": Status.TIMEOUT,
}


# IPOPT's iteration cap: polishes that converge take far fewer, and past it a polish only spends
# the budget (docs/decisions.md); the last iterate of a capped run is verified like any other.
_MAX_ITER = 150
# A tracking step's (speed-limited) polish: its converged solves took at most 34 iterations (528
# of them on 6 tracks of 50 steps), while one the speed limit leaves no chain ran to the cap
# (0.1-0.18 s a solve, past the step's limit), so its cap is lower.
_MAX_ITER_SPEED_LIMITED = 60


class RefinementNLP:
    """The parametric NLP for N relays, F half-spaces per region and K pivot rows per hop (see
    module docstring)."""

    def __init__(self, n_relays: int, n_faces: int, n_pivots: int = 0, *, max_iter: int = _MAX_ITER,
                 speed_limit: bool = False):
        import casadi as ca

        self.n, self.F, self.K = int(n_relays), int(n_faces), int(n_pivots)
        self.speed_limit = bool(speed_limit)
        self._lock = threading.Lock()
        n, F, H = self.n, self.F, self.n + 1
        X = ca.SX.sym("X", 3, n)
        s = ca.SX.sym("s")
        w = ca.vertcat(ca.vec(X), s)
        # parameters
        g, t = ca.SX.sym("g", 3), ca.SX.sym("t", 3)
        X0 = ca.SX.sym("X0", 3, n)
        A = ca.SX.sym("A", F * 3, H)           # column h: region of hop h, rows (f, d) f-major
        b = ca.SX.sym("b", F, H)
        K = self.K
        pa = ca.SX.sym("pa", K * 3, H)         # column h: pivot rows of hop h, (k, d) k-major
        pe = ca.SX.sym("pe", K, H)
        ps = ca.SX.sym("ps", K, H)
        pc = ca.SX.sym("pc", K * 3, H)         # column h: edge rows of hop h, a point of each edge
        pd = ca.SX.sym("pd", K * 3, H)         # and its direction, signed (k, d) k-major
        pf = ca.SX.sym("pf", K, H)             # 0 on an edge row in use, 1 on an unused one (0 <= 1)
        r_max, d_safe = ca.SX.sym("r_max"), ca.SX.sym("d_safe")
        snr1, alpha, bw, packet = ca.SX.sym("snr1"), ca.SX.sym("alpha"), ca.SX.sym("bw_mhz"), ca.SX.sym("L_mbit")
        lam_delay, lam_move = ca.SX.sym("lam_delay"), ca.SX.sym("lam_move")
        p = ca.vertcat(g, t, ca.vec(X0), ca.vec(A), ca.vec(b), r_max, d_safe, snr1, alpha, bw, packet,
                       lam_delay, lam_move, ca.vec(pa), ca.vec(pe), ca.vec(ps), ca.vec(pc), ca.vec(pd),
                       ca.vec(pf))
        if self.speed_limit:
            anchor, radius = ca.SX.sym("anchor", 3, n), ca.SX.sym("radius")
            p = ca.vertcat(p, ca.vec(anchor), radius)

        nodes = ca.horzcat(g, X, t)                                    # (3, N+2)
        diff = nodes[:, 1:] - nodes[:, :-1]                            # (3, N+1)
        q = ca.sum1(diff**2).T                                         # (N+1,) squared hop lengths
        dist = ca.sqrt(q + _DIST_EPS_M2)
        cap = bw * ca.log(1 + snr1 * dist ** (-alpha)) / np.log(2.0)  # (N+1,) Mbit/s
        delay = ca.sum1(packet / cap)                                  # J's delay less the constant (N+1) tau
        f = objective(s, delay, X - X0, lam_delay, lam_move, ca.sumsqr)

        cons, lbg, ubg, self.blocks = [], [], [], {}

        def block(name, expr, lo, hi):
            start = sum(int(c.numel()) for c in cons)
            cons.append(expr)
            lbg.append(np.broadcast_to(lo, (int(expr.numel()),)).astype(float))
            ubg.append(np.broadcast_to(hi, (int(expr.numel()),)).astype(float))
            self.blocks[name] = slice(start, start + int(expr.numel()))

        block("bottleneck", cap - s, 0.0, np.inf)
        block("range", q - r_max**2, -np.inf, 0.0)
        los = []
        for h in range(H):
            Ah = ca.reshape(A[:, h], 3, F).T                           # (F, 3)
            for node in (h, h + 1):
                if 1 <= node <= n:
                    los.append(Ah @ X[:, node - 1] - b[:, h])
        block("los", ca.vertcat(*los), -np.inf, 0.0)
        if K:
            pivots = []
            for h in range(H):
                Ph = ca.reshape(pa[:, h], 3, K).T                      # (K, 3)
                s_h = ps[:, h]
                pivots.append((1 - s_h) * (Ph @ nodes[:, h]) + s_h * (Ph @ nodes[:, h + 1]) - pe[:, h])
            block("pivot", ca.vertcat(*pivots), -np.inf, 0.0)
            edges = []
            for h in range(H):
                u = nodes[:, h + 1] - nodes[:, h]
                for k in range(K):
                    c_k, d_k = pc[3 * k:3 * k + 3, h], pd[3 * k:3 * k + 3, h]
                    edges.append(-ca.dot(ca.cross(u, c_k - nodes[:, h]), d_k) - pf[k, h])
            block("edge", ca.vertcat(*edges), -np.inf, 0.0)
        pairs = [(i, j) for i in range(n + 2) for j in range(i + 1, n + 2)
                 if not (i == 0 and j == n + 1)]
        self.pairs = np.array(pairs)
        sep = [ca.sumsqr(nodes[:, i] - nodes[:, j]) - d_safe**2 for i, j in pairs]
        block("separation", ca.vertcat(*sep), 0.0, np.inf)
        if self.speed_limit:
            block("speed", ca.sum1((X - anchor) ** 2).T - radius**2, -np.inf, 0.0)
        gexpr = ca.vertcat(*cons)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.n_w, self.n_p, self.n_g = int(w.numel()), int(p.numel()), int(gexpr.numel())
        # Functions for tests and diagnostics (objective, constraints, capacities).
        self.f_fun = ca.Function("f", [w, p], [f])
        self.g_fun = ca.Function("g", [w, p], [gexpr])
        self.cap_fun = ca.Function("cap", [w, p], [cap])
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": max_iter, "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-6,
            "ipopt.mu_strategy": "adaptive", "ipopt.bound_relax_factor": 0.0,
            # MUMPS's own scalings (MC64 and the like) cost a fifth of a polish on this small,
            # well-scaled system and changed no iterate (112 recorded polishes: same iteration
            # counts, objectives within 2e-16; 11-14 ms a polish instead of 15-18 ms)
            "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0,
            # CasADi fixes options when the solver is built, so one wall-time cap per solve
            # guards the caller's budget; the pipeline skips the NLP when no time is left.
            "ipopt.max_wall_time": _MAX_WALL_S,
        }
        opts_warm = dict(opts, **{"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                                  "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-6})
        # Each solver is built on its first solve: a build takes 60-220 ms (its derivatives), and
        # most builds serve only cold solves (corridor polishes) or only warm ones (free-hop rounds).
        # From a start near the NLP's optimum (the cone program's chain of the same regions), a
        # small fixed barrier: cold polishes of arm2air's candidates took 977 IPOPT iterations
        # instead of 1,211 on 40 fresh maps (seed 67) and reached the same objectives (within
        # 6e-9); from the baselines' far starts it took more and twice missed, so it is not the default.
        opts_near = dict(opts, **{"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-6})
        self._problem = {"x": w, "p": p, "f": f, "g": gexpr}
        self._options = {"refine": opts, "refine_warm": opts_warm, "refine_near": opts_near}
        self._solvers: dict = {}

    def _solver(self, name: str):
        """The IPOPT solver ``refine`` (cold), ``refine_warm`` or ``refine_near``, built on first use."""
        if name not in self._solvers:
            import casadi as ca

            with _BUILD_LOCK:
                self._solvers[name] = ca.nlpsol(name, "ipopt", self._problem, self._options[name])
        return self._solvers[name]

    # ---------------------------------------------------------------------------------

    def parameters(self, scenario: Scenario, prior: np.ndarray, A: np.ndarray, b: np.ndarray,
                   weights: NLPWeights, pivots: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                   speed: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        """The parameter vector: prior (N, 3), region rows A (N+1, F', 3) and b (N+1, F'),
        F' <= F (padded here with 0.x <= 1), pivot rows (a (N+1, K', 3), e (N+1, K'),
        s (N+1, K'), and optionally the edge rows' points and signed directions c, d
        (N+1, K', 3)), K' <= K (padded likewise), and ``speed`` = (anchors (N, 3), R metres),
        which the ``speed_limit`` build requires and the plain one refuses."""
        if (speed is not None) != self.speed_limit:
            raise InputError("speed", None if speed is None else "given",
                             "is required by the speed-limited NLP and refused by the plain one")
        n, F, H, K = self.n, self.F, self.n + 1, self.K
        if A.shape[1] > F:
            raise InputError("regions", A.shape, f"have more than {F} half-spaces")
        Ap = np.zeros((H, F, 3))
        bp = np.ones((H, F))
        Ap[:, :A.shape[1]] = A
        bp[:, :A.shape[1]] = b
        pa, pe, ps = np.zeros((H, K, 3)), np.ones((H, K)), np.zeros((H, K))
        pc, pd = np.zeros((H, K, 3)), np.zeros((H, K, 3))
        if pivots is not None:
            k = pivots[1].shape[1]
            if k > K:
                raise InputError("pivots", pivots[1].shape, f"have more than {K} rows per hop")
            pa[:, :k], pe[:, :k], ps[:, :k] = pivots[:3]
            if len(pivots) == 5:
                pc[:, :k], pd[:, :k] = pivots[3:]
        ch = scenario.channel
        return np.concatenate([
            scenario.gateway, scenario.target, np.asarray(prior, float).reshape(n, 3).ravel(),
            Ap.reshape(H, F * 3).T.ravel(order="F"), bp.T.ravel(order="F"),
            [scenario.r_max, scenario.d_safe, ch.snr_at_1m, ch.pathloss_exponent, ch.bandwidth_hz / MBIT,
             ch.packet_bits / MBIT, weights.delay, weights.move],
            pa.reshape(H, K * 3).T.ravel(order="F"), pe.T.ravel(order="F"), ps.T.ravel(order="F"),
            pc.reshape(H, K * 3).T.ravel(order="F"), pd.reshape(H, K * 3).T.ravel(order="F"),
            # unused edge rows read 0 <= 1: a row held at its bound would leave IPOPT a degenerate slack
            (~np.any(pd != 0.0, axis=2)).astype(float).T.ravel(order="F"),
            *(() if speed is None else (np.asarray(speed[0], float).reshape(n, 3).ravel(), [float(speed[1])])),
        ])

    def bounds(self, scenario: Scenario, speed: tuple[np.ndarray, float] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds: the workspace box, cut to the box around each speed ball."""
        ws = scenario.workspace
        lo = np.tile([ws.min[0], ws.min[1], ws.z_min], (self.n, 1))
        hi = np.tile([ws.max[0], ws.max[1], ws.z_max], (self.n, 1))
        if speed is not None:
            anchor = np.asarray(speed[0], float).reshape(self.n, 3)
            lo, hi = np.maximum(lo, anchor - speed[1]), np.minimum(hi, anchor + speed[1])
        c_min = scenario.channel.min_rate_bps / MBIT
        return np.concatenate([lo.ravel(), [c_min]]), np.concatenate([hi.ravel(), [np.inf]])

    def adopted_duals(self, duals: tuple | None) -> tuple[np.ndarray, np.ndarray] | None:
        """``duals`` (lam_x, lam_g[, blocks]) in this build's shape: as they are from a build of
        this layout (the same blocks; without blocks, the same length); from another build of
        the same N (``NLPSolution.duals``), the bound multipliers and those of the rows that mean
        the same in both (bottleneck, range, separation), the rest zero (its region, pivot and
        edge rows hold other planes); else None. A free-hop round started so from the corridor
        polish took 423 iterations over 20 maps' stages instead of 510."""
        if duals is None or duals[1] is None or len(duals[0]) != self.n_w:
            return None
        blocks = duals[2] if len(duals) > 2 else None
        if blocks == self.blocks or (blocks is None and len(duals[1]) == self.n_g):
            return duals[0], duals[1]
        if blocks is None:
            return None
        lam_g = np.zeros(self.n_g)
        for name in ("bottleneck", "range", "separation"):
            here, there = self.blocks[name], blocks.get(name)
            if there is None or there.stop - there.start != here.stop - here.start:
                return None
            lam_g[here] = duals[1][there]
        return duals[0], lam_g

    def initial_point(self, p: np.ndarray, relays: np.ndarray) -> np.ndarray:
        """w0 with s at the start chain's bottleneck capacity."""
        w = np.concatenate([np.asarray(relays, float).ravel(), [0.0]])
        w[-1] = float(np.min(np.asarray(self.cap_fun(w, p)).ravel()))
        return w

    def solve(self, scenario: Scenario, start: np.ndarray, prior: np.ndarray, A: np.ndarray, b: np.ndarray,
              weights: NLPWeights = NLPWeights(), *, duals: tuple[np.ndarray, np.ndarray] | None = None,
              time_limit: float | None = None, pivots=None,
              relay_box: tuple[np.ndarray, np.ndarray] | None = None,
              speed: tuple[np.ndarray, float] | None = None, near_optimum: bool = False) -> NLPSolution:
        """Solve from the relays ``start`` (N, 3). ``duals`` = (lam_x, lam_g) from an earlier
        solve gives a primal-dual warm start; ``pivots``: see ``parameters``; ``relay_box``:
        bounds (lo, hi) (N, 3) on each relay within the workspace (a trust region); ``speed``
        = (anchors (N, 3), R): every relay within R metres of its anchor (the ``speed_limit``
        build only); ``near_optimum``: the start is close to the optimum (a cold solve then
        starts with a small barrier parameter)."""
        t0 = time.perf_counter()
        p = self.parameters(scenario, prior, A, b, weights, pivots, speed)
        lbx, ubx = self.bounds(scenario, speed)
        if relay_box is not None:
            lbx[:-1] = np.maximum(lbx[:-1], np.asarray(relay_box[0], float).ravel())
            ubx[:-1] = np.minimum(ubx[:-1], np.asarray(relay_box[1], float).ravel())
        w0 = np.clip(self.initial_point(p, start), lbx, ubx)
        args = {"x0": w0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": self._lbg, "ubg": self._ubg}
        if duals is not None:
            args["lam_x0"], args["lam_g0"] = duals
        with self._lock:        # a CasADi solver keeps its working memory inside: one call at a time
            try:
                if time_limit is not None and time_limit <= 0:
                    raise TimeoutError("no time left for the NLP")
                solver = self._solver("refine_warm" if duals is not None else
                                      "refine_near" if near_optimum else "refine")
                out = solver(**args)
            except Exception as exc:  # IPOPT/CasADi failure becomes a status
                return NLPSolution(Status.FAILED, None, None, 0, time.perf_counter() - t0,
                                   f"{type(exc).__name__}: {exc}")
            stats = solver.stats()
        code = stats.get("return_status", "unknown")
        status = _IPOPT_STATUS.get(code, Status.FAILED)
        w = np.asarray(out["x"]).ravel()
        return NLPSolution(
            status=status, relays=w[:-1].reshape(self.n, 3), objective=float(out["f"]),
            iterations=int(stats.get("iter_count", 0)), time_s=time.perf_counter() - t0, return_status=code,
            lam_x=np.asarray(out["lam_x"]).ravel(), lam_g=np.asarray(out["lam_g"]).ravel(),
            stats={"t_wall_solver_s": float(stats.get("t_wall_total", np.nan))}, blocks=self.blocks,
        )


def _key(n_relays: int, n_faces: int, n_pivots: int = 0, speed_limit: bool = False) -> tuple[int, int, int, bool]:
    """(N, F, K, speed_limit) with F rounded up to a multiple of 6, so that box and polytope
    regions of similar size share one build."""
    return int(n_relays), max(6, int(np.ceil(n_faces / 6.0)) * 6), int(n_pivots), bool(speed_limit)


_CACHE: dict[tuple[int, int, int, bool], RefinementNLP] = {}
_CACHE_LOCK = threading.Lock()
# Built instances lent to one caller at a time: concurrent solves each get their own, so no
# CasADi working memory is shared between threads and none waits on another's lock.
_IDLE: dict[tuple[int, int, int, bool], list[RefinementNLP]] = {}
_IDLE_LOCK = threading.Lock()
_BUILD_LOCK = threading.Lock()          # CasADi's code generation and plugin loading, one at a time


def _build(key: tuple[int, int, int, bool]) -> RefinementNLP:
    with _BUILD_LOCK:
        return RefinementNLP(key[0], key[1], key[2], speed_limit=key[3],
                             max_iter=_MAX_ITER_SPEED_LIMITED if key[3] else _MAX_ITER)


def refinement_nlp(n_relays: int, n_faces: int) -> RefinementNLP:
    """The NLP for (N, F), one per process; its ``solve`` runs one call at a time (concurrent
    callers wait), so a threaded program should ``borrow_refinement_nlp`` instead."""
    key = _key(n_relays, n_faces)
    with _CACHE_LOCK:
        if key not in _CACHE:
            _CACHE[key] = _build(key)
        return _CACHE[key]


@contextmanager
def borrow_refinement_nlp(n_relays: int, n_faces: int, n_pivots: int = 0, *,
                          speed_limit: bool = False) -> Iterator[RefinementNLP]:
    """An NLP for (N, F, K) for this caller alone while the ``with`` block lasts: an idle built
    one, or a new build when every built one is lent out; ``speed_limit``: the build with the
    tracking step's speed limit."""
    key = _key(n_relays, n_faces, n_pivots, speed_limit)
    with _IDLE_LOCK:
        idle = _IDLE.setdefault(key, [])
        nlp = idle.pop() if idle else None
    if nlp is None:
        nlp = _build(key)
    try:
        yield nlp
    finally:
        with _IDLE_LOCK:
            _IDLE[key].append(nlp)
