"""Stable, time-independent motion policies learned from demonstrations.

Implements Medina & Billard, "Learning Stable Task Sequences from
Demonstration with Linear Parameter Varying Systems and Hidden Markov
Models" (CoRL 2017) as scikit-learn estimators.

The estimators are imported on first use, so ``lpv_estimators.policy`` (the
numpy-only evaluator of exported policies) loads without scikit-learn.
"""

import importlib

from ._compat import install as _install_renamed_modules

__all__ = [
    "HMMLPVSequencer", "PoseHMMSequencer", "PoseLPVRegressor", "QPSolverError", "SEDSRegressor",
    "StableLPVRegressor", "estimate_n_subtasks", "pose_velocities",
]
__version__ = "0.2.0"

# public name -> the module that defines it
_HOMES = {
    "HMMLPVSequencer": ".hmm.estimator",
    "StableLPVRegressor": ".lpv.estimator",
    "SEDSRegressor": ".seds.estimator",
    "QPSolverError": "._core.qp_backend",
    "estimate_n_subtasks": ".hmm.stops",
    "PoseLPVRegressor": ".pose.estimator",
    "PoseHMMSequencer": ".pose.sequencer",
    "pose_velocities": ".pose.velocities",
}

_install_renamed_modules(__name__)


def __getattr__(name):
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
