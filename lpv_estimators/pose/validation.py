"""Input checks of pose data: positions and unit quaternions, twists."""

import numpy as np
from sklearn.utils.validation import check_array

from .._core.threads import sklearn_lock
from .._core.validation import check_dynamics_data
from ..policy.rotations import normalize_quaternions

__all__ = ["QUATERNION_NORM_TOL", "check_goal_pose", "check_pose_data", "check_position_motion",
           "check_poses", "split_poses"]

#: a quaternion whose norm is farther from 1 than this is refused, not renormalized
#: (float32 logs round to about 1e-7; a larger error is a wrong column order or units)
QUATERNION_NORM_TOL = 1e-3


def _unit(quaternions, what):
    norms = np.linalg.norm(quaternions, axis=-1)
    bad = np.abs(norms - 1) > QUATERNION_NORM_TOL
    if np.any(bad):
        i = int(np.flatnonzero(np.atleast_1d(bad))[0])
        raise ValueError(
            f"{what} must hold unit quaternions, scalar-last (x, y, z, w), in columns 3-6; "
            f"{int(np.sum(bad))} have a norm farther than {QUATERNION_NORM_TOL} from 1 "
            f"(the first: {np.atleast_1d(norms)[i]:.6g}).")
    return normalize_quaternions(quaternions)


def check_poses(X, *, name="X"):
    """Validate rows of poses ``[p (3), q (4)]``; return positions and unit quaternions."""
    with sklearn_lock():
        X = check_array(X, dtype=np.float64, input_name=name)
    return split_poses(X, name=name)


def split_poses(X, *, name="X"):
    """Positions and unit quaternions of a validated 2-D float array of poses."""
    if X.shape[1] != 7:
        raise ValueError(f"{name} must have 7 columns (position, then a unit quaternion "
                         f"scalar-last), got n_features = {X.shape[1]}.")
    return X[:, :3], _unit(X[:, 3:], name)


def check_pose_data(estimator, X, y):
    """Validate poses ``X`` and twists ``y`` for ``fit``: ``(positions, quaternions, y)``.

    Refuses ``y`` without 6 columns (linear, then angular velocity).
    """
    X, Y, y_1d = check_dynamics_data(estimator, X, y, min_samples=2)
    positions, quaternions = split_poses(X)
    if y_1d or Y.shape[1] != 6:
        raise ValueError(f"y must have 6 columns (linear, then angular velocity), got "
                         f"shape {np.shape(y)}.")
    return positions, quaternions, Y


def check_position_motion(Y):
    """Refuse twists whose linear velocities are all zero: no position motion to learn."""
    if not np.any(Y[:, :3]):
        raise ValueError("The linear velocities in y are all zero: there is no position "
                         "motion to learn.")


def check_goal_pose(attractor):
    """Validate a given goal pose ``[p*, q*]`` of shape (7,)."""
    if isinstance(attractor, (str, bytes)):
        raise TypeError("attractor must be None or an array of 7 floats (a pose).")
    try:
        goal = np.asarray(attractor, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError("attractor must be None or an array of 7 floats (a pose).") from None
    if goal.shape != (7,):
        raise ValueError(f"attractor must be a pose of shape (7,): position, then a unit "
                         f"quaternion scalar-last; got shape {goal.shape}.")
    if not np.all(np.isfinite(goal)):
        raise ValueError("attractor contains NaN or infinity.")
    return goal[:3], _unit(goal[3:], "attractor")
