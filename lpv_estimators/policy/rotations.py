"""Unit quaternions and the tangent chart of the rotation group, in numpy only.

Quaternions are scalar-last, ``(x, y, z, w)``, as scipy's
``Rotation.as_quat()``; every function takes arrays of shape ``(..., 4)`` or
``(..., 3)``. ``q`` and ``-q`` are the same rotation: :func:`rotation_log`
answers in the hemisphere ``w >= 0``, so it gives a rotation vector of norm at
most ``pi`` (the angle). A rotation vector ``u`` and its exponential
``R = Exp(u)`` are related to angular velocities by the left Jacobian of
SO(3): the world-frame (spatial) angular velocity of ``Exp(u(t))`` is
``J_l(u) u_dot``.

Examples
--------
>>> import numpy as np
>>> from lpv_estimators.policy.rotations import rotation_exp, rotation_log
>>> u = np.array([0.3, -0.2, 1.0])
>>> np.allclose(rotation_log(rotation_exp(u)), u)
True
"""

import math

import numpy as np

__all__ = [
    "chart_velocity_one", "cross", "left_jacobian", "left_jacobian_inverse",
    "normalize_quaternions", "quaternion_angle", "quaternion_conjugate", "quaternion_multiply",
    "relative_log_one", "rotate", "rotation_exp", "rotation_log", "spatial_velocity_one",
]

#: below this angle the Jacobians' coefficients are their Taylor series (the
#: closed forms lose digits to cancellation there)
_SMALL_ANGLE = 1e-4


def quaternion_multiply(a, b):
    """Hamilton product ``a b`` (rotation ``b`` first, then ``a``)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quaternion_conjugate(q):
    """The inverse rotation of unit quaternions ``q``."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def normalize_quaternions(q):
    """``q / |q|`` (rows of zero norm become NaN: no rotation)."""
    q = np.asarray(q, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotation_exp(u):
    """The unit quaternion ``Exp(u)`` of rotation vectors ``u`` (angle ``|u|``)."""
    u = np.asarray(u, dtype=float)
    angle = np.linalg.norm(u, axis=-1, keepdims=True)
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    # sin(angle / 2) / angle, and its series 1/2 - angle^2 / 48 near 0
    scale = np.where(small, 0.5 - angle ** 2 / 48.0, np.sin(safe / 2) / safe)
    return np.concatenate([scale * u, np.cos(angle / 2)], axis=-1)


def rotation_log(q):
    """The rotation vector of unit quaternions ``q``, of norm in ``[0, pi]``.

    ``q`` and ``-q`` give the same vector (the hemisphere ``w >= 0`` is used);
    at an angle of exactly ``pi`` both directions are the rotation, and the
    one of ``q``'s vector part is returned.
    """
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:] < 0, -q, q)
    vec, w = q[..., :3], q[..., 3:]
    norm = np.linalg.norm(vec, axis=-1, keepdims=True)
    small = norm < _SMALL_ANGLE * np.maximum(w, _SMALL_ANGLE)
    safe = np.where(small, 1.0, norm)
    ratio = norm / np.where(w > 0, w, 1.0)
    # 2 atan2(|v|, w) / |v|, and its series (2 / w)(1 - (|v| / w)^2 / 3) near 0
    scale = np.where(small, 2.0 / np.where(w > 0, w, 1.0) * (1 - ratio ** 2 / 3),
                     2.0 * np.arctan2(safe, w) / safe)
    return scale * vec


def cross(a, b):
    """``a x b`` of (broadcast) rows of 3-vectors: ``np.cross``'s products and differences,
    without its axis handling, which costs more than the arithmetic on a few rows."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotate(q, v):
    """Rotate vectors ``v`` by unit quaternions ``q`` (``R(q) v``)."""
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    qv, w = q[..., :3], q[..., 3:]
    t = 2.0 * cross(qv, v)
    return v + w * t + cross(qv, t)


def quaternion_angle(a, b):
    """The geodesic angle in ``[0, pi]`` between the rotations ``a`` and ``b``."""
    return np.linalg.norm(rotation_log(quaternion_multiply(quaternion_conjugate(a), b)),
                          axis=-1)


def _skew(u):
    zero = np.zeros(u.shape[:-1])
    x, y, z = np.moveaxis(u, -1, 0)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], axis=-2)


def _jacobian(u, first, second):
    u = np.asarray(u, dtype=float)
    angle = np.linalg.norm(u, axis=-1)[..., None, None]
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    K = _skew(u)
    return np.eye(3) + first(angle, safe, small) * K + second(angle, safe, small) * (K @ K)


def left_jacobian(u):
    """``J_l(u)``: maps ``u_dot`` to the spatial angular velocity of ``Exp(u)``.

    ``J_l = I + (1 - cos t) / t^2 [u]x + (t - sin t) / t^3 [u]x^2``, ``t = |u|``.
    """
    return _jacobian(
        u,
        lambda t, s, small: np.where(small, 0.5 - t ** 2 / 24, (1 - np.cos(s)) / s ** 2),
        lambda t, s, small: np.where(small, 1 / 6 - t ** 2 / 120, (s - np.sin(s)) / s ** 3))


def left_jacobian_inverse(u):
    """``J_l(u)^{-1}``, finite for every angle ``|u| < 2 pi`` (so on the whole chart).

    ``I - [u]x / 2 + (1 / t^2 - cot(t / 2) / (2 t)) [u]x^2``, ``t = |u|``.
    """
    return _jacobian(
        u,
        lambda t, s, small: np.full_like(t, -0.5),
        lambda t, s, small: np.where(
            small, 1 / 12 + t ** 2 / 720,
            1 / s ** 2 - np.cos(s / 2) / (2 * s * np.sin(s / 2))))


def relative_log_one(goal, q):
    """``Log(goal^-1 q)`` of one pair of unit quaternions, in Python floats.

    The single-pose fast path of ``rotation_log(quaternion_multiply(
    quaternion_conjugate(goal), q))`` (a control loop's; equal to it to
    rounding). Returns a tuple of 3 floats.
    """
    gx, gy, gz, gw = goal
    qx, qy, qz, qw = q
    x = gw * qx - gx * qw - gy * qz + gz * qy
    y = gw * qy + gx * qz - gy * qw - gz * qx
    z = gw * qz - gx * qy + gy * qx - gz * qw
    w = gw * qw + gx * qx + gy * qy + gz * qz
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    norm = math.sqrt(x * x + y * y + z * z)
    if norm < _SMALL_ANGLE * max(w, _SMALL_ANGLE):
        ratio = norm / w
        scale = 2.0 / w * (1 - ratio * ratio / 3)
    else:
        scale = 2.0 * math.atan2(norm, w) / norm
    return scale * x, scale * y, scale * z


def chart_velocity_one(goal, u, omega):
    """``J_l(u)^-1 R(goal)^T omega`` for one rotation vector, in Python floats.

    The single-pose fast path of ``left_jacobian_inverse(u) @ rotate(
    quaternion_conjugate(goal), omega)`` (the inverse of
    :func:`spatial_velocity_one`): ``J_l(u)^-1 w = w - u x w / 2 + c u x (u x w)``,
    ``c = 1 / t^2 - cot(t / 2) / (2 t)``. Returns a tuple of 3 floats.
    """
    gx, gy, gz, gw = goal
    ox, oy, oz = omega
    tx, ty, tz = 2 * (-gy * oz + gz * oy), 2 * (-gz * ox + gx * oz), 2 * (-gx * oy + gy * ox)
    wx, wy, wz = ox + gw * tx - gy * tz + gz * ty, oy + gw * ty - gz * tx + gx * tz, \
        oz + gw * tz - gx * ty + gy * tx
    ux, uy, uz = u
    t = math.sqrt(ux * ux + uy * uy + uz * uz)
    if t < _SMALL_ANGLE:
        c = 1 / 12 + t * t / 720
    else:
        c = 1 / (t * t) - math.cos(t / 2) / (2 * t * math.sin(t / 2))
    ax, ay, az = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    bx, by, bz = uy * az - uz * ay, uz * ax - ux * az, ux * ay - uy * ax
    return wx - 0.5 * ax + c * bx, wy - 0.5 * ay + c * by, wz - 0.5 * az + c * bz


def spatial_velocity_one(goal, u, u_dot):
    """``R(goal) J_l(u) u_dot`` for one rotation vector, in Python floats.

    The single-pose fast path of ``rotate(goal, left_jacobian(u) @ u_dot)``:
    ``J_l(u) w = w + c1 u x w + c2 u x (u x w)``. Returns an ndarray (3,).
    """
    ux, uy, uz = u
    wx, wy, wz = u_dot
    t = math.sqrt(ux * ux + uy * uy + uz * uz)
    if t < _SMALL_ANGLE:
        c1, c2 = 0.5 - t * t / 24, 1 / 6 - t * t / 120
    else:
        c1, c2 = (1 - math.cos(t)) / (t * t), (t - math.sin(t)) / (t * t * t)
    ax, ay, az = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    bx, by, bz = uy * az - uz * ay, uz * ax - ux * az, ux * ay - uy * ax
    vx, vy, vz = wx + c1 * ax + c2 * bx, wy + c1 * ay + c2 * by, wz + c1 * az + c2 * bz
    gx, gy, gz, gw = goal
    tx, ty, tz = 2 * (gy * vz - gz * vy), 2 * (gz * vx - gx * vz), 2 * (gx * vy - gy * vx)
    return np.array((vx + gw * tx + gy * tz - gz * ty, vy + gw * ty + gz * tx - gx * tz,
                     vz + gw * tz + gx * ty - gy * tx))
