"""A task sequence of pose subtasks: HMM-LPV on the position, one orientation chart per subtask.

Subtask ``s`` is a pose policy (:class:`~.pose.PosePolicy`) with goal pose
``(p*_s, q*_s)``: the HMM-LPV subtask ``p_dot = f_s(p)`` of the position and
``u_s_dot = -sum_c g_{s,c}(p) B_{s,c} u_s`` in the tangent chart at its own
goal orientation, ``u_s = Log(q*_s^-1 q)``. The subtask ends with

    ``P(b=1 | s, p, q) = exp(-(p - p*_s)^T Sigma_b,s^{-1} (p - p*_s) - u_s^T T_s u_s)``,

which is 1 at the goal pose (eq. 18 on the pose). Motion generation is the
paper's (eq. 15-19, :mod:`.sequence`) with the orientation alongside the
position: the filter of eq. 16 over ``{s_curr, s_next}`` (position emissions,
the pose termination), the filter-weighted twist of eq. 15, and the
stabilizing input of eq. 19 applied to each part in the current subtask's
metric: to ``p_dot`` with ``V_p = l^T P_s l`` and, in the chart of
``s_curr``, to ``u_dot`` with ``V_u = u^T Q_s u``. Each part's ``V`` of the
current subtask therefore decreases while it is current; both parts reach the
goal pose, where the termination is certain, so the subtask hands over in
finite time; a left-to-right sequence ends at the last goal pose (every
orientation converges there but the rotations by ``pi`` from a goal, where its
chart ends) and a periodic one cycles through its goal poses.
"""

from typing import NamedTuple

import numpy as np

from .pose import angular_velocity, chart_log, chart_velocity
from .rollout import empty_rollout
from .rotations import (
    chart_velocity_one, quaternion_multiply, relative_log_one, rotation_exp,
    spatial_velocity_one,
)
from .sequence import (
    expected_dynamics, filtered_dynamics, hand_over, pair_filter, stabilizing_input,
    start_pairs, termination_logs,
)

__all__ = ["PoseGoals", "PoseSequencePolicy", "commanded_twist", "commanded_twist_one",
           "euler_pose_step", "simulate_pose_sequence"]


class PoseSequencePolicy:
    """What a fitted pose task sequence evaluates, in data units.

    Parameters
    ----------
    position : SequencePolicy
        The HMM-LPV policy of the position (3-D, quasi-LPV).
    subtasks : list of PosePolicy
        Subtask ``s``'s pose policy: ``position.subtasks[s]`` and its orientation
        system in the chart at its goal orientation.
    orientation_precisions : ndarray of shape (S, 3, 3)
        ``T_s`` of each subtask's termination on orientation.
    """

    def __init__(self, position, subtasks, orientation_precisions):
        self.position = position
        self.subtasks = list(subtasks)
        self.orientation_precisions = np.asarray(orientation_precisions, dtype=float)

    @property
    def n_subtasks(self):
        return len(self.subtasks)

    @property
    def topology(self):
        return self.position.topology

    @property
    def scheduling(self):
        """What the orientation systems are scheduled on (every subtask's the same)."""
        return self.subtasks[0].scheduling

    @property
    def attractors(self):
        """The goal poses ``[p*_s, q*_s]``, shape (S, 7)."""
        return np.array([p.attractor for p in self.subtasks])

    @property
    def goal_quaternions(self):
        return np.array([p.goal_quaternion for p in self.subtasks])

    @property
    def orientation_lyapunov_matrices(self):
        return np.array([p.orientation.lyapunov_matrix for p in self.subtasks])

    def goals(self):
        """The goal poses and Lyapunov matrices of every subtask (:class:`PoseGoals`)."""
        return PoseGoals(self.position.attractors, self.goal_quaternions,
                         self.position.lyapunov_matrices, self.orientation_lyapunov_matrices)

    def margin(self):
        """The smallest dimensionless certified margin of any subtask's two systems."""
        return min(self.position.margin(), min(p.orientation.margin() for p in self.subtasks))

    def certified_angle(self):
        """Rotations closer than this to a subtask's goal converge in it (radians)."""
        return min(p.certified_angle() for p in self.subtasks)

    def tangents(self, quaternions):
        """``u_s`` of every subtask at rows ``quaternions``, shape (n, S, 3)."""
        return np.stack([p.tangent(quaternions) for p in self.subtasks], axis=1)

    def evaluate(self, positions, quaternions, subtasks=None):
        """Each subtask's twist (n, S, 6) and ``log P(p | s)`` (n, S).

        ``subtasks``: the only subtasks whose angular velocity is needed (the
        others' are left 0); None: all of them.
        """
        velocities, log_b = self.position.evaluate(positions, positions)  # one pass
        omegas = np.zeros(velocities.shape)
        for s in range(self.n_subtasks) if subtasks is None else subtasks:
            omegas[:, s] = self.subtasks[s].angular_velocity(positions, quaternions)
        return np.concatenate([velocities, omegas], axis=2), log_b

    def termination(self, positions, quaternions):
        """``(log P(b=1 | s, p, q), log P(b=0 | s, p, q))``, each (n, S)."""
        log_end, _ = self.position.termination(positions)
        u = self.tangents(quaternions)
        form = -log_end + np.einsum("nsi,sij,nsj->ns", u, self.orientation_precisions, u)
        return termination_logs(form)


class PoseGoals(NamedTuple):
    """Every subtask's goal pose and Lyapunov matrices, stacked once for the rollouts."""

    positions: np.ndarray     # p*_s, (S, 3)
    quaternions: np.ndarray   # q*_s, (S, 4)
    position_P: np.ndarray    # P_s, (S, 3, 3)
    orientation_Q: np.ndarray  # Q_s, (S, 3, 3)


def commanded_twist(policy, goals, p, q, curr, nxt, log_h, *, dt, eps_corr, min_rate):
    """One control period of eq. 15, 16 and 19 on poses, for ``m`` rollouts.

    Parameters
    ----------
    policy : PoseSequencePolicy
    goals : PoseGoals
        ``policy.goals()``.
    p, q : ndarrays of shape (m, 3) and (m, 4)
        The current poses (unit quaternions).
    curr, nxt : ndarrays of shape (m,) of int
        Each rollout's current and next subtask (``-1``: none).
    log_h : ndarray of shape (m, 2)
        The filter's log weights of ``(s_curr, s_next)``.
    dt, eps_corr, min_rate
        As in :func:`~.sequence.stabilizing_input`.

    Returns
    -------
    v, omega : ndarrays of shape (m, 3)
        The commanded linear and angular velocity (world frame).
    corrected : ndarray of shape (m, 2) of bool
        The stabilizing input active on the position / on the orientation.
    log_h : ndarray of shape (m, 2)
        The filter's new log weights.
    has_next : ndarray of shape (m,) of bool
    """
    # only the current and next subtasks' twists enter eq. 15
    twists, emis = policy.evaluate(p, q, np.union1d(curr, nxt[nxt >= 0]))
    log_h, twist, has_next = filtered_dynamics(log_h, twists, emis, *policy.termination(p, q),
                                               curr, nxt)
    v, corrected_p = stabilizing_input(
        twist[:, :3], goals.positions[curr] - p, goals.position_P[curr], eps_corr=eps_corr,
        min_rate=min_rate, dt=dt)
    # the orientation's eq. 19, in the chart of the current subtask
    goal_q = goals.quaternions[curr]
    u = chart_log(goal_q, q)
    u_dot, corrected_q = stabilizing_input(
        chart_velocity(goal_q, u, twist[:, 3:]), -u, goals.orientation_Q[curr],
        eps_corr=eps_corr, min_rate=min_rate, dt=dt)
    omega = angular_velocity(goal_q, u, u_dot)
    return v, omega, np.column_stack([corrected_p, corrected_q]), log_h, has_next


def commanded_twist_one(policy, goals, p, q, curr, nxt, log_h, *, dt, eps_corr, min_rate):
    """:func:`commanded_twist` at one pose: the control loop's path.

    ``p`` (3,), ``q`` (4,) unit, ``curr`` and ``nxt`` ints (``-1``: no next
    subtask), ``log_h`` (2,). Only the current and next subtasks are
    evaluated, their rotations in Python floats
    (:func:`~.rotations.relative_log_one`, :func:`~.rotations.spatial_velocity_one`,
    :func:`~.rotations.chart_velocity_one`); equal to :func:`commanded_twist`
    of one row to rounding. Returns ``(v (3,), omega (3,), corrected (2,),
    log_h (2,), has_next)``.
    """
    row, quaternion = p[None], tuple(map(float, q))
    twists, log_b, tangents = {}, {}, {}
    for s in (curr,) if nxt < 0 else (curr, nxt):
        sub = policy.subtasks[s]
        velocity, log_b[s] = sub.position.evaluate_at(p)
        goal = tuple(map(float, goals.quaternions[s]))
        u = tangents[s] = relative_log_one(goal, quaternion)
        alpha = p if sub.scheduling == "position" else np.concatenate([u, p])
        omega = spatial_velocity_one(goal, u, sub.orientation.velocity_at(np.array(u), alpha))
        twists[s] = np.concatenate([velocity, omega])[None]
    # eq. 14 on the pose, of the current subtask (policy.termination's form)
    d = p - policy.position.termination_means[curr]
    form = d @ policy.position.termination_precisions[curr] @ d
    u = np.array(tangents[curr])
    form = max(np.inf if np.isnan(form) else form, 1e-300) \
        + u @ policy.orientation_precisions[curr] @ u
    log_end, log_stay = termination_logs(np.array([form]))
    has_next = np.array([nxt >= 0])
    other = curr if nxt < 0 else nxt
    log_h = pair_filter(log_h[None], np.array([log_b[curr]]), np.array([log_b[other]]),
                        log_end, log_stay, has_next)
    twist = expected_dynamics(log_h, twists[curr], twists[other])
    v, corrected_p = stabilizing_input(
        twist[:, :3], goals.positions[curr] - row, goals.position_P[curr][None],
        eps_corr=eps_corr, min_rate=min_rate, dt=dt)
    goal = tuple(map(float, goals.quaternions[curr]))
    u_dot = np.array([chart_velocity_one(goal, tangents[curr], twist[0, 3:])])
    u_dot, corrected_q = stabilizing_input(u_dot, -u[None], goals.orientation_Q[curr][None],
                                           eps_corr=eps_corr, min_rate=min_rate, dt=dt)
    omega = spatial_velocity_one(goal, tangents[curr], u_dot[0])
    return v[0], omega, np.array([corrected_p[0], corrected_q[0]]), log_h[0], bool(has_next[0])


def euler_pose_step(p, q, v, omega, dt):
    """``p + dt v`` and ``Exp(dt omega) q``, renormalized and kept in ``q``'s hemisphere."""
    q_next = quaternion_multiply(rotation_exp(dt * omega), q)
    q_next /= np.linalg.norm(q_next, axis=1, keepdims=True)
    return p + dt * v, np.where(np.sum(q_next * q, axis=1, keepdims=True) < 0, -q_next, q_next)


def simulate_pose_sequence(policy, first, poses, *, dt, n_steps, eps_corr, min_rate=0.0,
                           switch_tol=1e-3):
    """Roll out the pose task sequence (eq. 15-19 on poses) from every row of ``poses``.

    Euler steps: ``p + dt v`` and ``Exp(dt omega) q`` (the quaternion renormalized
    and kept in the previous step's hemisphere).

    Parameters
    ----------
    policy : PoseSequencePolicy
    first : ndarray of shape (m,) of int
        Starting subtask of each rollout.
    poses : ndarray of shape (m, 7)
        Start poses, unit quaternions.
    dt, n_steps, eps_corr, min_rate, switch_tol
        As in :func:`~.sequence_rollout.simulate_sequence`.

    Returns
    -------
    trajectory : ndarray of shape (m, n_steps + 1, 7)
    subtasks : ndarray of shape (m, n_steps + 1) of int
    corrected : ndarray of shape (m, n_steps, 2) of bool
        Whether the stabilizing input was active on the position (``[..., 0]``)
        and on the orientation (``[..., 1]``) at each step.
    """
    m = poses.shape[0]
    goals = policy.goals()
    traj = empty_rollout((m, n_steps + 1, 7))
    subtasks = empty_rollout((m, n_steps + 1), dtype=int)
    corrected = empty_rollout((m, n_steps, 2), dtype=bool)
    p, q = poses[:, :3].copy(), poses[:, 3:].copy()
    traj[:, 0] = poses
    curr, nxt, log_h, next_of = start_pairs(first, policy.n_subtasks, policy.topology)
    for k in range(n_steps):
        subtasks[:, k] = curr
        v, omega, corrected[:, k], log_h, has_next = commanded_twist(
            policy, goals, p, q, curr, nxt, log_h, dt=dt, eps_corr=eps_corr,
            min_rate=min_rate)
        p, q = euler_pose_step(p, q, v, omega, dt)
        traj[:, k + 1, :3], traj[:, k + 1, 3:] = p, q
        hand_over(curr, nxt, log_h, has_next, switch_tol, next_of)  # eq. 17
    subtasks[:, n_steps] = curr
    return traj, subtasks, corrected
