"""robocal.optim: batched ask/tell metaheuristics, an LM adapter, a registry, test functions.

>>> from robocal.optim import Problem, minimize, functions
>>> res = minimize(Problem(functions.sphere, [-5] * 4, [5] * 4), "pso", seed=0)

Registry names (see :func:`names` and :func:`describe`): pso, ipso, psoga,
ga, acor, rbmo, mrbmo, swo, aswo, ooa, ampso, lm.

Many problems at once: :func:`minimize_many` (K problems, one objective call on (K, n, d)).
"""

from . import functions
from .base import (REGISTRY, STOP_REASONS, History, OptimizeResult, Optimizer, Problem, describe, get,
                   minimize, names, population_names, register)
from . import pso as _pso  # noqa: F401  (registers pso, ipso, psoga, ampso)
from . import ga as _ga  # noqa: F401  (registers ga, acor)
from . import rbmo as _rbmo  # noqa: F401  (registers rbmo, mrbmo)
from . import swo as _swo  # noqa: F401  (registers swo, aswo)
from . import ooa as _ooa  # noqa: F401  (registers ooa)
from . import lm as _lm  # noqa: F401  (registers lm: MINPACK Levenberg-Marquardt, and trf: trust-region reflective)
from .multi import MULTI_METHODS, MultiResult, minimize_many

__all__ = ["Problem", "minimize", "History", "OptimizeResult", "Optimizer", "get", "names", "describe",
           "register", "population_names", "REGISTRY", "STOP_REASONS", "functions", "minimize_many", "MultiResult", "MULTI_METHODS"]
