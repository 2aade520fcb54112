"""Backends for the mixed-integer corridor model, one module each behind a small registry.

Every backend takes the same model and returns a ``CorridorSolution``; each maps its own
status codes onto ``Status`` in one table. A backend that fails, times out or cannot be
imported gives a status and a message, never an exception.

- ``scip`` (``_scip``): exact; the default certifying backend.
- ``highs`` (``_highs``): a MILP with polyhedral outer approximation of the cones; exact.
- ``drake-bnb`` (``_drake_bnb``): Drake's ``MixedIntegerBranchAndBound``; exact but slow.
- ``gcs`` (``_gcs``): Drake ``GraphOfConvexSets`` relaxation and rounding; not a certificate.

The exact backends run in a child process (``_child``), so a native crash or hang becomes a
status. ``options["cutoff"]`` (the exact backends; metres): only solutions whose longest hop
is below it are of interest. A backend that finds none reports ``infeasible``, "below the
cutoff": no assignment of the model has a shorter longest hop (for ``highs``, whose
polyhedral cones underestimate every hop, this holds for the exact cones too).

Solver output (SCIP's and HiGHS's logs, Drake's INFO lines) is shown only when asked:
``options["verbose"]``, or by default when the ``arm2air_opt`` logger is enabled for DEBUG
(``solve --verbose`` on the command line sets it).

The exact backends run in a child process (``_isolate``): a crash in a native solver
library becomes ``failed`` with the signal named, a hang past the time limit (plus
``GRACE_S`` and 5 % of the limit) ``timeout``; the caller lives on. The child gets the
model as arrays and returns the raw solution; decoding and status mapping happen here.
"""

from ._registry import BACKENDS, CUTOFF_BACKENDS, EXACT_BACKENDS, solve_corridor_problem
from ._solution import CorridorSolution

__all__ = ["BACKENDS", "CUTOFF_BACKENDS", "EXACT_BACKENDS", "CorridorSolution", "solve_corridor_problem"]
