"""Reading an exported policy (untrusted input) back into a fitted estimator.

:func:`from_dict` validates completely (the numpy-only structural checks of
:func:`~lpv_estimators.policy.schema.check_policy`, then the hyperparameters
against the estimator's constraints, every certificate and the consistency of
the arrays with the hyperparameters) before anything is built;
:func:`policy_velocity` evaluates a validated mixture or pose policy.
"""

import numpy as np
from sklearn.utils._param_validation import InvalidParameterError, validate_parameter_constraints

from ..policy.evaluator import mixture_velocity, pose_twist, scheduling_vector
from ..policy.fitted import MixturePolicy, SequencePolicy, scheduling_mode
from ..policy.schema import (
    EQ_TOL, check_block_certificate, check_policy, check_schema, float_array,
)
from ..policy.warped import WarpedPolicy
from .writer import _estimator_classes

__all__ = ["from_dict", "policy_velocity"]


def _checked_hyperparameters(raw, cls, version):
    """The stored hyperparameters, validated with the estimator's own constraints.

    Every parameter of ``cls`` is required and no other key is allowed; each
    value must satisfy ``cls._parameter_constraints`` (what ``fit`` would
    check) and a bool is accepted only where the constraint is boolean. A
    version-1 file predates ``lyapunov``: it is read as ``"identity"``, its
    version-1 meaning (``P = I``).
    """
    if not isinstance(raw, dict):
        raise ValueError("hyperparameters must be a JSON object (a dict).")
    names = list(cls().get_params(deep=False))
    unknown = [k for k in raw if k not in names]
    if unknown:
        shown = ", ".join(repr(k) for k in unknown[:5]) + (", ..." if len(unknown) > 5 else "")
        raise ValueError(f"hyperparameters has unknown key(s) {shown}: {cls.__name__} has no "
                         "such parameter.")
    params = dict(raw)
    if version == 1 and "lyapunov" in names and "lyapunov" not in params:
        params["lyapunov"] = "identity"
    if version < 3 and "warp" in names and "warp" not in params:
        params["warp"] = None  # predates the warp
    if "dynamics_prior" in names and "dynamics_prior" not in params:
        params["dynamics_prior"] = 0.0  # predates the systems' prior: fitted without it
    constraints = cls._parameter_constraints
    for key in names:
        field = f"hyperparameters[{key!r}]"
        if key not in params:
            raise ValueError(f"{field} is missing (a required key).")
        value, allowed = params[key], constraints.get(key)
        if allowed is None:
            continue
        if isinstance(value, (bool, np.bool_)) and not any(
                isinstance(c, str) and c in ("boolean", "verbose") for c in allowed):
            raise ValueError(f"{field} must not be a bool, got {value!r}.")
        try:
            validate_parameter_constraints({key: allowed}, {key: value},
                                           caller_name=cls.__name__)
        except InvalidParameterError as e:
            raise ValueError(f"{field}: {e}") from None
    return params


def _fixed_attractor(value, n):
    """A fixed ``attractor`` hyperparameter: finite, of length ``n`` (fit's squeeze rule)."""
    field = "hyperparameters['attractor']"
    for shape in ((n,), (1, n), (n, 1)):
        try:
            return float_array(value, shape, field).reshape(n)
        except ValueError as e:
            if "finite" in str(e):
                raise
    raise ValueError(f"{field} must be null or a list of n_state = {n} finite numbers.")


def _check_consistency(cls, params, checked):
    """The policy's arrays agree with the hyperparameters that produced them."""
    name = cls.__name__
    if name == "PoseLPVRegressor":
        return _check_pose_consistency(params, checked)
    if name == "PoseHMMSequencer":
        return _check_pose_sequence_consistency(params, checked)
    n, p, mode = checked["n_state"], checked["n_features_in"], checked["scheduling"]
    if name == "StableLPVRegressor":
        expected = scheduling_mode(params["scheduling"], p, n)
        if mode != expected:
            raise ValueError(
                f"scheduling {mode!r} does not match hyperparameters['scheduling'] = "
                f"{params['scheduling']!r} with n_features_in = {p}, n_state = {n} "
                f"(expected {expected!r}).")
    warped = "warp" in checked["blocks"][0]
    if name == "StableLPVRegressor" and warped != (params.get("warp") is not None):
        raise ValueError("policy['warp'] must be present exactly when hyperparameters['warp'] "
                         f"is set (it is {params.get('warp')!r}).")
    if params.get("attractor") is not None and not _is_fixed_attractor(
            checked["blocks"][0], _fixed_attractor(params["attractor"], n)):
        raise ValueError("policy['attractor'] must equal the fixed "
                         f"hyperparameters['attractor'] (to {EQ_TOL:g} relative).")
    _check_components(checked["blocks"], params)
    if name == "HMMLPVSequencer":
        _check_sequence_consistency(params, checked, "subtasks")


def _check_sequence_consistency(params, checked, key):
    """A sequence's ``S``, topology and ``eps_corr`` are its hyperparameters'."""
    S = len(checked["blocks"])
    if S != params["n_subtasks"]:
        raise ValueError(f"policy[{key!r}] has {S} subtasks but "
                         f"hyperparameters['n_subtasks'] = {params['n_subtasks']}.")
    if checked["sequence"]["topology"] != params["topology"]:
        raise ValueError(f"policy['topology'] = {checked['sequence']['topology']!r} does "
                         f"not match hyperparameters['topology'] = {params['topology']!r}.")
    if checked["simulation"]["eps_corr"] != float(params["eps_corr"]):
        raise ValueError("simulation['eps_corr'] must equal hyperparameters['eps_corr'] "
                         f"= {params['eps_corr']!r}.")


def _check_pose_sequence_consistency(params, checked):
    """A pose sequence's arrays agree with its hyperparameters."""
    if checked["scheduling"] != params["scheduling"]:
        raise ValueError(f"scheduling {checked['scheduling']!r} does not match "
                         f"hyperparameters['scheduling'] = {params['scheduling']!r}.")
    _check_sequence_consistency(params, checked, "positions")
    _check_components(checked["blocks"] + checked["orientation_blocks"], params)


def _is_fixed_attractor(block, fixed):
    """A block's attractor is the fixed one (a warped block holds ``z* = Phi(x*)``)."""
    if "warp" in block:
        fixed = block["warp"].transform(fixed[None])[0]
    return bool(np.all(np.abs(block["attractor"] - fixed)
                       <= EQ_TOL * np.maximum(1.0, np.abs(fixed))))


def _check_components(blocks, params):
    """Every block has ``hyperparameters['n_components']`` components."""
    for block in blocks:
        C = block["weights"].shape[0]
        if C != params["n_components"]:
            raise ValueError(f"{block['where']} has {C} components but "
                             f"hyperparameters['n_components'] = {params['n_components']}.")


def _check_pose_consistency(params, checked):
    """A pose policy's arrays agree with its hyperparameters."""
    position, orientation = checked["blocks"]
    if checked["scheduling"] != params["scheduling"]:
        raise ValueError(f"scheduling {checked['scheduling']!r} does not match "
                         f"hyperparameters['scheduling'] = {params['scheduling']!r}.")
    if ("warp" in position) != (params.get("warp") is not None):
        raise ValueError("policy['position']['warp'] must be present exactly when "
                         f"hyperparameters['warp'] is set (it is {params.get('warp')!r}).")
    if params.get("attractor") is not None:
        fixed = _fixed_attractor(params["attractor"], 7)
        norm = float(np.linalg.norm(fixed[3:]))
        same = norm > 0 and abs(abs(float(fixed[3:] @ checked["goal_quaternion"])) / norm
                                - 1.0) <= EQ_TOL
        if not (_is_fixed_attractor(position, fixed[:3]) and same):
            raise ValueError("policy['position']['attractor'] and policy['goal_quaternion'] "
                             "must be the fixed hyperparameters['attractor'] (to "
                             f"{EQ_TOL:g} relative).")
    _check_components(checked["blocks"], params)


def _validated(d):
    """Validate an exported policy completely; returns ``(cls, params, checked)``.

    ``checked`` is :func:`~lpv_estimators.policy.schema.check_policy`'s result
    (every key, type, shape, sign and size, within the limits, before any
    conversion); on top of it: the hyperparameters against the estimator's
    ``_parameter_constraints``, the exact certificate of every block, and the
    consistency of the arrays with the hyperparameters.
    """
    check_schema(d)
    cls = _estimator_classes()[d["estimator"]]
    if "hyperparameters" not in d:
        raise ValueError("hyperparameters is missing (a required key).")
    params = _checked_hyperparameters(d["hyperparameters"], cls, d["schema_version"])
    checked = check_policy(d, certificate=False)
    eps = float(params["eps"])
    # every block's certificate A_c^T P + P A_c >= (eps / time_scale) P is
    # verified before anything is built (no repair on load)
    for block in checked["blocks"] + checked.get("orientation_blocks", []):
        check_block_certificate(block, checked["n_state"], eps)
    _check_consistency(cls, params, checked)
    return cls, params, checked


def from_dict(d):
    """Rebuild a fitted estimator from :func:`to_dict`'s dictionary.

    The estimator is constructed with the stored hyperparameters (a
    ``random_state`` that was a ``RandomState`` instance is stored as None)
    and given the stored fitted parameters, so ``predict``,
    ``predict_proba``, ``score`` and ``simulate`` give the same numbers as
    the original model. It can be refitted like any estimator.

    The dictionary is treated as untrusted input and validated completely
    before anything is built (see "Reading untrusted files" in the module
    docstring): every key, type, shape, sign and size, the hyperparameters
    against the estimator's own parameter constraints, and the stability
    certificate of every mixture block. Nothing is repaired or renormalised.

    Parameters
    ----------
    d : dict
        A policy in the schema of version :data:`SCHEMA_VERSION` (or of
        version 1, read with ``P = I``).

    Returns
    -------
    StableLPVRegressor, SEDSRegressor, HMMLPVSequencer, PoseLPVRegressor or \
            PoseHMMSequencer
        A fitted estimator.

    Raises
    ------
    ValueError
        Naming the field, if ``d`` is not an exported policy, its
        ``schema_version`` is unknown, a key is missing or unknown, a value
        has the wrong type, shape or sign, a size exceeds its limit, a
        hyperparameter violates the estimator's constraints, a covariance or
        a ``lyapunov_matrix`` is not symmetric positive definite, the weights
        are not a probability vector, the arrays disagree with the
        hyperparameters, or the ``A`` matrices violate the certificate
        ``A_c^T P + P A_c >= (eps / time_scale) P`` (the loader verifies it
        again and never repairs a policy; a version-1 policy, which has no
        ``lyapunov_matrix``, is verified with ``P = I``).

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import SEDSRegressor
    >>> from lpv_estimators.export import from_dict, to_dict
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(200, 2))
    >>> y = -X + 0.01 * rng.standard_normal((200, 2))
    >>> model = SEDSRegressor(n_components=1, attractor=[0.0, 0.0]).fit(X, y)
    >>> copy = from_dict(to_dict(model))
    >>> bool(np.array_equal(copy.A_, model.A_))
    True
    """
    cls, params, checked = _validated(d)
    if params.get("attractor") is not None:
        params["attractor"] = np.array(params["attractor"], dtype=np.float64)
    info = d["fit_info"]
    if cls.__name__ in ("PoseLPVRegressor", "PoseHMMSequencer"):
        build = (_pose_from_checked if cls.__name__ == "PoseLPVRegressor"
                 else _pose_sequence_from_checked)
        model = build(cls, params, checked, info)
        if "feature_names_in" in d:
            model.feature_names_in_ = np.asarray(d["feature_names_in"], dtype=object)
        return model
    fit_info = dict(lower_bound=float(info["lower_bound"]), n_iter=int(info["n_iter"]),
                    converged=bool(info["converged"]))
    scheduling, output_1d = checked["scheduling"], bool(d["output_1d"])
    blocks = checked["blocks"]  # (from_dict reads the arrays; "where" is left alone)
    if checked["sequence"] is not None:
        seq = checked["sequence"]
        policy = SequencePolicy.from_dict(
            dict(topology=seq["topology"], subtasks=blocks,
                 termination_means=seq["termination_means"],
                 termination_covariances=seq["termination_covariances"],
                 startprob=seq["startprob"]),
            scheduling=scheduling, output_1d=output_1d)
    else:
        kind = WarpedPolicy if "warp" in blocks[0] else MixturePolicy
        policy = kind.from_dict(blocks[0], scheduling=scheduling, output_1d=output_1d)
        if cls.__name__ == "SEDSRegressor":
            fit_info.update(max_repair=float(info["max_repair"]),
                            objective_value=float(info["objective_value"]))
    model = cls.from_policy(policy, params=params, n_features_in=checked["n_features_in"],
                            **fit_info)
    if "feature_names_in" in d:
        model.feature_names_in_ = np.asarray(d["feature_names_in"], dtype=object)
    return model


def _pose_from_checked(cls, params, checked, info):
    """The fitted ``PoseLPVRegressor`` of a validated pose policy."""
    from ..lpv.estimator import StableLPVRegressor
    from ..policy.pose import PosePolicy
    from ..pose.orientation import orientation_params, position_params

    position_block, orientation_block = checked["blocks"]
    kind = WarpedPolicy if "warp" in position_block else MixturePolicy
    mode = checked["scheduling"]
    position = StableLPVRegressor.from_policy(
        kind.from_dict(position_block, scheduling="state"), params=position_params(params))
    orientation = StableLPVRegressor.from_policy(
        MixturePolicy.from_dict(orientation_block, scheduling="extra_columns"
                                if mode == "position" else "all_columns"),
        params=orientation_params(params, params["max_iter"]), n_features_in=6)
    policy = PosePolicy(position.policy_, orientation.policy_, checked["goal_quaternion"],
                        mode, normalize=False)
    return cls(**params)._publish_pose(policy, position, orientation,
                                       n_iter=int(info["n_iter"]),
                                       converged=bool(info["converged"]))


def _pose_sequence_from_checked(cls, params, checked, info):
    """The fitted ``PoseHMMSequencer`` of a validated pose sequence policy."""
    from ..hmm.estimator import HMMLPVSequencer
    from ..lpv.estimator import StableLPVRegressor
    from ..policy.pose_controller import pose_sequence_policy
    from ..pose.orientation import orientation_params

    policy = pose_sequence_policy(checked)
    n_iter, converged = int(info["n_iter"]), bool(info["converged"])
    position = HMMLPVSequencer.from_policy(
        policy.position, params={k: params[k] for k in HMMLPVSequencer().get_params()
                                 if k in params}, n_iter=n_iter, converged=converged)
    orientation = orientation_params(params, 2 * params["max_iter"])
    models = [StableLPVRegressor.from_policy(sub.orientation, params=orientation,
                                             n_features_in=6, n_iter=n_iter,
                                             converged=converged)
              for sub in policy.subtasks]
    model = cls(**params)._publish_sequence(policy, position, models)
    model.converged_ = converged  # as fitted (the parts' own flags are not stored)
    return model


def policy_velocity(d, X):
    """Velocities of an exported mixture policy, with numpy only (eq. 6).

    The reference evaluator of the schema for ``"StableLPVRegressor"`` and
    ``"SEDSRegressor"`` policies; it uses nothing but the dictionary and
    reproduces ``predict`` to rounding error. For an ``"HMMLPVSequencer"``
    policy use :class:`SequenceController`.

    Parameters
    ----------
    d : dict
        An exported mixture policy. It is validated as by :func:`from_dict`
        on every call (about half a millisecond for a small policy); a
        control loop that calls this per step pays that each time.
    X : array-like of shape (n_samples, n_features_in) or (n_features_in,)
        Feature rows laid out as in fitting (state first, then scheduling
        parameters); a 1-D ``X`` is one row.

    Returns
    -------
    ndarray of shape (n_samples, n_state) or (n_state,)

    Raises
    ------
    ValueError
        If ``d`` is not a valid mixture policy (see :func:`from_dict`), or
        ``X`` does not have ``n_features_in`` columns or is not finite.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.export import policy_velocity, to_dict
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(200, 2))
    >>> model = StableLPVRegressor(n_components=2, random_state=0).fit(X, -X)
    >>> d = to_dict(model)
    >>> bool(np.allclose(policy_velocity(d, X), model.predict(X), rtol=1e-10, atol=1e-12))
    True
    """
    check_schema(d)
    if d["estimator"] in ("HMMLPVSequencer", "PoseHMMSequencer"):
        controller = ("SequenceController" if d["estimator"] == "HMMLPVSequencer"
                      else "PoseSequenceController")
        raise ValueError(f"policy_velocity evaluates mixture and pose policies; for a "
                         f"{d['estimator']} policy use {controller}.")
    _, _, checked = _validated(d)
    if d["estimator"] == "PoseLPVRegressor":
        return pose_twist(d, X)
    n, p = checked["n_state"], checked["n_features_in"]
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("X must be an array of numbers.") from None
    if X.ndim not in (1, 2) or X.shape[-1] != p:
        raise ValueError(f"X must have shape (n_samples, {p}) or ({p},): the policy has "
                         f"n_features_in = {p} features, got X of shape {X.shape}.")
    if not np.all(np.isfinite(X)):
        raise ValueError("X contains NaN or infinity.")
    alpha = None if checked["scheduling"] == "state" else scheduling_vector(d, X)
    return mixture_velocity(checked["blocks"][0], X[..., :n], alpha)
