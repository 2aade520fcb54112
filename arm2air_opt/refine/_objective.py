"""J, the refinement objective, written once for the NLP's CasADi symbols and for verified metrics.

    J = -c_bot + w_delay * delay + w_move * sum_i ||x_i - x0_i||^2     (Mbit/s, s, m^2)

Lower is better. The capacity is in Mbit/s (``MBIT`` bits), so the weights are in Mbit/s per
second of delay and per square metre of displacement (``NLPWeights``).

The NLP and the verifier feed it different but related inputs. The NLP passes its epigraph
variable s for c_bot (s <= c_h on every hop, so s = min_h c_h at an optimum) and its delay
sum_h L / c_h(X); the verified J passes ``Metrics.c_bot_bps`` and ``Metrics.delay_s``, which
is sum_h L / max(c_h, eps_c) + (N+1) tau with c_h = 0 on a blocked hop. Hence, on a chain
whose hops all have line of sight and capacity >= eps_c, the NLP's objective at s = c_bot is

    f_NLP(X, s = c_bot) = J(metrics) - w_delay (N+1) tau

exactly but for the NLP's smoothed distance sqrt(q + 1e-6 m^2), which moves each L / c_h by at
most alpha 1e-6 m^2 / (2 d_h^2) relative (about 1e-8 on metre-scale hops). The constant is
left out of the NLP as it moves no optimum; and on the NLP's feasible set every hop lies in a
free region with c_h >= c_min > eps_c, so there the clip is inactive.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ._nlp import NLPWeights

__all__ = ["MBIT", "objective", "objective_value"]

MBIT = 1e6  # bits per Mbit: J's capacity unit is Mbit/s


def _np_sumsqr(a) -> float:
    return float(np.sum(np.square(a)))


def objective(c_bot_mbps, delay_s, displacement, w_delay, w_move, sumsqr: Callable = _np_sumsqr):
    """J from the bottleneck capacity (Mbit/s), the delay (s), the relays' displacement from
    the prior (m) and the weights; ``sumsqr`` sums squares (``casadi.sumsqr`` for symbols)."""
    return -c_bot_mbps + w_delay * delay_s + w_move * sumsqr(displacement)


def objective_value(c_bot_bps: float, delay_s: float, relays: np.ndarray, prior: np.ndarray | None,
                    weights: NLPWeights) -> float:
    """J of a verified chain: ``Metrics.c_bot_bps`` and ``Metrics.delay_s``, the relays (N, 3)
    and the prior they moved from (None: no movement term)."""
    displacement = 0.0 if prior is None else np.asarray(relays, float) - np.asarray(prior, float)
    return float(objective(c_bot_bps / MBIT, delay_s, displacement, weights.delay, weights.move))
