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
``lpv_estimators/_policy_eval.py``).

Schema, version 2 (all arrays are nested lists of floats, data units)::

    {
      "schema": "lpv-estimators/policy",
      "schema_version": 2,
      "estimator": "StableLPVRegressor" | "SEDSRegressor" | "HMMLPVSequencer",
      "package_version": "0.1.0",
      "n_state": n,                # state dimension (first n columns of X)
      "n_features_in": p,          # columns of X
      "scheduling": "state" | "extra_columns" | "all_columns",   # what alpha is
      "output_1d": false,          # fitted on a 1-D y (predict returns 1-D)
      "hyperparameters": {...},    # get_params(), JSON-able (rebuilds the estimator)
      "fit_info": {"stability_margin": ..., "lower_bound": ..., "n_iter": ...,
                   "converged": ...},
      "policy": <mixture block> | <sequence block>,
      "simulation": {...}          # sequence policies only, see below
    }

    mixture block (one stable LPV system, eq. 6; C components, m = dim alpha):
      "attractor": (n,)            xi*
      "A": (C, n, n)               A_c, with A_c^T P + P A_c >= eps P
      "lyapunov_matrix": (n, n)    P: symmetric positive definite; certifies
                                   V(x) = (x - x*)^T P (x - x*) (the identity
                                   for lyapunov="identity" and SEDS)
      "weights": (C,)              pi_c
      "means": (C, m)              mu_c of alpha
      "covariances": (C, m, m)     Sigma_c of alpha
      "noise_covariances": (C, n, n)        Sigma_c,xi_dot (likelihood only)
      "inverse_covariances": (C, n, n)      StableLPVRegressor / subtasks only
      "joint_means": (C, 2n), "joint_covariances": (C, 2n, 2n)   SEDSRegressor only

    sequence block (HMM-LPV, S subtasks):
      "topology": "left-to-right" | "periodic"
      "subtasks": [<mixture block>] * S     (quasi-LPV: alpha = xi; subtask s
                                            carries its own P_s)
      "termination_means": (S, n)           mu_b,s (= the attractors, eq. 21)
      "termination_covariances": (S, n, n)  Sigma_b,s of eq. 14
      "startprob": (S,)                     initial subtask probabilities
      "transmat": (S, S)                    transition after termination (a_jk)

    simulation (the defaults of HMMLPVSequencer.simulate, eq. 17-19):
      "eps_corr": gain of the stabilizing input (1 / time)
      "min_rate": stall guard of the stabilizing input, active when
                  |xi_dot|_P < min_rate |l|_P (1 / time; |u|_P = sqrt(u^T P u)
                  with the current subtask's P)
      "switch_tol": the next subtask takes over at filter weight >= 1 - switch_tol

The velocity of a mixture block at a state ``x`` with scheduling vector
``alpha`` is ``-sum_c h_c(alpha) A_c (x - x*)``, ``h_c(alpha) = pi_c
N(alpha | mu_c, Sigma_c) / sum_j pi_j N(alpha | mu_j, Sigma_j)``; ``P`` does
not enter it. ``P`` enters the certificate (checked again on load: a policy
whose ``A`` violate ``A_c^T P + P A_c >= eps P``, with ``eps`` the
hyperparameter, is rejected, never repaired) and the stabilizing input of a
sequence policy (eq. 19, see :class:`SequenceController`).

Changes from version 1: every mixture block (a single policy and each
subtask of a sequence) has ``"lyapunov_matrix"``, and the constraint on
``"A"`` is ``A_c^T P + P A_c >= eps P`` instead of ``A_c + A_c^T >= eps I``.
A version-1 file has no ``"lyapunov_matrix"``; it is read with ``P = I``,
which is exactly its version-1 meaning. A reader must reject a
``schema_version`` it does not know (this one reads 1 and 2); additions that
keep the meaning of every existing field do not change the version.
"""

import json
from numbers import Integral, Real
from pathlib import Path

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._hmm import DEFAULT_SWITCH_TOL, STALL_RATE
from ._lyapunov import LyapunovConstraint
from ._policy import MixturePolicy, SequencePolicy
from ._policy_eval import SequenceController, mixture_velocity, scheduling_vector

__all__ = [
    "READABLE_VERSIONS",
    "SCHEMA_VERSION",
    "SequenceController",
    "from_dict",
    "load_json",
    "policy_velocity",
    "save_json",
    "to_dict",
]

SCHEMA = "lpv-estimators/policy"
SCHEMA_VERSION = 2
#: Versions this reader accepts (version 1: no ``lyapunov_matrix``, P = I).
READABLE_VERSIONS = (1, 2)


def _estimator_classes():
    from ._hmm import HMMLPVSequencer
    from ._lpv import StableLPVRegressor
    from ._seds import SEDSRegressor

    return {"StableLPVRegressor": StableLPVRegressor, "SEDSRegressor": SEDSRegressor,
            "HMMLPVSequencer": HMMLPVSequencer}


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
    model : StableLPVRegressor, SEDSRegressor or HMMLPVSequencer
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
    (2, 'StableLPVRegressor', (2, 2, 2))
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


def _package_version():
    from . import __version__

    return __version__


def _check_schema(d):
    if not isinstance(d, dict) or d.get("schema") != SCHEMA:
        raise ValueError(f"Not an exported policy: expected 'schema': {SCHEMA!r}.")
    version = d.get("schema_version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ValueError(
            f"Unsupported schema_version {version!r}; this reader knows versions "
            f"{', '.join(map(str, READABLE_VERSIONS))}."
        )
    if d.get("estimator") not in _estimator_classes():
        raise ValueError(f"Unknown estimator {d.get('estimator')!r}.")


def _array(x):
    return np.array(x, dtype=np.float64)


def _field_array(value, field):
    """A float array from a schema field, or a ValueError naming the field."""
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a (nested) list of numbers.") from None


def _checked_lyapunov_matrix(block, n, where, version):
    """The block's P, validated: finite, (n, n), symmetric and positive definite.

    A version-1 block has no ``lyapunov_matrix``: its certificate is the
    identity form, so P = I.
    """
    field = f"{where}['lyapunov_matrix']"
    if "lyapunov_matrix" not in block:
        if version == 1:
            return np.eye(n)
        raise ValueError(f"{field} is missing; it is required in schema version {version}.")
    P = _field_array(block["lyapunov_matrix"], field)
    if P.shape != (n, n):
        raise ValueError(f"{field} must have shape ({n}, {n}), got {P.shape}.")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{field} must be finite.")
    if np.max(np.abs(P - P.T)) > 1e-9 * np.max(np.abs(P)):
        raise ValueError(f"{field} must be symmetric (to 1e-9 relative).")
    try:
        np.linalg.cholesky(0.5 * (P + P.T))
        definite = np.linalg.eigvalsh(0.5 * (P + P.T))[0] > 0
    except np.linalg.LinAlgError:
        definite = False
    if not definite:
        raise ValueError(f"{field} must be positive definite.")
    return P


def _checked_margin(block, P, n, eps, where, version):
    """Re-verify ``A_c^T P + P A_c >= eps P`` for the block's A (no repair).

    Returns the block's ``A`` and its margin ``min_c lambda_min`` (>= eps).
    """
    field = f"{where}['A']"
    A = _field_array(block["A"], field)
    if A.ndim != 3 or A.shape[1:] != (n, n) or A.shape[0] == 0:
        raise ValueError(f"{field} must have shape (C, {n}, {n}), got {A.shape}.")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{field} must be finite.")
    margin = float(LyapunovConstraint(P).margin(A).min())
    if not margin >= eps:
        form = ("A_c + A_c^T >= eps I (schema version 1: P = I)"
                if version == 1 and "lyapunov_matrix" not in block
                else f"A_c^T P + P A_c >= eps P with P = {where}['lyapunov_matrix']")
        raise ValueError(
            f"{field} violates the stability certificate {form}: margin {margin:.6g} "
            f"< eps = {eps:.6g}. Exported policies are verified, not repaired, on load."
        )
    return A, margin


def from_dict(d):
    """Rebuild a fitted estimator from :func:`to_dict`'s dictionary.

    The estimator is constructed with the stored hyperparameters (a
    ``random_state`` that was a ``RandomState`` instance is stored as None)
    and given the stored fitted parameters, so ``predict``,
    ``predict_proba``, ``score`` and ``simulate`` give the same numbers as
    the original model. It can be refitted like any estimator.

    Parameters
    ----------
    d : dict
        A policy in the schema of version :data:`SCHEMA_VERSION` (or of
        version 1, read with ``P = I``).

    Returns
    -------
    StableLPVRegressor, SEDSRegressor or HMMLPVSequencer
        A fitted estimator.

    Raises
    ------
    ValueError
        If ``d`` is not an exported policy, its ``schema_version`` is
        unknown, a ``lyapunov_matrix`` is not a finite, symmetric, positive
        definite ``(n_state, n_state)`` matrix, or the ``A`` matrices violate
        the certificate ``A_c^T P + P A_c >= eps P`` (the loader verifies it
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
    _check_schema(d)
    cls = _estimator_classes()[d["estimator"]]
    params = dict(d["hyperparameters"])
    if params.get("attractor") is not None:
        params["attractor"] = _array(params["attractor"])
    eps = cls(**params).eps
    info = d["fit_info"]
    fit_info = dict(lower_bound=float(info["lower_bound"]), n_iter=int(info["n_iter"]),
                    converged=bool(info["converged"]))
    p = d["policy"]
    n, version = int(d["n_state"]), d["schema_version"]
    scheduling, output_1d = d["scheduling"], bool(d["output_1d"])
    if d["estimator"] == "HMMLPVSequencer":
        blocks = []
        # every subtask's certificate A_{s,c}^T P_s + P_s A_{s,c} >= eps P_s is
        # verified before anything is built (no repair on load)
        for s, b in enumerate(p["subtasks"]):
            where = f"policy['subtasks'][{s}]"
            P = _checked_lyapunov_matrix(b, n, where, version)
            _checked_margin(b, P, n, eps, where, version)
            blocks.append(dict(b, lyapunov_matrix=P))
        policy = SequencePolicy.from_dict(dict(p, subtasks=blocks), scheduling=scheduling,
                                          output_1d=output_1d)
        if "transmat" in p and not np.array_equal(_array(p["transmat"]), policy.transmat):
            raise ValueError(
                f"policy['transmat'] does not match the {policy.topology!r} topology.")
    else:
        P = _checked_lyapunov_matrix(p, n, "policy", version)
        _checked_margin(p, P, n, eps, "policy", version)
        policy = MixturePolicy.from_dict(dict(p, lyapunov_matrix=P), scheduling=scheduling,
                                         output_1d=output_1d)
        if d["estimator"] == "SEDSRegressor":
            fit_info.update(max_repair=float(info.get("max_repair", 0.0)),
                            objective_value=float(info.get("objective_value", np.nan)))
    model = cls.from_policy(policy, params=params, n_features_in=int(d["n_features_in"]),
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
    d = model if isinstance(model, dict) else to_dict(model)
    _check_schema(d)
    path = Path(path)
    with path.open("w", encoding="utf-8") as f:
        json.dump(d, f, indent=indent, allow_nan=False)
    return path


def load_json(path, *, as_dict=False):
    """Read a policy written by :func:`save_json`.

    Parameters
    ----------
    path : str or path-like
    as_dict : bool, default=False
        Return the dictionary instead of a fitted estimator.

    Returns
    -------
    estimator or dict
        The fitted estimator rebuilt by :func:`from_dict`, or the dictionary.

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
    with Path(path).open("r", encoding="utf-8") as f:
        d = json.load(f)
    _check_schema(d)
    return d if as_dict else from_dict(d)


def policy_velocity(d, X):
    """Velocities of an exported mixture policy, with numpy only (eq. 6).

    The reference evaluator of the schema for ``"StableLPVRegressor"`` and
    ``"SEDSRegressor"`` policies; it uses nothing but the dictionary and
    reproduces ``predict`` to rounding error. For an ``"HMMLPVSequencer"``
    policy use :class:`SequenceController`.

    Parameters
    ----------
    d : dict
        An exported mixture policy.
    X : array-like of shape (n_samples, n_features) or (n_features,)
        Feature rows laid out as in fitting (state first, then scheduling
        parameters).

    Returns
    -------
    ndarray of shape (n_samples, n_state) or (n_state,)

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
    _check_schema(d)
    if d["estimator"] == "HMMLPVSequencer":
        raise ValueError("policy_velocity evaluates mixture policies; for an "
                         "HMMLPVSequencer use SequenceController.")
    X = np.asarray(X, dtype=float)
    rows = np.atleast_2d(X)
    n = d["n_state"]
    out = np.array([mixture_velocity(d["policy"], r[:n], scheduling_vector(d, r))
                    for r in rows])
    return out[0] if X.ndim == 1 else out
