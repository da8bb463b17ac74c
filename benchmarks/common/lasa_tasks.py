"""The LASA benchmark's grid: conditions, estimators, tasks, and one task's run.

A *task* is one fit: a dict ``shape, condition, C, protocol, subsample,
seed``. :func:`make_tasks` builds the grid, :func:`run_task` fits and
measures one task and returns its CSV row (a failed fit is a row with an
``error``, not an exception). :func:`run_task` is what a worker process runs:
it depends only on its argument, the installed ``lpv_estimators`` and this
folder's modules.
"""

import time
import warnings

import numpy as np

from .lasa_cache import package_fingerprint
from .lasa_rollouts import (
    ARRIVAL_HORIZON, CONVERGENCE_TOL, FAR_DISTANCE, ROLLOUT_HORIZON, demo_arrays,
    far_start_metrics, rollout_metrics,
)
from lpv_estimators import SEDSRegressor, StableLPVRegressor
from lpv_estimators.datasets import load_lasa
from lpv_estimators.metrics import attractor_error, velocity_rmse

QUICK_SHAPES = ["Angle", "CShape", "GShape", "Sshape"]
QUICK_C = [3, 7]
FULL_C = [1, 3, 5, 7, 10, 15, 20, 25]
PROTOCOLS = {"all7": (range(7), range(7)), "split": (range(4), range(4, 7))}
# condition -> (method, attractor known?, SEDS objective, LPV-EM lyapunov form)
CONDITIONS = {
    "SEDS-known": ("SEDS", True, "mse", None),
    "SEDS-unknown": ("SEDS", False, "likelihood", None),
    "LPV-EM-known": ("LPV-EM", True, None, "identity"),
    "LPV-EM-unknown": ("LPV-EM", False, None, "identity"),
    "LPV-EM-P-known": ("LPV-EM", True, None, "learned"),
    "LPV-EM-P-unknown": ("LPV-EM", False, None, "learned"),
    "SEDS-unknown-mse": ("SEDS", False, "mse", None),
}
# The paper's four conditions: its claims are evaluated on these.
PAPER_CONDITIONS = ["SEDS-known", "SEDS-unknown", "LPV-EM-known", "LPV-EM-unknown"]
MAIN_CONDITIONS = PAPER_CONDITIONS + ["LPV-EM-P-known", "LPV-EM-P-unknown"]
# learned-P condition -> its identity-form counterpart
LEARNED_VS_IDENTITY = {"LPV-EM-P-known": "LPV-EM-known", "LPV-EM-P-unknown": "LPV-EM-unknown"}

# The columns of lasa_results.csv, with units (the legend summary.md ends with).
COLUMNS = {
    "shape": "LASA shape",
    "condition": "one of CONDITIONS (see --help)",
    "method": "SEDS or LPV-EM",
    "attractor_known": "True: the true attractor was given to the estimator",
    "objective": "SEDS objective (mse or likelihood; empty for LPV-EM)",
    "C": "number of components (local linear systems)",
    "protocol": "all7 (train = test = 7 demos) or split (train on 1-4, test on 5-7)",
    "subsample": "every k-th sample kept",
    "seed": "random_state of the estimator",
    "n_train": "training samples",
    "n_test": "test samples",
    "velocity_error": "mean over test samples of ||xi_dot - xi_dot_hat|| (mm/s)",
    "velocity_error_train": "the same on the training samples (mm/s)",
    "attractor_error": "||xi*_hat - xi*|| (mm; 0 when given)",
    "attractor_x": "learned attractor, x (mm)",
    "attractor_y": "learned attractor, y (mm)",
    "fit_time": "wall time of fit (s)",
    "task_time": "wall time of the whole task in its worker: data, fit, predictions, "
                 "rollouts (s)",
    "n_iter": "EM (LPV-EM) or optimizer (SEDS) iterations",
    "fit_converged": "the estimator's converged_",
    "stability_margin": "stability_margin_ of the fit (dimensionless, >= eps)",
    "eps": "required margin eps (dimensionless)",
    "certified": "stability_margin >= eps",
    "dtw_mean": "mean over test demos of the DTW distance rollout vs demo, summed over the "
                "warping path (mm)",
    "dtw_normalized_mean": "dtw_mean / (2 x demo length) (mm per aligned point)",
    "sea_mean": "mean over test demos of the swept error area rollout vs demo (mm^2)",
    "n_rollouts": "rollouts from the test demos' starts",
    "n_rollouts_converged": f"of them, those within {CONVERGENCE_TOL:g} mm of the model's "
                            f"attractor after {ROLLOUT_HORIZON:g} demo durations",
    "rollouts_converged": "n_rollouts_converged == n_rollouts",
    "final_distance_max": "largest final distance of a rollout from the model's attractor (mm)",
    "final_goal_distance_max": "largest final distance of a rollout from the origin, the "
                               "LASA goal (mm)",
    "arrival_ratio_max": f"max over test demos of (first time within {CONVERGENCE_TOL:g} mm of "
                         f"the attractor) / (demo duration); inf: not within "
                         f"{ARRIVAL_HORIZON:g} durations",
    "far_starts_converged": f"all 3 far starts ({FAR_DISTANCE:g} mm outside the training "
                            f"states' box) end within {CONVERGENCE_TOL:g} mm of the attractor",
    "far_final_distance_max": "largest final distance of a far start from the attractor (mm)",
    "lyapunov": "identity (A + A^T >= eps I) or learned (A^T P + P A >= eps P)",
    "n_warnings": "warnings raised during fit",
    "error": "exception of a failed fit (empty: success)",
}
FIELDS = list(COLUMNS)


_SHAPES = {}


def load_shape(shape, subsample):
    # One load per worker process and shape: a cache, nothing a result depends on.
    key = (shape, subsample)
    if key not in _SHAPES:
        _SHAPES[key] = load_lasa(shape, subsample=subsample)
    return _SHAPES[key]


def make_estimator(condition, C, attractor, seed):
    """The estimator of one condition (``attractor`` is the true goal)."""
    method, known, objective, lyapunov = CONDITIONS[condition]
    att = np.asarray(attractor, dtype=float) if known else None
    if method == "SEDS":
        return SEDSRegressor(n_components=C, attractor=att, objective=objective,
                             random_state=seed)
    return StableLPVRegressor(n_components=C, attractor=att, lyapunov=lyapunov,
                              warp=None, random_state=seed)


def run_task(task):
    """Fit one (shape, condition, C, protocol) and measure it; returns a CSV row."""
    shape, condition, C, protocol, subsample, seed = (
        task[k] for k in ("shape", "condition", "C", "protocol", "subsample", "seed"))
    method, known, objective, lyapunov = CONDITIONS[condition]
    lasa = load_shape(shape, subsample)
    train_ids, test_ids = PROTOCOLS[protocol]
    tr = np.isin(lasa.sequence_ids, list(train_ids))
    te = np.isin(lasa.sequence_ids, list(test_ids))
    row = dict(task, method=method, attractor_known=known, objective=objective or "",
               lyapunov=lyapunov or "identity", n_train=int(tr.sum()), n_test=int(te.sum()),
               error="")
    model = make_estimator(condition, C, lasa.attractor, seed)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            model.fit(lasa.data[tr], lasa.target[tr])
            fit_time = time.perf_counter() - t0
        row.update(
            fit_time=fit_time, n_warnings=len(caught),
            velocity_error=velocity_rmse(lasa.target[te], model.predict(lasa.data[te])),
            velocity_error_train=velocity_rmse(lasa.target[tr], model.predict(lasa.data[tr])),
            attractor_error=attractor_error(lasa.attractor, model.attractor_),
            attractor_x=float(model.attractor_[0]), attractor_y=float(model.attractor_[1]),
            n_iter=int(getattr(model, "n_iter_", -1)),
            fit_converged=bool(getattr(model, "converged_", False)),
            stability_margin=float(model.stability_margin_), eps=float(model.eps),
            certified=bool(model.stability_margin_ >= model.eps),
        )
        test_demos = demo_arrays(lasa, test_ids)
        row.update(rollout_metrics(model, test_demos))
        row.update(far_start_metrics(model, lasa.data[tr], test_demos))
    except Exception as exc:  # a failed fit is a result, not a crash
        row["error"] = f"{type(exc).__name__}: {exc}"[:300]
    return row


def execute(task):
    """What a worker runs: ``(task, row, package_fingerprint())``.

    ``row`` is :func:`run_task`'s with ``task_time``, the wall time of the
    whole task in the worker (data, fit, predictions, rollouts; s).
    """
    t0 = time.perf_counter()
    row = run_task(task)
    row["task_time"] = time.perf_counter() - t0
    return task, row, package_fingerprint()


def fit_model(spec):
    """``(spec, model)``: the estimator of ``spec = (shape, condition, C, subsample, seed)``
    fitted on all 7 demos (warnings silenced), for the figures."""
    shape, condition, C, subsample, seed = spec
    lasa = load_shape(shape, subsample)
    model = make_estimator(condition, C, lasa.attractor, seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(lasa.data, lasa.target)
    return spec, model


def make_tasks(shapes, c_values, split_c_values, protocols, subsample, seed, mse_unknown_c,
               seds_c_values=None, conditions=None):
    """The grid: one task per protocol, shape, C and condition.

    ``protocol all7`` runs at ``c_values``, ``split`` at ``split_c_values``;
    ``SEDS-unknown-mse`` is added at ``mse_unknown_c``; with ``seds_c_values``
    the SEDS conditions of protocol all7 run only at those C; ``conditions``
    (default: all) keeps only those conditions.
    """
    tasks = []
    for protocol in protocols:
        cs = c_values if protocol == "all7" else split_c_values
        for shape in shapes:
            for C in cs:
                conds = list(MAIN_CONDITIONS)
                if C in mse_unknown_c:
                    conds.append("SEDS-unknown-mse")
                if protocol == "all7" and seds_c_values is not None \
                        and C not in seds_c_values:
                    conds = [c for c in conds if not c.startswith("SEDS")]
                for condition in conds:
                    if conditions is not None and condition not in conditions:
                        continue
                    tasks.append(dict(shape=shape, condition=condition, C=int(C),
                                      protocol=protocol, subsample=subsample, seed=seed))
    return tasks


def expected_cost(task):
    """A rough relative cost, used to start long fits first and for the ETA."""
    # SEDS is ~5-10x slower and grows ~C^1.5.
    w = 6.0 if task["condition"].startswith("SEDS") else 1.0
    return w * task["C"] ** 1.5
