"""What the benchmarks check and time of every fit, in one place.

``certified`` re-checks a fitted model's certificate from its arrays (an
exact eigenvalue computation, not the estimator's own attribute alone);
``path_dtw`` is the DTW of a rollout that diverges counted as infinite;
``timed_fit`` fits with the warnings of the benchmark's many fits silenced;
``add_auto_steps_option`` / ``use_auto_steps``: the ``--auto-steps K`` of the
warp benchmarks (the greedy warps' size of ``warp="auto"``, to measure another).
"""

import time
import warnings

import numpy as np

from lpv_estimators.datasets import lasa_shape_names
from lpv_estimators.lpv import warp_select
from lpv_estimators.metrics import dtw_distance
from lpv_estimators.policy.lyapunov import LyapunovConstraint


def _parts(model):
    """The mixture estimators a model certifies (a pose policy has two)."""
    if hasattr(model, "orientation_model_"):
        return (model.position_model_, model.orientation_model_)
    return (model,)


def certified(model):
    """``A_c^T P + P A_c >= eps P`` of every component, dimensionless, and every warp step's bound.

    ``eps`` is dimensionless: in the data's time unit the margin is
    ``eps / time_scale_``. Also ``stability_margin_ >= eps`` (the estimator's
    own record) and, with a warp, ``warp_slack_ > 0``.
    """
    ok = bool(model.stability_margin_ >= model.eps)
    for part in _parts(model):
        margins = LyapunovConstraint(part.lyapunov_matrix_).margin(part.A_ * part.time_scale_)
        ok &= bool(np.all(margins >= part.eps) and getattr(part, "warp_slack_", 1.0) > 0)
    return ok


def path_dtw(demo, path):
    """``dtw_distance(demo, path)``; infinite for a rollout with non-finite states."""
    return float(dtw_distance(demo, path)) if np.all(np.isfinite(path)) else np.inf


def timed_fit(model, X, y, sequence_ids=None):
    """``model.fit(X, y, sequence_ids=...)`` without warnings; returns ``(model, seconds)``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        model.fit(X, y, sequence_ids=sequence_ids)
    return model, time.perf_counter() - t0


def add_shapes_option(parser):
    """``--shapes SHAPE ...`` on a benchmark's ``parser``, all 26 single LASA shapes by default."""
    parser.add_argument("--shapes", nargs="+", choices=lasa_shape_names(), metavar="SHAPE",
                        default=lasa_shape_names(), help="LASA shapes (default: all 26)")


def add_auto_steps_option(parser):
    """``--auto-steps K`` on a benchmark's ``parser`` (default: the package's size)."""
    parser.add_argument("--auto-steps", type=int, metavar="K",
                        help="steps of the greedy warps of warp='auto' (default: the package's "
                             "AUTO_WARP_STEPS); to measure another size")


def use_auto_steps(n_steps):
    """Fit ``warp="auto"`` with greedy warps of ``n_steps`` only (None: the package's sizes).

    The estimator reads ``AUTO_WARP_STEPS`` and ``AUTO_FALLBACK_STEPS`` at every fit, so
    this holds for the rest of the run; the smaller warps' search is off (one size
    measured).
    """
    if n_steps is not None:
        warp_select.AUTO_WARP_STEPS = n_steps
        warp_select.AUTO_FALLBACK_STEPS = 0
