"""Motion generation of an exported pose task sequence, one pose at a time (numpy only).

The controller of a ``"PoseHMMSequencer"`` policy file, as
:class:`~lpv_estimators.policy.evaluator.SequenceController` is of an
``"HMMLPVSequencer"`` one: it validates the file
(:func:`~lpv_estimators.policy.schema.check_policy`), builds the policy the
estimator evaluates (:func:`pose_sequence_policy`) and runs, per control
period, :func:`~lpv_estimators.policy.pose_sequence.commanded_twist_one`, the
single-pose path of the step ``PoseHMMSequencer.simulate`` runs: the filter over
the current and the next subtask (eq. 16), the filter-weighted twist (eq. 15),
the stabilizing input on the position and, in the current subtask's chart, on
the orientation (eq. 19), and the hand-over (eq. 17).
"""

import math

import numpy as np

from .fitted import MixturePolicy, SequencePolicy
from .json_values import _is_real, _real
from .pose import PosePolicy
from .pose_sequence import PoseSequencePolicy, commanded_twist_one
from .schema import READABLE_VERSIONS, check_policy
from .sequence import hands_over, successors

__all__ = ["PoseSequenceController", "pose_sequence_policy"]


def pose_sequence_policy(checked):
    """The :class:`~.pose_sequence.PoseSequencePolicy` of a validated pose sequence.

    Parameters
    ----------
    checked : dict
        :func:`~lpv_estimators.policy.schema.check_policy`'s result for a
        ``"PoseHMMSequencer"`` policy.
    """
    seq, mode = checked["sequence"], checked["scheduling"]
    position = SequencePolicy([MixturePolicy.from_dict(b) for b in checked["blocks"]],
                              seq["termination_means"], seq["termination_covariances"],
                              seq["startprob"], seq["topology"])
    orientation_mode = "extra_columns" if mode == "position" else "all_columns"
    subtasks = [PosePolicy(sub, MixturePolicy.from_dict(block, scheduling=orientation_mode),
                           goal, mode, normalize=False)
                for sub, block, goal in zip(position.subtasks, checked["orientation_blocks"],
                                            checked["goal_quaternions"])]
    return PoseSequencePolicy(position, subtasks, checked["orientation_precisions"])


class PoseSequenceController:
    """Twists of an exported ``"PoseHMMSequencer"`` policy (eq. 15-19 on poses).

    Call :meth:`reset` with the start pose, then :meth:`twist` once per control
    period ``dt`` with the measured pose; send the returned twist
    ``[v, omega]`` (world frame) to the robot, or integrate it as
    ``PoseHMMSequencer.simulate`` does (``p + dt v``, ``Exp(dt omega) q``).

    Parameters
    ----------
    policy : dict
        An exported ``"PoseHMMSequencer"`` policy (validated here).
    min_rate, switch_tol : float or None, default=None
        None: the exported ``simulation`` values.

    Attributes
    ----------
    subtask : int or None
        The current subtask (None before :meth:`reset`).
    corrected : ndarray of shape (2,) of bool
        Whether the stabilizing input was active on the position / on the
        orientation in the last :meth:`twist`.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import PoseHMMSequencer
    >>> from lpv_estimators.datasets import make_lasa_pose_sequence
    >>> from lpv_estimators.export import PoseSequenceController, to_dict
    >>> seq = make_lasa_pose_sequence(["Angle", "CShape"], subsample=20, random_state=0)
    >>> model = PoseHMMSequencer(n_subtasks=2, n_components=2, random_state=0)
    >>> model = model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    >>> controller = PoseSequenceController(to_dict(model))
    >>> controller.reset(seq.data[0])
    0
    >>> twist = controller.twist(seq.data[0], 0.01)
    >>> path = model.simulate(seq.data[0], dt=0.01, n_steps=1)[0]
    >>> bool(np.allclose(seq.data[0, :3] + 0.01 * twist[:3], path[0, 1, :3]))
    True
    """

    def __init__(self, policy, *, min_rate=None, switch_tol=None):
        if not isinstance(policy, dict) or policy.get("estimator") != "PoseHMMSequencer":
            raise ValueError("PoseSequenceController needs an exported PoseHMMSequencer.")
        if policy.get("schema_version") not in READABLE_VERSIONS:
            raise ValueError(f"Unsupported schema_version {policy.get('schema_version')!r}.")
        checked = check_policy(policy)  # untrusted input: ValueError, no repair
        sim = checked["simulation"]
        self.policy = pose_sequence_policy(checked)
        self.goals = self.policy.goals()
        self.eps_corr = sim["eps_corr"]
        self.min_rate = (sim["min_rate"] if min_rate is None
                         else _real(min_rate, "min_rate", low=0.0))
        self.switch_tol = (sim["switch_tol"] if switch_tol is None
                           else _real(switch_tol, "switch_tol", low=0.0, high=1.0,
                                      closed=False))
        self.next_of = successors(self.policy.n_subtasks, self.policy.topology)
        with np.errstate(divide="ignore"):
            self.log_start = np.log(checked["sequence"]["startprob"])
        self.subtask = None

    @staticmethod
    def _pose(pose, name):
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (7,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"{name} must be a finite pose of shape (7,), got {pose.shape}.")
        norm = float(np.linalg.norm(pose[3:]))
        if not norm > 0:
            raise ValueError(f"{name} holds a zero quaternion.")
        return pose[None, :3], pose[None, 3:] / norm

    def reset(self, pose):
        """Start a new motion at ``pose`` (7,); returns the first subtask.

        The first subtask is ``argmax_s log startprob_s + log P(p | s)``, as in
        ``PoseHMMSequencer.simulate``.
        """
        p, _ = self._pose(pose, "pose")
        scores = self.log_start + self.policy.position.log_alpha_densities(p)[0]
        self.subtask = int(np.argmax(scores))
        self._next = int(self.next_of[self.subtask])
        self._log_h = np.array([0.0, -math.inf])
        self.corrected = np.zeros(2, dtype=bool)
        return self.subtask

    def twist(self, pose, dt):
        """The commanded twist ``[v, omega]`` (6,) at the measured ``pose`` (7,).

        Updates the filter, :attr:`corrected` and (eq. 17) :attr:`subtask`;
        ``dt`` (the control period) enters the stabilizing input's
        discrete-time safeguard.
        """
        if self.subtask is None:
            raise RuntimeError("Call reset(pose) first.")
        p, q = self._pose(pose, "pose")
        if not (_is_real(dt) and dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}.")
        v, omega, self.corrected, self._log_h, has_next = commanded_twist_one(
            self.policy, self.goals, p[0], q[0], self.subtask, self._next, self._log_h,
            dt=dt, eps_corr=self.eps_corr, min_rate=self.min_rate)
        if hands_over(self._log_h[None], np.array([has_next]), self.switch_tol)[0]:  # eq. 17
            self.subtask, self._next = self._next, int(self.next_of[self._next])
            self._log_h = np.array([0.0, -math.inf])
        return np.concatenate([v, omega])
