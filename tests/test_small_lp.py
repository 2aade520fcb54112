"""The corridor builders' tiny LPs: the reused HiGHS instance gives scipy's answers, says
infeasible and unbounded apart, and never prints HiGHS's banner."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linprog

from arm2air_opt.corridors._small_lp import INFEASIBLE, OPTIMAL, OTHER, small_lp


def test_random_lps_match_scipy():
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = rng.normal(size=(12, 4))
        b = rng.uniform(0.5, 2.0, 12)          # the origin is feasible
        c = rng.normal(size=4)
        lo, hi = np.full(4, -3.0), np.full(4, 3.0)
        status, x = small_lp(c, A, b, lo, hi)
        ref = linprog(c, A_ub=A, b_ub=b, bounds=list(zip(lo, hi)), method="highs")
        assert status == OPTIMAL and ref.status == 0
        assert c @ x == pytest.approx(ref.fun, abs=1e-9)
        assert np.all(A @ x <= b + 1e-9) and np.all((x >= lo - 1e-9) & (x <= hi + 1e-9))


def test_infeasible_and_unbounded_are_told_apart():
    # x <= -1 and -x <= -1 (x >= 1): no point
    assert small_lp([1.0], [[1.0], [-1.0]], [-1.0, -1.0], [-np.inf], [np.inf]) == (INFEASIBLE, None)
    # minimise -x with x >= 0 only: unbounded
    assert small_lp([-1.0], [[-1.0]], [0.0], [-np.inf], [np.inf]) == (OTHER, None)


def test_no_banner_reaches_stdout():
    code = ("from arm2air_opt.corridors._small_lp import small_lp; "
            "print(small_lp([1.0], [[-1.0]], [0.0], [-1.0], [1.0])[0])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "optimal\n"
