"""A pose policy: a stable LPV system for position, one in the goal's tangent chart for
orientation.

The state is a pose ``(p, q)``, ``q`` a unit quaternion (scalar-last). The
orientation is represented by the rotation vector from the goal orientation
``q*``, ``u = Log(q*^-1 q)`` (``|u|`` the angle to the goal, at most ``pi``),
which is the same for ``q`` and ``-q``. The policy is the cascade

* ``p_dot = f(p)``: a fitted :class:`~.fitted.MixturePolicy` (or
  :class:`~.warped.WarpedPolicy`), quasi-LPV, certified by ``V_p``;
* ``u_dot = -sum_c h_c(alpha) B_c u`` with ``alpha`` the position (or the
  position and ``u``), every ``B_c`` certified by ``V_u = u^T Q u``;
* the twist ``v = p_dot``, ``omega = R(q*) J_l(u) u_dot`` (world frame), because
  the spatial angular velocity of ``Exp(u)`` is ``J_l(u) u_dot``.

``V = V_p(p) + u^T Q u`` decreases along every trajectory that stays in the
chart (whatever ``alpha`` does, each ``B_c`` satisfies its LMI and the
activations are convex weights), so the goal pose is asymptotically stable and
every start in ``{u^T Q u < lambda_min(Q) pi^2}`` converges to it; for
``Q = I`` that is every orientation except the rotations by exactly ``pi``
from the goal, where the chart ends (:meth:`PosePolicy.certified_angle`).
"""

import numpy as np

from .rotations import (
    left_jacobian, left_jacobian_inverse, quaternion_conjugate, quaternion_multiply,
    relative_log_one, rotate, rotation_exp, rotation_log, spatial_velocity_one,
)

__all__ = [
    "ORIENTATION_SCHEDULING", "PosePolicy", "angular_velocity", "chart_log", "chart_velocity",
    "orientation_alpha", "orientation_twist", "pose_twist",
]

#: what the orientation system's activations depend on
ORIENTATION_SCHEDULING = ("position", "pose")


def chart_log(goal_quaternion, quaternions):
    """``u = Log(q*^-1 q)``: orientations in the tangent chart at the goal, shape (n, 3)."""
    return rotation_log(quaternion_multiply(quaternion_conjugate(goal_quaternion), quaternions))


def chart_velocity(goal_quaternion, u, angular_velocity):
    """``u_dot = J_l(u)^-1 R(q*)^T omega``: a world-frame angular velocity in the chart."""
    local = rotate(quaternion_conjugate(goal_quaternion), angular_velocity)
    return np.einsum("nij,nj->ni", left_jacobian_inverse(u), local)


def angular_velocity(goal_quaternion, u, u_dot):
    """``omega = R(q*) J_l(u) u_dot``, world frame (the inverse of :func:`chart_velocity`)."""
    return rotate(goal_quaternion, np.einsum("nij,nj->ni", left_jacobian(u), u_dot))


def orientation_alpha(scheduling, positions, u):
    """The orientation system's scheduling parameters: ``p`` or ``[u, p]``."""
    return positions if scheduling == "position" else np.hstack([u, positions])


def pose_twist(positions, quaternions, goal_quaternion, position_velocity,
               orientation_velocity, scheduling="position"):
    """The twist of the pose policy at rows of poses, shape (n, 6): the cascade above.

    ``position_velocity(p, p)`` and ``orientation_velocity(u, alpha)`` are the
    two systems' eq. 6 (state, scheduling parameters); the fitted
    :class:`PosePolicy` and the numpy-only evaluator of exported pose
    policies both call this.
    """
    return np.hstack([position_velocity(positions, positions),
                      orientation_twist(positions, quaternions, goal_quaternion,
                                        orientation_velocity, scheduling)])


def orientation_twist(positions, quaternions, goal_quaternion, orientation_velocity,
                      scheduling="position"):
    """The angular part of :func:`pose_twist`, ``omega = R(q*) J_l(u) u_dot``, shape (n, 3)."""
    u = chart_log(goal_quaternion, quaternions)
    u_dot = orientation_velocity(u, orientation_alpha(scheduling, positions, u))
    return angular_velocity(goal_quaternion, u, u_dot)


class PosePolicy:
    """Position and orientation policies and the goal orientation, in data units.

    Parameters
    ----------
    position : MixturePolicy or WarpedPolicy
        Quasi-LPV policy of the position, 3-D.
    orientation : MixturePolicy
        Policy of ``u``, attractor 0, scheduled on ``alpha`` (see
        ``scheduling``).
    goal_quaternion : array-like of shape (4,)
        ``q*``, unit, scalar-last.
    scheduling : {"position", "pose"}, default="position"
        The orientation system's ``alpha``: the position ``p``, or ``[u, p]``.
    normalize : bool, default=True
        Divide ``goal_quaternion`` by its norm; False keeps it as it is (a
        policy file's, validated unit: a loaded policy evaluates the file's numbers).
    """

    def __init__(self, position, orientation, goal_quaternion, scheduling="position", *,
                 normalize=True):
        if scheduling not in ORIENTATION_SCHEDULING:
            raise ValueError(f"scheduling must be one of {ORIENTATION_SCHEDULING}, got "
                             f"{scheduling!r}.")
        self.position = position
        self.orientation = orientation
        goal = np.array(goal_quaternion, dtype=float)
        if normalize:  # (a policy file's goal is unit and w >= 0 already: used as it is)
            goal = goal / np.linalg.norm(goal)
        self.goal_quaternion = goal if goal[3] >= 0 else -goal  # one of q*, -q*: w >= 0
        self.scheduling = scheduling

    @property
    def attractor(self):
        """The goal pose ``[p*, q*]``, shape (7,)."""
        return np.concatenate([self.position.attractor, self.goal_quaternion])

    def tangent(self, quaternions):
        """``u = Log(q*^-1 q)`` of rows ``quaternions``, shape (n, 3)."""
        return chart_log(self.goal_quaternion, quaternions)

    def twist(self, positions, quaternions):
        """Linear and angular velocity (world frame) at rows of poses, shape (n, 6)."""
        return pose_twist(positions, quaternions, self.goal_quaternion,
                          self.position.velocity, self.orientation.velocity, self.scheduling)

    def angular_velocity(self, positions, quaternions):
        """The angular velocity (world frame) at rows of poses, shape (n, 3)."""
        return orientation_twist(positions, quaternions, self.goal_quaternion,
                                 self.orientation.velocity, self.scheduling)

    def twist_at(self, pose):
        """The twist at one pose ``[p, q]`` of shape (7,), without validation.

        The control loop's path (Python floats for the rotations), equal to
        :meth:`twist` of one row to rounding.
        """
        p = pose[:3]
        goal = self.__dict__.get("_goal_floats")
        if goal is None or goal[1] is not self.goal_quaternion:
            goal = self._goal_floats = (tuple(map(float, self.goal_quaternion)),
                                        self.goal_quaternion)
        u = np.array(relative_log_one(goal[0], pose[3:]))
        alpha = p if self.scheduling == "position" else np.concatenate([u, p])
        u_dot = self.orientation.velocity_at(u, alpha)
        omega = spatial_velocity_one(goal[0], u, u_dot)
        return np.concatenate([self.position.velocity_at(p), omega])

    def lyapunov_value(self, positions, quaternions):
        """``V = V_p(p) + u^T Q u``, the certificate of the pose, shape (n,)."""
        u = self.tangent(quaternions)
        Q = self.orientation.lyapunov_matrix
        return self.position.lyapunov_value(positions) + np.einsum("ni,ij,nj->n", u, Q, u)

    def margin(self):
        """The smaller of the two systems' dimensionless certified margins."""
        return min(self.position.margin(), self.orientation.margin())

    def certified_angle(self):
        """Every start whose angle to the goal is below this converges (radians).

        ``pi sqrt(lambda_min(Q) / lambda_max(Q))``: the largest ball of ``u``
        inside the largest sublevel set of ``u^T Q u`` that the chart holds
        (``pi`` itself for ``Q = I``: every rotation but those by ``pi``).
        """
        eig = np.linalg.eigvalsh(self.orientation.lyapunov_matrix)
        return float(np.pi * np.sqrt(eig[0] / eig[-1]))

    def step(self, positions, quaternions, dt, method="euler"):
        """One integration step of many poses; the orientation stays on the group.

        ``"euler"``: ``p + dt v`` and ``Exp(dt omega) q``. ``"rk4"``: the
        classical fourth-order scheme in the chart ``q(t) = Exp(theta(t)) q``
        around the current orientation (Munthe-Kaas), whose ``theta_dot =
        J_l(theta)^-1 omega``; the new orientation is again ``Exp(theta) q``,
        a unit quaternion to rounding.
        """
        if method == "euler":
            twist = self.twist(positions, quaternions)
            q_next = quaternion_multiply(rotation_exp(dt * twist[:, 3:]), quaternions)
            return positions + dt * twist[:, :3], q_next

        def stage(dp, theta):
            twist = self.twist(positions + dp,
                               quaternion_multiply(rotation_exp(theta), quaternions))
            return twist[:, :3], np.einsum("nij,nj->ni", left_jacobian_inverse(theta),
                                           twist[:, 3:])

        zero = np.zeros_like(positions)
        k1 = stage(zero, zero)
        k2 = stage(0.5 * dt * k1[0], 0.5 * dt * k1[1])
        k3 = stage(0.5 * dt * k2[0], 0.5 * dt * k2[1])
        k4 = stage(dt * k3[0], dt * k3[1])
        dp, theta = ((dt / 6) * (a + 2 * b + 2 * c + d) for a, b, c, d in zip(k1, k2, k3, k4))
        return positions + dp, quaternion_multiply(rotation_exp(theta), quaternions)

    def rollout(self, poses, dt, n_steps, method="euler"):
        """Trajectories from rows ``poses``, shape (n_starts, n_steps + 1, 7).

        Quaternions are kept in the hemisphere of the previous step (a
        continuous path) and renormalized every step.
        """
        p, q = poses[:, :3].copy(), poses[:, 3:] / np.linalg.norm(poses[:, 3:], axis=1,
                                                                   keepdims=True)
        out = np.empty((poses.shape[0], n_steps + 1, 7))
        out[:, 0, :3], out[:, 0, 3:] = p, q
        for k in range(1, n_steps + 1):
            p, q_next = self.step(p, q, dt, method)
            q_next /= np.linalg.norm(q_next, axis=1, keepdims=True)
            q = np.where(np.sum(q_next * q, axis=1, keepdims=True) < 0, -q_next, q_next)
            out[:, k, :3], out[:, k, 3:] = p, q
        return out

    def fitted_arrays(self):
        """The estimator's ``*_`` attributes (names without the underscore)."""
        return dict(attractor=self.attractor, goal_quaternion=self.goal_quaternion)
