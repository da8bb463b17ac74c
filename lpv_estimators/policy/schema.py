"""The policy schema: its constants, its size limits, and the validation of a policy.

The schema is written by :func:`lpv_estimators.export.to_dict` (``schema_version``
3, whose ``StableLPVRegressor`` block may carry a ``"warp"``; versions 2 and 1
are read too, their blocks without ``warp``, version 1's without
``lyapunov_matrix``: ``P = I``). A policy file is untrusted input:
:func:`check_policy` validates an exported dictionary before anything evaluates
it (every key, type, shape, sign and size, the sizes against the limits
``MAX_*`` *before* any nested list becomes an array, and the stability
certificate), raising ``ValueError`` that names the field; it never repairs
anything. The reference evaluator (:mod:`.evaluator`) calls it;
:func:`lpv_estimators.export.from_dict` calls it too and adds the checks that
need the package (the estimator's own hyperparameter constraints, the exact
certificate, consistency with the hyperparameters). ``docs/export.rst`` states
these rules; ``tests/test_docs.py`` holds its numbers to the constants here.
"""

import numpy as np

from .json_values import (
    _boolean, _check_keys, _choice, _integer, _length, _name, _probabilities, _real, _spd,
    float_array,
)
from .lyapunov import ROUNDING
from .schema_blocks import (
    MAX_WARP_STEPS, _block_arrays, _block_numbers, _check_block, _warp_steps,
    check_block_certificate, check_warp_certificate,
)
from .sequence import transition_matrix

__all__ = [
    "EQ_TOL", "MAX_ALPHA", "MAX_COMPONENTS", "MAX_FEATURES", "MAX_NUMBERS", "MAX_STATE",
    "MAX_SUBTASKS", "MAX_WARP_STEPS", "READABLE_VERSIONS", "ROUNDING", "SCHEMA",
    "SCHEMA_VERSION", "check_block_certificate", "check_policy", "check_schema",
    "check_warp_certificate", "float_array",
]

#: The ``"schema"`` of every exported policy.
SCHEMA = "lpv-estimators/policy"
#: The version :func:`lpv_estimators.export.to_dict` writes.
SCHEMA_VERSION = 3
#: Versions this reader accepts (version 1: no ``lyapunov_matrix``, P = I;
#: versions 1-2: no ``warp``).
READABLE_VERSIONS = (1, 2, 3)
_ESTIMATORS = ("StableLPVRegressor", "SEDSRegressor", "HMMLPVSequencer", "PoseLPVRegressor",
               "PoseHMMSequencer")
#: The estimators whose policies are on poses (7 numbers; twists of 6), schema version 3
POSE_ESTIMATORS = ("PoseLPVRegressor", "PoseHMMSequencer")
#: The estimators whose policies are task sequences (with a ``simulation`` block)
SEQUENCE_ESTIMATORS = ("HMMLPVSequencer", "PoseHMMSequencer")
_SCHEDULING = {"StableLPVRegressor": ("state", "extra_columns", "all_columns"),
               "SEDSRegressor": ("state",),
               "HMMLPVSequencer": ("state", "extra_columns"),
               # a pose policy's word is what its orientation system is scheduled on
               "PoseLPVRegressor": ("position", "pose"),
               "PoseHMMSequencer": ("position", "pose")}
_TOPOLOGIES = ("left-to-right", "periodic")

# ------------------------------------------------------------------ size limits
#: Largest state dimension ``n`` a policy may have.
MAX_STATE = 100
#: Largest scheduling dimension ``m`` (the dimension of ``alpha``).
MAX_ALPHA = 100
#: Largest ``n_features_in`` (state columns plus scheduling columns).
MAX_FEATURES = MAX_STATE + MAX_ALPHA
#: Largest number of components ``C`` of one mixture block.
MAX_COMPONENTS = 1000
#: Largest number of subtasks ``S`` of a sequence policy.
MAX_SUBTASKS = 100
#: Largest number of floats in all the arrays of a policy together, computed
#: from ``n``, ``m``, ``C`` and ``S`` before any array is converted.
MAX_NUMBERS = 4_000_000

EQ_TOL = 1e-9             # termination means vs attractors


def _fit_info_keys(estimator):
    if estimator in POSE_ESTIMATORS:
        return ["stability_margin", "n_iter", "converged"]
    keys = ["stability_margin", "lower_bound", "n_iter", "converged"]
    if estimator == "SEDSRegressor":
        keys += ["max_repair", "objective_value"]
    return keys


def check_policy(policy, *, certificate=True):
    """Validate an exported policy, an untrusted input, and return its arrays.

    Checks, in this order, raising ``ValueError`` naming the field at the
    first violation (nothing is repaired or renormalised):

    * the top level: ``schema``, a readable ``schema_version`` (1, 2 or 3), a
      known ``estimator``; every required key present and no unknown key
      (``feature_names_in`` is the one optional key, ``simulation`` is
      required for a sequence and rejected otherwise);
    * ``n_state`` an integer in ``[1, MAX_STATE]``, ``n_features_in`` in
      ``[n_state, MAX_FEATURES]``, ``scheduling`` one of the estimator's modes
      and consistent with them (``"state"``: ``n_features_in == n_state``;
      ``"extra_columns"``: more columns than the state), the scheduling
      dimension ``m`` at most ``MAX_ALPHA``, ``output_1d`` a bool (true only
      for ``n_state == 1``), ``package_version`` a string,
      ``feature_names_in`` a list of ``n_features_in`` strings;
    * ``hyperparameters`` an object whose ``eps`` is a positive finite number
      (the other hyperparameters are the estimator's business, checked by
      :func:`lpv_estimators.export.from_dict`), ``fit_info`` exactly its
      keys with the right types;
    * the sizes ``C`` (``len(weights)`` of each block, at most
      ``MAX_COMPONENTS``) and ``S`` (``len(subtasks)``, at most
      ``MAX_SUBTASKS``) and the total count of numbers they imply (at most
      ``MAX_NUMBERS``), *before* any array is converted;
    * every array: shape, numbers only, finite; weights positive and
      ``startprob`` non-negative, each summing to 1 (to ``1e-9``);
      covariances (also noise, inverse, joint and termination covariances)
      and ``lyapunov_matrix`` symmetric (``1e-9`` relative) and positive
      definite (``lyapunov_matrix`` with condition number at most ``1e12``);
      ``time_scale`` (optional, default 1) positive; a ``warp`` (version 3,
      ``StableLPVRegressor`` only): ``centers`` (K, n), ``widths`` (K,)
      positive, ``displacements`` (K, n), ``K <= MAX_WARP_STEPS``;
    * a sequence: ``topology``, ``transmat`` equal to the topology's,
      ``termination_means`` equal to the subtask attractors (eq. 21, to
      ``1e-9`` relative); ``simulation``: ``eps_corr > 0``,
      ``min_rate >= 0``, ``0 < switch_tol < 1``;
    * a pose policy (``"PoseLPVRegressor"``, ``"PoseHMMSequencer"``): its own
      dimensions and blocks (see :mod:`~lpv_estimators.policy.schema_pose`);
    * with ``certificate=True``, every block's
      ``A_c^T P + P A_c >= (eps / time_scale) P`` (``P = I`` for a version-1
      block), to a relative rounding tolerance of ``1e-9``, and a margin
      above rounding (``1e-12`` of the largest eigenvalue); with a warp, every
      step's ``rho_j |v_j| < exp(1/2) / sqrt(2)`` (strictly).

    Parameters
    ----------
    policy : dict
        An exported policy (:func:`lpv_estimators.export.to_dict`).
    certificate : bool, default=True
        Check the stability certificates too.

    Returns
    -------
    dict
        ``estimator``, ``version``, ``n_state``, ``n_features_in``,
        ``n_alpha``, ``scheduling``, ``eps``, ``blocks`` (one dict of float
        arrays per mixture block, with its ``where`` and ``time_scale``),
        ``sequence`` (the sequence arrays, or None) and ``simulation`` (or None).
    """
    estimator, version = check_schema(policy)
    if estimator in POSE_ESTIMATORS:
        from .schema_pose import check_pose_policy  # (it builds on this module's checks)

        return check_pose_policy(policy, estimator, version, certificate)
    sequence = estimator == "HMMLPVSequencer"
    n, p, mode, m = _check_dimensions(policy, estimator)
    eps = _check_hyperparameters_and_fit_info(policy, estimator)
    top = policy["policy"]
    raw_blocks, sizes = _check_sizes(top, estimator, version, n, m)
    blocks = [_check_block(block, where, estimator, n, m, C)
              for (block, where), C in zip(raw_blocks, sizes)]
    out = {"estimator": estimator, "version": version, "n_state": n, "n_features_in": p,
           "n_alpha": m, "scheduling": mode, "eps": eps, "blocks": blocks,
           "sequence": None, "simulation": None}
    if sequence:
        out["sequence"] = _check_sequence(top, blocks, n)
        out["simulation"] = _check_simulation(policy["simulation"])
    if certificate:
        for block in blocks:
            check_block_certificate(block, n, eps)
    return out


def check_schema(policy):
    """The schema, a readable version and a known estimator; returns ``(estimator, version)``.

    Also every required top-level key present and no unknown one.
    """
    if not isinstance(policy, dict) or policy.get("schema") != SCHEMA:
        raise ValueError(f"Not an exported policy: expected 'schema': {SCHEMA!r}.")
    version = policy.get("schema_version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ValueError(f"Unsupported schema_version {version!r}; this reader knows versions "
                         f"{', '.join(map(str, READABLE_VERSIONS))}.")
    estimator = policy.get("estimator")
    if not isinstance(estimator, str) or estimator not in _ESTIMATORS:
        raise ValueError(f"Unknown estimator {estimator!r}.")
    sequence = estimator in SEQUENCE_ESTIMATORS
    required = ["schema", "schema_version", "estimator", "package_version", "n_state",
                "n_features_in", "scheduling", "output_1d", "hyperparameters", "fit_info",
                "policy"] + (["simulation"] if sequence else [])
    _check_keys(policy, "", required, optional=("feature_names_in",))
    return estimator, version


def _check_dimensions(policy, estimator):
    """``n_state``, ``n_features_in``, ``scheduling`` and ``m``, and the fields tied to them."""
    n = _integer(policy["n_state"], "n_state", 1, MAX_STATE)
    p = _integer(policy["n_features_in"], "n_features_in", n, MAX_FEATURES)
    mode = _choice(policy["scheduling"], "scheduling", _SCHEDULING[estimator])
    if mode == "state" and p != n:
        raise ValueError(f"scheduling 'state' (alpha = the state) needs n_features_in == "
                         f"n_state, got {p} and {n}.")
    if mode == "extra_columns" and p == n:
        raise ValueError("scheduling 'extra_columns' needs n_features_in > n_state (there "
                         "are no extra columns).")
    m = {"state": n, "extra_columns": p - n, "all_columns": p}[mode]
    if m > MAX_ALPHA:
        raise ValueError(f"The scheduling dimension m = {m} exceeds the limit "
                         f"{MAX_ALPHA}.")
    if _boolean(policy["output_1d"], "output_1d") and n != 1:
        raise ValueError(f"output_1d is true but n_state = {n} (a 1-D target has one "
                         "state dimension).")
    _check_provenance(policy, p)
    return n, p, mode, m


def _check_provenance(policy, p):
    """``package_version`` a string, the optional ``feature_names_in`` ``p`` strings."""
    if not isinstance(policy["package_version"], str):
        raise ValueError("package_version must be a string.")
    if "feature_names_in" in policy:
        names = policy["feature_names_in"]
        if not isinstance(names, (list, tuple)) or len(names) != p \
                or not all(isinstance(f, str) for f in names):
            raise ValueError(f"feature_names_in must be a list of n_features_in = {p} "
                             "strings.")


def _check_hyperparameters_and_fit_info(policy, estimator):
    """``hyperparameters['eps']`` (returned) and ``fit_info``'s keys and types."""
    hyper = policy["hyperparameters"]
    if not isinstance(hyper, dict):
        raise ValueError("hyperparameters must be a JSON object (a dict).")
    if "eps" not in hyper:
        raise ValueError("hyperparameters['eps'] is missing (a required key).")
    eps = _real(hyper["eps"], "hyperparameters['eps']", low=0.0, closed=False)

    info = policy["fit_info"]
    keys = _fit_info_keys(estimator)
    _check_keys(info, "fit_info", keys)
    for key in keys:
        field = _name("fit_info", key)
        if key == "n_iter":
            _integer(info[key], field, 0, 2**63 - 1)
        elif key == "converged":
            _boolean(info[key], field)
        else:
            _real(info[key], field, low=0.0 if key == "max_repair" else None)
    return eps


def _check_sizes(top, estimator, version, n, m):
    """The blocks' keys and sizes ``C`` (and ``S``), and the count of numbers they imply,
    before any array is converted: returns ``[(block, where)]`` and the ``C`` of each."""
    # ---- sizes first: nothing is converted before the work is known to be bounded
    block_required, block_optional = _block_arrays(estimator, version)
    sequence = estimator == "HMMLPVSequencer"
    if sequence:
        _check_keys(top, "policy", ["topology", "subtasks", "termination_means",
                                    "termination_covariances", "startprob", "transmat"])
        _choice(top["topology"], "policy['topology']", _TOPOLOGIES)
        S = _length(top["subtasks"], "policy['subtasks']", 1, MAX_SUBTASKS, "subtasks")
        raw_blocks = [(b, f"policy['subtasks'][{s}]") for s, b in enumerate(top["subtasks"])]
    else:
        raw_blocks = [(top, "policy")]
    sizes, count = [], 0
    for block, where in raw_blocks:
        _check_keys(block, where, block_required, block_optional)
        C = _length(block["weights"], _name(where, "weights"), 1, MAX_COMPONENTS,
                    "components")
        sizes.append(C)
        count += _block_numbers(estimator, C, n, m) + _warp_steps(block, where) * (2 * n + 1)
    if sequence:
        count += S * (n + n * n + 1 + S)
    if count > MAX_NUMBERS:
        raise ValueError(f"The policy holds {count} numbers, more than the limit "
                         f"{MAX_NUMBERS}.")
    return raw_blocks, sizes


def _check_sequence(top, blocks, n):
    """The arrays of a sequence policy (keys and ``S`` already checked)."""
    S = len(blocks)
    topology = top["topology"]
    attractors = np.array([b["attractor"] for b in blocks])
    means = float_array(top["termination_means"], (S, n), "policy['termination_means']")
    scale = max(1.0, float(np.max(np.abs(attractors))))
    if not np.max(np.abs(means - attractors)) <= EQ_TOL * scale:
        raise ValueError("policy['termination_means'] must equal the subtask attractors "
                         f"(eq. 21; to {EQ_TOL:g} relative).")
    transmat = float_array(top["transmat"], (S, S), "policy['transmat']")
    if not np.array_equal(transmat, transition_matrix(S, topology)):
        raise ValueError(f"policy['transmat'] does not match the {topology!r} topology.")
    return {
        "topology": topology,
        "termination_means": means,
        "termination_covariances": _spd(top["termination_covariances"], (S, n, n),
                                        "policy['termination_covariances']"),
        "startprob": _probabilities(top["startprob"], (S,), "policy['startprob']",
                                    positive=False),
        "transmat": transmat,
    }


def _check_simulation(sim):
    """The ``simulation`` block of a sequence policy: ``eps_corr``, ``min_rate``, ``switch_tol``."""
    _check_keys(sim, "simulation", ["eps_corr", "min_rate", "switch_tol"])
    return {
        "eps_corr": _real(sim["eps_corr"], "simulation['eps_corr']", low=0.0,
                          closed=False),
        "min_rate": _real(sim["min_rate"], "simulation['min_rate']", low=0.0),
        "switch_tol": _real(sim["switch_tol"], "simulation['switch_tol']", low=0.0,
                            high=1.0, closed=False),
    }
