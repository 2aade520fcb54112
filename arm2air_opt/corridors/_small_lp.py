"""Tiny linear programs (a handful of variables, tens of rows) on one reused HiGHS instance.

The corridor builders solve about a thousand such LPs on a real city (Chebyshev centres,
region adjacency, free boxes, region bounding boxes). ``scipy.optimize.linprog`` spends many
times the solve itself on each in option checks and conversions, so the model goes straight to
one ``highspy.Highs`` per thread (a HiGHS instance is not to be shared between threads).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

import numpy as np

__all__: list[str] = []

OPTIMAL, INFEASIBLE, OTHER = "optimal", "infeasible", "other"

_LOCAL = threading.local()         # this thread's Highs and the process it was made in
_MUTE_LOCK = threading.Lock()       # file descriptor 1 is the process's: one redirect at a time


def small_lp(c, A_ub, b_ub, lower, upper) -> tuple[str, np.ndarray | None]:
    """``min c . x`` subject to ``A_ub x <= b_ub`` and ``lower <= x <= upper`` (entries of
    +-inf: no bound). Returns (status, x): ``OPTIMAL`` with the solution, ``INFEASIBLE``, or
    ``OTHER`` (unbounded, or the solver gave up), the last two with ``x = None``."""
    import highspy

    c = np.asarray(c, dtype=float)
    A = np.ascontiguousarray(A_ub, dtype=float)
    m, n = A.shape
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = n, m
    lp.col_cost_ = c
    lp.col_lower_ = np.asarray(lower, dtype=float)
    lp.col_upper_ = np.asarray(upper, dtype=float)
    lp.row_lower_ = np.full(m, -np.inf)
    lp.row_upper_ = np.asarray(b_ub, dtype=float)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = np.arange(0, m * n + 1, n, dtype=np.int32)
    lp.a_matrix_.index_ = np.tile(np.arange(n, dtype=np.int32), m)
    lp.a_matrix_.value_ = A.ravel()
    h = _solver()
    h.passModel(lp)
    h.run()
    status = h.getModelStatus()
    if status == highspy.HighsModelStatus.kUnboundedOrInfeasible:
        # presolve can leave the two undecided; the simplex without it tells them apart
        h.setOptionValue("presolve", "off")
        h.run()
        status = h.getModelStatus()
        h.setOptionValue("presolve", "choose")
    if status == highspy.HighsModelStatus.kOptimal:
        return OPTIMAL, np.array(h.getSolution().col_value)
    if status == highspy.HighsModelStatus.kInfeasible:
        return INFEASIBLE, None
    return OTHER, None


def _solver():
    """This thread's Highs (made on first use; a forked child makes its own)."""
    h = getattr(_LOCAL, "highs", None)
    if h is None or _LOCAL.pid != os.getpid():
        import highspy

        with _MUTE_LOCK, _stdout_muted():     # the constructor prints HiGHS's banner
            h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)
        _LOCAL.highs, _LOCAL.pid = h, os.getpid()
    return h


@contextlib.contextmanager
def _stdout_muted():
    """File descriptor 1 pointed at /dev/null (native code writes there, not to sys.stdout)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):       # no real stdout (a notebook): leave it
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
