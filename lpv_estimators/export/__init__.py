"""Export fitted policies to plain dictionaries and JSON files, and back.

A controller outside Python (C++, ROS, a micro-controller) needs only the
numbers that evaluate the learned velocity field: the attractor(s), the
``A`` matrices, the Gaussian mixture of the scheduling parameters and, for
a task sequence, the termination and transition parameters. :func:`to_dict`
writes them as nested lists in a documented, versioned schema;
:func:`from_dict` rebuilds a fitted estimator whose predictions are
identical to the original's (floats survive JSON exactly); :func:`save_json`
and :func:`load_json` do the same through a file. :func:`policy_velocity`
:class:`SequenceController` and :class:`PoseSequenceController` evaluate an
exported dictionary with numpy only (the reference implementation of the
schema, in ``lpv_estimators/policy/evaluator.py`` and ``pose_controller.py``).

Schema, version 3 (all arrays are nested lists of floats, data units)::

    {
      "schema": "lpv-estimators/policy",
      "schema_version": 3,
      "estimator": "StableLPVRegressor" | "SEDSRegressor" | "HMMLPVSequencer"
                   | "PoseLPVRegressor" | "PoseHMMSequencer",
      "package_version": "<the writer's lpv_estimators.__version__>",
      "n_state": n,                # state dimension (first n columns of X)
      "n_features_in": p,          # columns of X
      "scheduling": "state" | "extra_columns" | "all_columns",   # what alpha is
      "output_1d": false,          # fitted on a 1-D y (predict returns 1-D)
      "hyperparameters": {...},    # get_params(), JSON-able (rebuilds the estimator)
      "fit_info": {"stability_margin": ..., "lower_bound": ..., "n_iter": ...,
                   "converged": ...},
      "policy": <mixture block> | <sequence block> | <pose block>
                | <pose sequence block>,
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

    pose sequence block (PoseHMMSequencer, S subtasks; the top level as a pose
    block's, and a "simulation" block):
      "topology", "termination_means", "termination_covariances", "startprob",
      "transmat"                   the position sequence's, as a sequence block's
      "positions": [<mixture block>] * S    the position subtasks (3-D, quasi-LPV, no warp)
      "goal_quaternions": (S, 4)   q*_s, unit, scalar-last, w >= 0
      "orientations": [<mixture block>] * S  subtask s's system of
                                   u_s = Log(q*_s^-1 q), as a pose block's
      "orientation_termination_precisions": (S, 3, 3)   T_s: subtask s ends with
                                   exp(-(p - p*_s)^T Sigma_b,s^-1 (p - p*_s)
                                       - u_s^T T_s u_s)

    simulation (the defaults of HMMLPVSequencer.simulate, eq. 17-19, and of
    PoseHMMSequencer.simulate, on each part of the pose):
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
(also :func:`policy_velocity`, :class:`SequenceController`,
:class:`PoseSequenceController` and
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

Outside Python, a file's structure (keys, types, nesting, allowed strings and
versions, signs and size limits) is checked by any JSON Schema validator
against ``policy.schema.json`` (draft 2020-12), shipped in this package:
:func:`json_schema` builds it from the reader's own constants,
:func:`load_json_schema` reads the shipped file (:mod:`.schema_file`;
``python -m lpv_estimators.export`` prints it).
"""

from ..policy.evaluator import SequenceController
from ..policy.pose_controller import PoseSequenceController
from ..policy.schema import (
    MAX_ALPHA, MAX_COMPONENTS, MAX_FEATURES, MAX_NUMBERS, MAX_STATE, MAX_SUBTASKS,
    READABLE_VERSIONS, SCHEMA_VERSION, check_policy,
)
from .schema_file import json_schema, load_json_schema
from .jsonio import MAX_BYTES, load_json, save_json
from .reader import from_dict, policy_velocity
from .writer import to_dict

__all__ = [
    "MAX_ALPHA",
    "MAX_BYTES",
    "MAX_COMPONENTS",
    "MAX_FEATURES",
    "MAX_NUMBERS",
    "MAX_STATE",
    "MAX_SUBTASKS",
    "PoseSequenceController",
    "READABLE_VERSIONS",
    "SCHEMA_VERSION",
    "SequenceController",
    "check_policy",
    "from_dict",
    "json_schema",
    "load_json",
    "load_json_schema",
    "policy_velocity",
    "save_json",
    "to_dict",
]
