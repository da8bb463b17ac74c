"""Twists from sampled poses: what a pose log gives and a pose policy is fitted on."""

from numbers import Integral, Real

import numpy as np
from scipy.signal import savgol_filter

from .._core.validation import check_sequence_ids
from ..policy.rotations import quaternion_conjugate, quaternion_multiply, rotation_log
from .validation import check_poses

__all__ = ["pose_velocities"]


def pose_velocities(X, time_or_dt, sequence_ids=None, *, window=None, polyorder=2):
    """Linear and angular velocities (world frame) of sampled poses, by finite differences.

    Within each sequence, the linear velocity is the second-order difference
    of the positions (:func:`numpy.gradient`, which takes uneven sampling) and
    the angular velocity at sample ``i`` is ``Log(q_{i+1} q_{i-1}^-1) /
    (t_{i+1} - t_{i-1})`` (one-sided at the ends): exact for a constant
    angular velocity, and indifferent to the quaternions' signs.

    Parameters
    ----------
    X : array-like of shape (n_samples, 7)
        Position, then a unit quaternion, scalar-last ``(x, y, z, w)``.
    time_or_dt : float or array-like of shape (n_samples,)
        The sampling interval, or every sample's time (increasing within
        each sequence).
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration label of each sample (contiguous, in time order); None
        is one sequence. Differences never cross from one sequence to the next.
    window : int or None, default=None
        If set, the twists are smoothed with a Savitzky-Golay filter of this
        (odd) window, sample-wise within each sequence (a sequence shorter
        than the window is smoothed with the largest odd window it holds).
    polyorder : int, default=2
        The filter's polynomial order (< ``window``).

    Returns
    -------
    ndarray of shape (n_samples, 6)
        ``[v, omega]``, in the position unit and radians per time unit.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import pose_velocities
    >>> t = np.linspace(0, 1, 11)
    >>> X = np.zeros((11, 7))
    >>> X[:, 0] = 2 * t                                     # 2 units/s along x
    >>> X[:, 5], X[:, 6] = np.sin(0.5 * t), np.cos(0.5 * t)  # 1 rad/s about z
    >>> np.round(pose_velocities(X, 0.1)[5], 6)
    array([2., 0., 0., 0., 0., 1.])
    """
    positions, quaternions = check_poses(X)
    n = positions.shape[0]
    _, starts = check_sequence_ids(sequence_ids, n)
    times = _sample_times(time_or_dt, n, starts)
    if window is not None:
        if isinstance(window, bool) or not isinstance(window, Integral) or window < 3 \
                or window % 2 == 0:
            raise ValueError(f"window must be None or an odd int >= 3, got {window!r}.")
        if isinstance(polyorder, bool) or not isinstance(polyorder, Integral) \
                or not 0 <= polyorder < window:
            raise ValueError(f"polyorder must be an int in [0, window), got {polyorder!r}.")
    out = np.empty((n, 6))
    for a, b in zip(starts[:-1], starts[1:]):
        if b - a < 2:
            raise ValueError("Every sequence needs at least 2 samples to difference; one "
                             f"has {b - a}.")
        t, q = times[a:b], quaternions[a:b]
        out[a:b, :3] = np.gradient(positions[a:b], t, axis=0)
        ahead = np.concatenate([q[1:], q[-1:]])
        behind = np.concatenate([q[:1], q[:-1]])
        span = np.concatenate([t[1:], t[-1:]]) - np.concatenate([t[:1], t[:-1]])
        out[a:b, 3:] = rotation_log(
            quaternion_multiply(ahead, quaternion_conjugate(behind))) / span[:, None]
        if window is not None:
            length = min(window, b - a if (b - a) % 2 else b - a - 1)
            if length > polyorder:
                out[a:b] = savgol_filter(out[a:b], length, polyorder, axis=0, mode="interp")
    return out


def _sample_times(time_or_dt, n, starts):
    if isinstance(time_or_dt, Real) and not isinstance(time_or_dt, bool):
        dt = float(time_or_dt)
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a positive finite float, got {time_or_dt!r}.")
        index = np.arange(n) - np.repeat(starts[:-1], np.diff(starts))
        return index * dt
    times = np.asarray(time_or_dt, dtype=float)
    if times.shape != (n,):
        raise ValueError(f"time_or_dt must be a float (the sampling interval) or one time "
                         f"per sample, shape ({n},); got shape {times.shape}.")
    if not np.all(np.isfinite(times)):
        raise ValueError("The sample times contain NaN or infinity.")
    steps = np.diff(times)
    inside = np.ones(n - 1, dtype=bool)
    inside[starts[1:-1] - 1] = False  # the step from one sequence to the next
    if np.any(steps[inside] <= 0):
        raise ValueError("The sample times must increase strictly within every sequence.")
    return times
