"""arm2air_opt: relay UAV chains in 3D cities as an optimisation library: scenarios, cities,
channel model, exact verification, free-space corridors, the mixed-integer corridor model
(SCIP, HiGHS, Drake), the CasADi/IPOPT refinement NLP and ``solve()``. Imports numpy and
scipy at import time; casadi, pydrake, pyscipopt, highspy (and matplotlib) when used. Never
torch.

    import arm2air_opt as ao
    scn = ao.generate_city("downtown", seed=7)
    m = ao.evaluate(scn, ao.straight_chain(scn))
    res = ao.solve(scn, method="arm2air", time_limit=30)

One subpackage per concept, in the order of the data flow (each imports only those above it):
``scene`` (the problem and the verifier), ``planning`` (grid routes and paths), ``cities``
(generated and imported maps), ``corridors`` (free regions), ``model`` (the mixed-integer
corridor model and its backends), ``bounds`` (lower bounds on the longest hop), ``refine``
(the methods and ``solve()``) and ``viz`` (figures and the browser view). Every public name
is re-exported here.
"""

from . import bounds, cities, corridors, model, planning, refine, scene, viz
from ._errors import ChainError, InputError, ScenarioError
from .bounds import *  # noqa: F403
from .cities import *  # noqa: F403
from .corridors import *  # noqa: F403
from .model import *  # noqa: F403
from .planning import *  # noqa: F403
from .refine import *  # noqa: F403
from .scene import *  # noqa: F403
from .viz import *  # noqa: F403

__version__ = "0.1.0"

__all__ = ["ChainError", "InputError", "ScenarioError", *scene.__all__, *planning.__all__, *cities.__all__,
           *corridors.__all__, *model.__all__, *bounds.__all__, *refine.__all__, *viz.__all__]
