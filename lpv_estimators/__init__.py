"""Stable, time-independent motion policies learned from demonstrations.

Implements Medina & Billard, "Learning Stable Task Sequences from
Demonstration with Linear Parameter Varying Systems and Hidden Markov
Models" (CoRL 2017) as scikit-learn estimators.
"""

from ._hmm import HMMLPVSequencer
from ._lpv import StableLPVRegressor
from ._seds import SEDSRegressor
from ._stable_qp import QPSolverError
from ._stops import estimate_n_subtasks

__all__ = [
    "HMMLPVSequencer", "QPSolverError", "SEDSRegressor", "StableLPVRegressor",
    "estimate_n_subtasks",
]
__version__ = "0.2.0"
