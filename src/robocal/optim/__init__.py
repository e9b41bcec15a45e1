"""robocal.optim: batched ask/tell metaheuristics, an LM adapter, a registry, test functions.

>>> from robocal.optim import Problem, minimize, functions
>>> res = minimize(Problem(functions.sphere, [-5] * 4, [5] * 4), "pso", seed=0)

Registry names (see :func:`names` and :func:`describe`): pso, ipso, psoga,
ga, acor, rbmo, mrbmo, swo, aswo, ooa, ampso, lm.
"""

from . import functions
from .base import (REGISTRY, STOP_REASONS, History, OptimizeResult, Optimizer, Problem, describe, get,
                   minimize, names, register)
from . import pso as _pso  # noqa: F401  (registers pso, ipso, psoga, ampso)
from . import ga as _ga  # noqa: F401  (registers ga, acor)
from . import rbmo as _rbmo  # noqa: F401  (registers rbmo, mrbmo)
from . import swo as _swo  # noqa: F401  (registers swo, aswo)
from . import ooa as _ooa  # noqa: F401  (registers ooa)
from . import lm as _lm  # noqa: F401  (registers lm)

__all__ = ["Problem", "minimize", "History", "OptimizeResult", "Optimizer", "get", "names", "describe",
           "register", "REGISTRY", "STOP_REASONS", "functions"]
