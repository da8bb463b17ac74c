"""The policy schema of pose policies: ``"PoseLPVRegressor"`` and ``"PoseHMMSequencer"``.

Both are schema version 3, on poses ``[p, q]`` (a position and a unit
quaternion, scalar-last: ``n_state = n_features_in = 7``) with twists of 6
numbers; ``scheduling`` says what the orientation systems are scheduled on
(``"position"``: ``m = 3``; ``"pose"``: ``[u, p]``, ``m = 6``). An orientation
block is a mixture block of the rotation vector ``u`` in the chart at its goal
orientation: attractor 0, no warp. Goal quaternions are unit to ``1e-9``
with ``w >= 0``.

* ``"PoseLPVRegressor"``: ``policy`` holds ``goal_quaternion``, ``position``
  (a block of the 3-D position, quasi-LPV, optionally warped) and
  ``orientation``.
* ``"PoseHMMSequencer"``: ``policy`` holds the position sequence as an
  ``"HMMLPVSequencer"`` policy does (``topology``, ``startprob``,
  ``transmat``, ``termination_means`` equal to the position attractors,
  ``termination_covariances``; its ``S`` subtask blocks, unwarped, as ``positions``),
  then per subtask ``goal_quaternions`` (S, 4), ``orientations`` (S blocks)
  and ``orientation_termination_precisions`` (S, 3, 3), symmetric positive
  definite; and a ``simulation`` block as a sequence's.

Everything is checked before any evaluation, sizes before any conversion, and
with ``certificate=True`` every block's certificate, as for the other
estimators (:func:`~lpv_estimators.policy.schema.check_policy`).
"""

import numpy as np

from .json_values import (
    _boolean, _check_keys, _choice, _integer, _length, _name, _spd, float_array,
)
from .schema import (
    _SCHEDULING, _TOPOLOGIES, EQ_TOL, MAX_COMPONENTS, MAX_NUMBERS, MAX_SUBTASKS,
    _check_hyperparameters_and_fit_info, _check_provenance, _check_sequence, _check_simulation,
)
from .schema_blocks import (
    _block_arrays, _block_numbers, _check_block, _warp_steps, check_block_certificate,
)

__all__ = ["check_pose_policy"]

_SEQUENCE_KEYS = ["topology", "startprob", "transmat", "termination_means",
                  "termination_covariances", "positions", "goal_quaternions", "orientations",
                  "orientation_termination_precisions"]


def check_pose_policy(policy, estimator, version, certificate):
    """:func:`~lpv_estimators.policy.schema.check_policy` of a pose policy.

    Returns the dictionary ``check_policy`` returns. A ``"PoseLPVRegressor"``
    policy's ``blocks`` are its position and orientation blocks, with its
    ``goal_quaternion`` (4,). A ``"PoseHMMSequencer"`` policy's ``blocks`` are
    the position subtasks', with ``orientation_blocks``, ``goal_quaternions``
    (S, 4), ``orientation_precisions`` (S, 3, 3), ``sequence`` and
    ``simulation``.
    """
    if version < 3:
        raise ValueError(f"{estimator} policies have schema version 3; got {version}.")
    _integer(policy["n_state"], "n_state", 7, 7)
    _integer(policy["n_features_in"], "n_features_in", 7, 7)
    mode = _choice(policy["scheduling"], "scheduling", _SCHEDULING[estimator])
    if _boolean(policy["output_1d"], "output_1d"):
        raise ValueError("output_1d must be false for a pose policy (twists are (n, 6)).")
    _check_provenance(policy, 7)
    eps = _check_hyperparameters_and_fit_info(policy, estimator)
    top = policy["policy"]
    m = 3 if mode == "position" else 6
    if estimator == "PoseLPVRegressor":
        _check_keys(top, "policy", ["goal_quaternion", "position", "orientation"])
        raw = ([(top["position"], "policy['position']")],
               [(top["orientation"], "policy['orientation']")])
        S = 1
    else:
        _check_keys(top, "policy", _SEQUENCE_KEYS)
        _choice(top["topology"], "policy['topology']", _TOPOLOGIES)
        S = _length(top["positions"], "policy['positions']", 1, MAX_SUBTASKS, "subtasks")
        if _length(top["orientations"], "policy['orientations']", 1, MAX_SUBTASKS,
                   "subtasks") != S:
            raise ValueError(f"policy['orientations'] must hold one block per subtask ({S}).")
        raw = ([(b, f"policy['positions'][{s}]") for s, b in enumerate(top["positions"])],
               [(b, f"policy['orientations'][{s}]") for s, b in enumerate(top["orientations"])])
    # the numbers besides the blocks: a goal quaternion; per subtask a goal quaternion, a
    # termination mean, covariance and precision, startprob and a row of transmat
    extra = 4 if estimator == "PoseLPVRegressor" else S * (4 + 3 + 9 + 9 + 1 + S)
    # (a PoseLPVRegressor's position system may be warped; a sequence's subtasks are not)
    positions, orientations = _checked_blocks(raw, version, m, extra,
                                              position_warp=estimator == "PoseLPVRegressor")
    out = {"estimator": estimator, "version": version, "n_state": 7, "n_features_in": 7,
           "n_alpha": None, "scheduling": mode, "eps": eps, "blocks": positions,
           "orientation_blocks": orientations, "sequence": None, "simulation": None}
    if estimator == "PoseLPVRegressor":
        # (position, orientation), as the reader and the evaluator take them
        out["blocks"], out["orientation_blocks"] = positions + orientations, []
        out["goal_quaternion"] = _goal_quaternions(top["goal_quaternion"], (4,),
                                                   "policy['goal_quaternion']")
    else:
        out["sequence"] = _check_sequence(top, positions, 3)
        out["simulation"] = _check_simulation(policy["simulation"])
        out["goal_quaternions"] = _goal_quaternions(top["goal_quaternions"], (S, 4),
                                                    "policy['goal_quaternions']")
        out["orientation_precisions"] = _spd(
            top["orientation_termination_precisions"], (S, 3, 3),
            "policy['orientation_termination_precisions']")
    if certificate:
        for block in positions + orientations:
            check_block_certificate(block, 3, eps)
    return out


def _checked_blocks(raw, version, m, extra, position_warp):
    """The position blocks (3-D, quasi-LPV; a warp only with ``position_warp``) and the
    orientation blocks (``m`` scheduling columns, attractor 0, no warp), their sizes
    counted first."""
    required, optional = _block_arrays("StableLPVRegressor", version)
    unwarped = [k for k in optional if k != "warp"]
    kinds = ((raw[0], 3, optional if position_warp else unwarped), (raw[1], m, unwarped))
    sizes, count = [], extra
    for blocks, m_part, allowed in kinds:
        for block, where in blocks:
            _check_keys(block, where, required, allowed)
            C = _length(block["weights"], _name(where, "weights"), 1, MAX_COMPONENTS,
                        "components")
            sizes.append(C)
            count += _block_numbers("StableLPVRegressor", C, 3, m_part) \
                + _warp_steps(block, where) * 7
    if count > MAX_NUMBERS:
        raise ValueError(f"The policy holds {count} numbers, more than the limit "
                         f"{MAX_NUMBERS}.")
    sizes = iter(sizes)
    positions = [_check_block(b, where, "StableLPVRegressor", 3, 3, next(sizes))
                 for b, where in raw[0]]
    orientations = [_check_block(b, where, "StableLPVRegressor", 3, m, next(sizes))
                    for b, where in raw[1]]
    for block in orientations:
        if np.any(block["attractor"] != 0):
            raise ValueError(f"{block['where']}['attractor'] must be 0 (the goal orientation "
                             "is the chart's origin).")
    return positions, orientations


def _goal_quaternions(value, shape, field):
    """Unit quaternions (to ``EQ_TOL``), scalar-last, ``w >= 0``."""
    goals = float_array(value, shape, field)
    rows = goals.reshape(-1, 4)
    if not np.all(np.abs(np.sqrt(np.sum(rows * rows, axis=1)) - 1.0) <= EQ_TOL) \
            or np.any(rows[:, 3] < 0):
        raise ValueError(f"{field} must be unit quaternions (to {EQ_TOL:g}), scalar-last "
                         "with w >= 0.")
    return goals
