"""Writing a fitted estimator as an exported policy: :func:`to_dict` (the schema is in
:mod:`lpv_estimators.export`)."""

from numbers import Integral, Real

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ..policy.schema import SCHEMA, SCHEMA_VERSION
from ..policy.sequence import DEFAULT_SWITCH_TOL, STALL_RATE

__all__ = ["to_dict"]


def _estimator_classes():
    from ..hmm.estimator import HMMLPVSequencer
    from ..lpv.estimator import StableLPVRegressor
    from ..pose.estimator import PoseLPVRegressor
    from ..pose.sequencer import PoseHMMSequencer
    from ..seds.estimator import SEDSRegressor

    return {"StableLPVRegressor": StableLPVRegressor, "SEDSRegressor": SEDSRegressor,
            "HMMLPVSequencer": HMMLPVSequencer, "PoseLPVRegressor": PoseLPVRegressor,
            "PoseHMMSequencer": PoseHMMSequencer}


def _jsonable(value):
    """Convert numpy values to JSON types (None for what cannot be stored)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, Integral):
        return int(value)
    if isinstance(value, Real):
        return float(value)
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        try:
            return np.asarray(value, dtype=float).tolist()
        except (TypeError, ValueError):
            return None
    return None  # e.g. a RandomState instance: irrelevant to a fitted policy


def to_dict(model):
    """Everything needed to evaluate a fitted policy, as a JSON-able dictionary.

    Parameters
    ----------
    model : StableLPVRegressor, SEDSRegressor, HMMLPVSequencer, PoseLPVRegressor or \
            PoseHMMSequencer
        A fitted estimator.

    Returns
    -------
    dict
        The policy in the schema of version :data:`SCHEMA_VERSION` (see the
        module docstring and the "Policy export" page of the docs): plain
        lists, floats, ints, strings and booleans.

    See Also
    --------
    from_dict : Rebuild the fitted estimator.
    save_json : Write the dictionary to a file.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.export import from_dict, to_dict
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(200, 2))
    >>> y = -X + 0.01 * rng.standard_normal((200, 2))
    >>> model = StableLPVRegressor(n_components=2, random_state=0).fit(X, y)
    >>> d = to_dict(model)
    >>> d["schema_version"], d["estimator"], np.shape(d["policy"]["A"])
    (3, 'StableLPVRegressor', (2, 2, 2))
    >>> bool(np.array_equal(from_dict(d).predict(X), model.predict(X)))
    True
    """
    classes = _estimator_classes()
    name = type(model).__name__
    if name not in classes or not isinstance(model, classes[name]):
        raise TypeError(
            f"to_dict exports {sorted(classes)}, got {type(model).__name__}."
        )
    check_is_fitted(model)
    if name == "PoseLPVRegressor":
        return _pose_to_dict(model)
    if name == "PoseHMMSequencer":
        return _pose_sequence_to_dict(model)
    d = {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "estimator": name,
        "package_version": _package_version(),
        "n_state": int(model.n_state_),
        "n_features_in": int(model.n_features_in_),
        "scheduling": model.policy_.scheduling,
        "output_1d": bool(model.policy_.output_1d),
        "hyperparameters": {k: _jsonable(v) for k, v in model.get_params(deep=False).items()},
        "fit_info": {
            "stability_margin": float(model.stability_margin_),
            "lower_bound": float(model.lower_bound_),
            "n_iter": int(model.n_iter_),
            "converged": bool(model.converged_),
        },
    }
    if hasattr(model, "feature_names_in_"):
        d["feature_names_in"] = [str(f) for f in model.feature_names_in_]
    if name == "SEDSRegressor":
        d["fit_info"]["max_repair"] = float(model.max_repair_)
        d["fit_info"]["objective_value"] = float(model.objective_value_)
    d["policy"] = model.policy_.to_dict()
    if name == "HMMLPVSequencer":
        d["simulation"] = {
            "eps_corr": float(model.eps_corr),
            "min_rate": STALL_RATE * float(model.eps_corr),
            "switch_tol": DEFAULT_SWITCH_TOL,
        }
    return d


def _pose_to_dict(model):
    """:func:`to_dict` of a ``PoseLPVRegressor``: the goal orientation and two blocks."""
    d = _pose_header(model, "PoseLPVRegressor")
    d["fit_info"] = {"stability_margin": float(model.stability_margin_),
                     "n_iter": int(model.n_iter_), "converged": bool(model.converged_)}
    d["policy"] = {"goal_quaternion": model.policy_.goal_quaternion.tolist(),
                   "position": model.policy_.position.to_dict(),
                   "orientation": model.policy_.orientation.to_dict()}
    return d


def _pose_sequence_to_dict(model):
    """:func:`to_dict` of a ``PoseHMMSequencer``: the position sequence, then per subtask
    its goal orientation, orientation block and termination precision on orientation."""
    from ..pose.sequencer import HAND_OVER_TOL

    policy = model.policy_
    position = policy.position.to_dict()
    d = _pose_header(model, "PoseHMMSequencer")
    d["fit_info"] = {"stability_margin": float(model.stability_margin_),
                     "n_iter": int(model.n_iter_), "converged": bool(model.converged_)}
    d["policy"] = {
        "topology": position["topology"], "startprob": position["startprob"],
        "transmat": position["transmat"],
        "termination_means": position["termination_means"],
        "termination_covariances": position["termination_covariances"],
        "positions": position["subtasks"],
        "goal_quaternions": policy.goal_quaternions.tolist(),
        "orientations": [p.orientation.to_dict() for p in policy.subtasks],
        "orientation_termination_precisions": policy.orientation_precisions.tolist(),
    }
    d["simulation"] = {"eps_corr": float(model.eps_corr),
                       "min_rate": STALL_RATE * float(model.eps_corr),
                       "switch_tol": HAND_OVER_TOL}
    return d


def _pose_header(model, name):
    """The top-level keys of a pose policy (a pose is 7 numbers, a twist 6)."""
    d = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "estimator": name,
         "package_version": _package_version(), "n_state": 7, "n_features_in": 7,
         # the fitted scheduling (a later set_params does not change it)
         "scheduling": model.policy_.scheduling, "output_1d": False,
         "hyperparameters": {k: _jsonable(v) for k, v in model.get_params(deep=False).items()}}
    if hasattr(model, "feature_names_in_"):
        d["feature_names_in"] = [str(f) for f in model.feature_names_in_]
    return d


def _package_version():
    from .. import __version__

    return __version__
