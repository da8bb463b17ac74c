"""Export fitted policies to plain dictionaries and JSON files, and back.

A controller outside Python (C++, ROS, a micro-controller) needs only the
numbers that evaluate the learned velocity field: the attractor(s), the
``A`` matrices, the Gaussian mixture of the scheduling parameters and, for
a task sequence, the termination and transition parameters. :func:`to_dict`
writes them as nested lists in a documented, versioned schema;
:func:`from_dict` rebuilds a fitted estimator whose predictions are
identical to the original's (floats survive JSON exactly); :func:`save_json`
and :func:`load_json` do the same through a file. :func:`policy_velocity`
and :class:`SequenceController` evaluate an exported dictionary with numpy
only (the reference implementation of the schema, in
``lpv_estimators/policy/evaluator.py``).

Schema, version 3 (all arrays are nested lists of floats, data units)::

    {
      "schema": "lpv-estimators/policy",
      "schema_version": 3,
      "estimator": "StableLPVRegressor" | "SEDSRegressor" | "HMMLPVSequencer"
                   | "PoseLPVRegressor",
      "package_version": "<the writer's lpv_estimators.__version__>",
      "n_state": n,                # state dimension (first n columns of X)
      "n_features_in": p,          # columns of X
      "scheduling": "state" | "extra_columns" | "all_columns",   # what alpha is
      "output_1d": false,          # fitted on a 1-D y (predict returns 1-D)
      "hyperparameters": {...},    # get_params(), JSON-able (rebuilds the estimator)
      "fit_info": {"stability_margin": ..., "lower_bound": ..., "n_iter": ...,
                   "converged": ...},
      "policy": <mixture block> | <sequence block> | <pose block>,
      "simulation": {...}          # sequence policies only, see below
    }

    mixture block (one stable LPV system, eq. 6; C components, m = dim alpha):
      "attractor": (n,)            xi*
      "A": (C, n, n)               A_c, with A_c^T P + P A_c >= (eps / time_scale) P
      "lyapunov_matrix": (n, n)    P: symmetric positive definite; certifies
                                   V(x) = (x - x*)^T P (x - x*) (the identity
                                   for lyapunov="identity" and SEDS)
      "time_scale": float > 0      optional, default 1: the fit's unit of time
                                   (position scale / velocity scale) in which
                                   eps is dimensionless
      "weights": (C,)              pi_c
      "means": (C, m)              mu_c of alpha
      "covariances": (C, m, m)     Sigma_c of alpha
      "noise_covariances": (C, n, n)        Sigma_c,xi_dot (likelihood only)
      "inverse_covariances": (C, n, n)      StableLPVRegressor / subtasks only
      "joint_means": (C, 2n), "joint_covariances": (C, 2n, 2n)   SEDSRegressor only
      "warp": {...}                StableLPVRegressor with warp set only (version 3):
                                   the block is then the latent system f in
                                   z = Phi(x) (attractor z*, means of the latent
                                   alpha) and the policy is
                                   x_dot = J_Phi(x)^{-1} f(Phi(x)), below

    sequence block (HMM-LPV, S subtasks):
      "topology": "left-to-right" | "periodic"
      "subtasks": [<mixture block>] * S     (quasi-LPV: alpha = xi; subtask s
                                            carries its own P_s)
      "termination_means": (S, n)           mu_b,s (= the attractors, eq. 21)
      "termination_covariances": (S, n, n)  Sigma_b,s of eq. 14
      "startprob": (S,)                     initial subtask probabilities
      "transmat": (S, S)                    transition after termination (a_jk)

    pose block (PoseLPVRegressor; n_state = n_features_in = 7, a pose [p, q];
    "scheduling": "position" | "pose", what the orientation system's alpha is;
    fit_info without "lower_bound"):
      "goal_quaternion": (4,)      q*, unit, scalar-last, w >= 0
      "position": <mixture block>  the position system (3-D, quasi-LPV, may carry a "warp")
      "orientation": <mixture block>   the system of u = Log(q*^-1 q) (3-D,
                                   attractor 0, alpha = p (m = 3) or [u, p] (m = 6));
                                   the twist is v = position(p),
                                   omega = R(q*) J_l(u) orientation(u, alpha)

    simulation (the defaults of HMMLPVSequencer.simulate, eq. 17-19):
      "eps_corr": gain of the stabilizing input (1 / time)
      "min_rate": stall guard of the stabilizing input, active when
                  |xi_dot|_P < min_rate |l|_P (1 / time; |u|_P = sqrt(u^T P u)
                  with the current subtask's P)
      "switch_tol": the next subtask takes over at filter weight >= 1 - switch_tol

    warp (Phi = psi_K o ... o psi_1, psi_j(y) = y + exp(-rho_j^2 |y - c_j|^2) v_j):
      "centers": (K, n)            c_j
      "widths": (K,)               rho_j > 0, with rho_j |v_j| < exp(1/2) / sqrt(2)
      "displacements": (K, n)      v_j

The velocity of a mixture block at a state ``x`` with scheduling vector
``alpha`` is ``-sum_c h_c(alpha) A_c (x - x*)``, ``h_c(alpha) = pi_c
N(alpha | mu_c, Sigma_c) / sum_j pi_j N(alpha | mu_j, Sigma_j)``; ``P`` does
not enter it. ``P`` enters the certificate (checked again on load: a policy
whose ``A`` violate ``A_c^T P + P A_c >= (eps / time_scale) P``, with ``eps``
the hyperparameter, is rejected, never repaired) and the stabilizing input of
a sequence policy (eq. 19, see :class:`SequenceController`).

Changes from version 2: a ``StableLPVRegressor`` block may carry a
``"warp"`` (see above) and the hyperparameters include ``warp``; a version-2
file is read with ``warp=None``, its meaning.

Changes from version 1: every mixture block (a single policy and each
subtask of a sequence) has ``"lyapunov_matrix"``, and the constraint on
``"A"`` is ``A_c^T P + P A_c >= eps P`` instead of ``A_c + A_c^T >= eps I``.
A version-1 file has no ``"lyapunov_matrix"``; it is read with ``P = I``,
which is exactly its version-1 meaning. A reader must reject a
``schema_version`` it does not know (this one reads those in
:data:`~lpv_estimators.policy.schema.READABLE_VERSIONS`); additions that
keep the meaning of every existing field do not change the version.

Reading untrusted files
-----------------------
A policy file is untrusted input: :func:`load_json` and :func:`from_dict`
(also :func:`policy_velocity`, :class:`SequenceController` and
``load_json(..., as_dict=True)``) validate it completely and raise
``ValueError`` naming the offending field (``policy['subtasks'][1]['A']``,
``hyperparameters['eps']``, ``fit_info['n_iter']``, ...) at the first
violation. Nothing is repaired, renormalised or defaulted.

* Keys: every key of the schema is required at every level (top level,
  ``hyperparameters``, ``fit_info``, the mixture or sequence block, each
  subtask, ``simulation``); unknown keys are rejected. Optional: the top-level
  ``feature_names_in`` and a block's ``time_scale`` (default 1). Every
  hyperparameter of the estimator is required (a version-1 file may lack
  ``lyapunov``, which it predates: it is read as ``"identity"``, P = I).
* Hyperparameters: each against the estimator's own
  ``_parameter_constraints`` (what ``fit`` checks); a bool only where the
  constraint is boolean. They must agree with the arrays: ``n_components``
  = ``C`` of every block, ``n_subtasks`` = ``S``, ``topology``,
  ``simulation['eps_corr']`` = ``eps_corr``, a fixed ``attractor`` equal to
  the policy's, ``scheduling`` giving the stored scheduling mode.
* Types: integers are integers, numbers are numbers (not bools or strings,
  also inside arrays), bools are bools, strings come from the allowed sets.
* Shapes: ``n = n_state``, ``C = len(weights)``, ``m`` from ``scheduling``
  and ``n_features_in`` (``"state"``: ``m = n = n_features_in``;
  ``"extra_columns"``: ``m = n_features_in - n > 0``; ``"all_columns"``:
  ``m = n_features_in``), ``S = len(subtasks)``; every array exactly as in
  the schema above (a nested list of the wrong depth names its field);
  ``n_features_in >= n_state``; ``feature_names_in``: ``n_features_in``
  strings; ``output_1d`` only for ``n_state == 1``.
* Values: finite; ``weights > 0`` and ``startprob >= 0``, each summing to 1
  to ``1e-9``; covariances, noise, inverse, joint and termination
  covariances and ``lyapunov_matrix`` symmetric (``1e-9`` relative) and
  positive definite (``lyapunov_matrix`` with a condition number at most
  ``1e12``); ``transmat`` equal to the topology's; ``termination_means``
  equal to the subtask attractors (eq. 21, ``1e-9`` relative);
  ``simulation``: ``eps_corr > 0``, ``min_rate >= 0``, ``0 < switch_tol < 1``;
  ``fit_info``: finite numbers, ``n_iter >= 0``, ``max_repair >= 0``
  (``stability_margin`` is informational: the loaded model's
  ``stability_margin_`` is recomputed from ``A`` and ``P``).
* Certificate: every block's ``A_c^T P + P A_c >= (eps / time_scale) P``
  exactly as the estimators compute it, with a margin above rounding
  (``1e-12`` of the largest eigenvalue of the whitened ``N + N^T``).
* Bounded work: :func:`load_json` rejects a file over ``max_bytes``
  (:data:`MAX_BYTES`, 64 MiB) before reading it, and reads at most
  ``max_bytes + 1`` bytes; it rejects non-UTF-8 text, ``NaN`` / ``Infinity``,
  repeated keys and nesting too deep for the parser (``ValueError``, not
  ``RecursionError``). Before any nested list is converted to an array the
  sizes are checked: ``n <= MAX_STATE`` (100), ``m <= MAX_ALPHA`` (100),
  ``n_features_in <= MAX_FEATURES`` (200), ``C <= MAX_COMPONENTS`` (1000) per
  block, ``S <= MAX_SUBTASKS`` (100), and at most ``MAX_NUMBERS``
  (4,000,000) numbers in all; nested lists are walked level by level against
  the expected shape, never recursively.

The structural part of these checks is numpy-only,
``lpv_estimators.policy.schema.check_policy`` (re-exported here as
:func:`check_policy`), so that the reference evaluator validates its input
without the package; :func:`from_dict` adds the checks that need it.
"""

import json
from numbers import Integral, Real
from pathlib import Path

import numpy as np
from sklearn.utils._param_validation import InvalidParameterError, validate_parameter_constraints
from sklearn.utils.validation import check_is_fitted

from ..policy.fitted import MixturePolicy, SequencePolicy, scheduling_mode
from ..policy.evaluator import (
    SequenceController, mixture_velocity, pose_twist, scheduling_vector,
)
from ..policy.schema import (
    EQ_TOL, MAX_ALPHA, MAX_COMPONENTS, MAX_FEATURES, MAX_NUMBERS, MAX_STATE, MAX_SUBTASKS,
    READABLE_VERSIONS, SCHEMA, SCHEMA_VERSION, check_block_certificate, check_policy,
    check_schema, float_array,
)
from ..policy.sequence import DEFAULT_SWITCH_TOL, STALL_RATE
from ..policy.warped import WarpedPolicy

__all__ = [
    "MAX_ALPHA",
    "MAX_BYTES",
    "MAX_COMPONENTS",
    "MAX_FEATURES",
    "MAX_NUMBERS",
    "MAX_STATE",
    "MAX_SUBTASKS",
    "READABLE_VERSIONS",
    "SCHEMA_VERSION",
    "SequenceController",
    "check_policy",
    "from_dict",
    "load_json",
    "policy_velocity",
    "save_json",
    "to_dict",
]

#: Default ``max_bytes`` of :func:`load_json`: larger files are rejected unread.
MAX_BYTES = 64 * 2**20


def _estimator_classes():
    from ..hmm.estimator import HMMLPVSequencer
    from ..lpv.estimator import StableLPVRegressor
    from ..pose.estimator import PoseLPVRegressor
    from ..seds.estimator import SEDSRegressor

    return {"StableLPVRegressor": StableLPVRegressor, "SEDSRegressor": SEDSRegressor,
            "HMMLPVSequencer": HMMLPVSequencer, "PoseLPVRegressor": PoseLPVRegressor}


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
    model : StableLPVRegressor, SEDSRegressor, HMMLPVSequencer or PoseLPVRegressor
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
    d = {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "estimator": "PoseLPVRegressor",
        "package_version": _package_version(),
        "n_state": 7,
        "n_features_in": 7,
        "scheduling": model.policy_.scheduling,
        "output_1d": False,
        "hyperparameters": {k: _jsonable(v) for k, v in model.get_params(deep=False).items()},
        "fit_info": {"stability_margin": float(model.stability_margin_),
                     "n_iter": int(model.n_iter_), "converged": bool(model.converged_)},
        "policy": {"goal_quaternion": model.policy_.goal_quaternion.tolist(),
                   "position": model.policy_.position.to_dict(),
                   "orientation": model.policy_.orientation.to_dict()},
    }
    if hasattr(model, "feature_names_in_"):
        d["feature_names_in"] = [str(f) for f in model.feature_names_in_]
    return d


def _pose_from_checked(cls, params, checked, info):
    """The fitted ``PoseLPVRegressor`` of a validated pose policy."""
    from ..lpv.estimator import StableLPVRegressor
    from ..policy.pose import PosePolicy

    position_block, orientation_block = (_policy_block(b) for b in checked["blocks"])
    kind = WarpedPolicy if "warp" in position_block else MixturePolicy
    mode = checked["scheduling"]
    common = {k: params[k] for k in ("n_components", "eps", "max_iter", "tol", "n_init",
                                     "solver", "random_state")}
    position = StableLPVRegressor.from_policy(
        kind.from_dict(position_block, scheduling="state"),
        params=dict(common, lyapunov=params["lyapunov"], warp=params["warp"]))
    orientation = StableLPVRegressor.from_policy(
        MixturePolicy.from_dict(orientation_block, scheduling="extra_columns"
                                if mode == "position" else "all_columns"),
        params=dict(common, attractor=np.zeros(3), lyapunov=params["orientation_lyapunov"],
                    scheduling="auto" if mode == "position" else "all"),
        n_features_in=6)
    policy = PosePolicy(position.policy_, orientation.policy_, checked["goal_quaternion"],
                        mode)
    return cls(**params)._publish_pose(policy, position, orientation,
                                       n_iter=int(info["n_iter"]),
                                       converged=bool(info["converged"]))


def _package_version():
    from .. import __version__

    return __version__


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
    if params.get("attractor") is not None:
        fixed = _fixed_attractor(params["attractor"], n)
        attractor = checked["blocks"][0]["attractor"]
        if warped:  # the block holds z* = Phi(x*)
            fixed = checked["blocks"][0]["warp"].transform(fixed[None])[0]
        if not np.all(np.abs(attractor - fixed) <= EQ_TOL * np.maximum(1.0, np.abs(fixed))):
            raise ValueError("policy['attractor'] must equal the fixed "
                             f"hyperparameters['attractor'] (to {EQ_TOL:g} relative).")
    for block in checked["blocks"]:
        C = block["weights"].shape[0]
        if C != params["n_components"]:
            raise ValueError(f"{block['where']} has {C} components but "
                             f"hyperparameters['n_components'] = {params['n_components']}.")
    if name == "HMMLPVSequencer":
        S = len(checked["blocks"])
        if S != params["n_subtasks"]:
            raise ValueError(f"policy['subtasks'] has {S} subtasks but "
                             f"hyperparameters['n_subtasks'] = {params['n_subtasks']}.")
        if checked["sequence"]["topology"] != params["topology"]:
            raise ValueError(f"policy['topology'] = {checked['sequence']['topology']!r} does "
                             f"not match hyperparameters['topology'] = {params['topology']!r}.")
        if checked["simulation"]["eps_corr"] != float(params["eps_corr"]):
            raise ValueError("simulation['eps_corr'] must equal hyperparameters['eps_corr'] "
                             f"= {params['eps_corr']!r}.")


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
        goal_position = fixed[:3]
        if "warp" in position:
            goal_position = position["warp"].transform(goal_position[None])[0]
        close = np.abs(position["attractor"] - goal_position) <= EQ_TOL * np.maximum(
            1.0, np.abs(goal_position))
        norm = float(np.linalg.norm(fixed[3:]))
        same = norm > 0 and abs(abs(float(fixed[3:] @ checked["goal_quaternion"])) / norm
                                - 1.0) <= EQ_TOL
        if not (np.all(close) and same):
            raise ValueError("policy['position']['attractor'] and policy['goal_quaternion'] "
                             "must be the fixed hyperparameters['attractor'] (to "
                             f"{EQ_TOL:g} relative).")
    for block in (position, orientation):
        C = block["weights"].shape[0]
        if C != params["n_components"]:
            raise ValueError(f"{block['where']} has {C} components but "
                             f"hyperparameters['n_components'] = {params['n_components']}.")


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
    for block in checked["blocks"]:
        check_block_certificate(block, checked["n_state"], eps)
    _check_consistency(cls, params, checked)
    return cls, params, checked


def _policy_block(block):
    """A validated block as the keyword arrays of ``MixturePolicy.from_dict``."""
    return {k: v for k, v in block.items() if k != "where"}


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
    StableLPVRegressor, SEDSRegressor, HMMLPVSequencer or PoseLPVRegressor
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
    if cls.__name__ == "PoseLPVRegressor":
        model = _pose_from_checked(cls, params, checked, info)
        if "feature_names_in" in d:
            model.feature_names_in_ = np.asarray(d["feature_names_in"], dtype=object)
        return model
    fit_info = dict(lower_bound=float(info["lower_bound"]), n_iter=int(info["n_iter"]),
                    converged=bool(info["converged"]))
    scheduling, output_1d = checked["scheduling"], bool(d["output_1d"])
    blocks = [_policy_block(b) for b in checked["blocks"]]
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


def save_json(model, path, *, indent=None):
    """Write a fitted policy (or an exported dictionary) to a JSON file.

    Parameters
    ----------
    model : estimator or dict
        A fitted estimator (exported with :func:`to_dict`) or a dictionary
        that :func:`to_dict` returned.
    path : str or path-like
    indent : int or None, default=None
        Passed to :func:`json.dump`; floats are written with 17 significant
        digits, so the file reproduces the model exactly.

    Returns
    -------
    pathlib.Path
        The path written.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.export import load_json, save_json
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(200, 2))
    >>> model = StableLPVRegressor(n_components=2, random_state=0).fit(X, -X)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = save_json(model, pathlib.Path(tmp) / "policy.json")
    ...     copy = load_json(path)
    >>> bool(np.array_equal(copy.predict(X), model.predict(X)))
    True
    """
    if isinstance(model, dict):
        _validated(model)           # never write a file that load_json would reject
        d = model
    else:
        d = to_dict(model)
    path = Path(path)
    with path.open("w", encoding="utf-8") as f:
        json.dump(d, f, indent=indent, allow_nan=False)
    return path


def _reject_constant(name):
    raise ValueError(f"The file contains {name}; a policy holds finite numbers only.")


def _unique_keys(pairs):
    d = {}
    for key, value in pairs:
        if key in d:
            raise ValueError(f"The file repeats the key {key!r} in one object; a policy "
                             "file must not (readers would disagree on its value).")
        d[key] = value
    return d


def load_json(path, *, as_dict=False, max_bytes=MAX_BYTES):
    """Read a policy written by :func:`save_json` (an untrusted input).

    The work is bounded before anything is parsed: a file larger than
    ``max_bytes`` is rejected unread (and at most ``max_bytes + 1`` bytes are
    ever read). The text must be UTF-8 JSON without ``NaN`` / ``Infinity``
    constants or repeated keys; a malformed, or too deeply nested, file
    raises ``ValueError`` (never ``RecursionError``). The dictionary is then
    validated completely, as :func:`from_dict` does, also with
    ``as_dict=True``.

    Parameters
    ----------
    path : str or path-like
    as_dict : bool, default=False
        Return the (validated) dictionary instead of a fitted estimator.
    max_bytes : int, default=MAX_BYTES
        Largest accepted file size in bytes (64 MiB by default).

    Returns
    -------
    estimator or dict
        The fitted estimator rebuilt by :func:`from_dict`, or the dictionary.

    Raises
    ------
    ValueError
        If the file is too large, not UTF-8, not JSON, too deeply nested, or
        not a valid policy (see :func:`from_dict`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.export import load_json, save_json
    >>> X = np.random.default_rng(0).uniform(-1, 1, size=(200, 2))
    >>> model = StableLPVRegressor(n_components=2, random_state=0).fit(X, -X)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = save_json(model, pathlib.Path(tmp) / "policy.json")
    ...     d = load_json(path, as_dict=True)
    >>> d["estimator"], len(d["policy"]["weights"])
    ('StableLPVRegressor', 2)
    """
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, Integral) or max_bytes < 1:
        raise ValueError(f"max_bytes must be a positive int, got {max_bytes!r}.")
    path = Path(path)
    size = path.stat().st_size
    if size > max_bytes:
        raise ValueError(f"{path} has {size} bytes, more than max_bytes={max_bytes}; it is "
                         "not read.")
    with path.open("rb") as f:
        data = f.read(max_bytes + 1)    # a file that grew, or a device, stops here
    if len(data) > max_bytes:
        raise ValueError(f"{path} has more than max_bytes={max_bytes} bytes; it is not read.")
    try:
        d = json.loads(data.decode("utf-8"), object_pairs_hook=_unique_keys,
                       parse_constant=_reject_constant)
    except UnicodeDecodeError as e:
        raise ValueError(f"{path} is not UTF-8 text: {e}") from None
    except RecursionError:
        raise ValueError(f"{path} is nested too deeply to be a policy.") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON: {e}") from None
    except ValueError as e:             # NaN / Infinity, repeated keys, huge integers
        raise ValueError(f"{path}: {e}") from None
    if as_dict:
        _validated(d)
        return d
    return from_dict(d)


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
    if d["estimator"] == "HMMLPVSequencer":
        raise ValueError("policy_velocity evaluates mixture policies; for an "
                         "HMMLPVSequencer use SequenceController.")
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
