"""Stable, time-independent motion policies learned from demonstrations.

Implements Medina & Billard, "Learning Stable Task Sequences from
Demonstration with Linear Parameter Varying Systems and Hidden Markov
Models" (CoRL 2017) as scikit-learn estimators.
"""

from .hmm.estimator import HMMLPVSequencer
from .lpv.estimator import StableLPVRegressor
from .seds.estimator import SEDSRegressor
from ._core.stable_qp import QPSolverError
from .hmm.stops import estimate_n_subtasks

__all__ = [
    "HMMLPVSequencer", "QPSolverError", "SEDSRegressor", "StableLPVRegressor",
    "estimate_n_subtasks",
]
__version__ = "0.2.0"
