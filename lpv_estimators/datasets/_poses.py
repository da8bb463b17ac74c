"""Pose task sequences: chained LASA shapes with an orientation channel."""

import numpy as np
from scipy.spatial.transform import Rotation
from sklearn.utils import Bunch, check_random_state

from ._sequences import make_lasa_sequence

__all__ = ["make_lasa_pose_sequence"]

#: the default goal orientations (rotation vectors, radians), one per subtask in turn
GOAL_ROTATIONS = np.array([[0.0, 0.0, 1.2], [0.9, 0.0, 0.3], [0.0, -1.0, -0.4],
                           [-0.6, 0.6, 0.0]])


def make_lasa_pose_sequence(shapes, *, goal_rotations=None, start_spread=0.5,
                            random_state=None, **sequence_options):
    """Chain real LASA shapes into pose demonstrations of a task sequence.

    The positions are :func:`make_lasa_sequence`'s, in the plane ``z = 0``
    (mm). Subtask ``k`` also turns the tool to its goal orientation ``R_k``:
    along each segment the orientation moves from where the segment starts
    (the previous goal orientation; for a demonstration's first segment a
    start orientation drawn up to ``start_spread`` radians from ``R_0``, or
    from the last goal's in a periodic task, which starts there) to
    ``R_k`` by the rotation about one fixed axis, its angle in proportion to
    the path already travelled in the segment, so that the segment arrives at
    its goal pose. The angular velocities (world frame) are exact for the
    positions' path without noise; with ``position_noise`` the angle follows
    the noisy path's length while the angular velocity follows the speed, so
    differentiate the poses (:func:`~lpv_estimators.pose_velocities`) for
    twists that agree with them.

    Parameters
    ----------
    shapes : sequence of str
        LASA shape names, one per subtask.
    goal_rotations : array-like of shape (n_subtasks, 3), default=None
        ``R_k`` as rotation vectors (radians); None: ``GOAL_ROTATIONS`` in turn.
    start_spread : float, default=0.5
        Largest angle (radians) between a demonstration's start orientation
        and the first goal's (periodic: the last goal's); the axis is uniformly
        random.
    random_state : int, RandomState instance or None, default=None
    **sequence_options
        Passed to :func:`make_lasa_sequence` (``periodic``, ``subsample``,
        ``rate``, ``position_noise``, ``pause``, ...).

    Returns
    -------
    Bunch
        ``data`` (n_samples, 7) poses (position, unit quaternion scalar-last),
        ``target`` (n_samples, 6) twists (mm/s, rad/s), ``sequence_ids``,
        ``subtasks``, ``time``, ``attractors`` (n_subtasks, 7) the goal poses,
        ``shapes``, ``periodic``.

    Examples
    --------
    >>> from lpv_estimators.datasets import make_lasa_pose_sequence
    >>> seq = make_lasa_pose_sequence(["Angle", "CShape"], subsample=20, random_state=0)
    >>> seq.data.shape[1], seq.target.shape[1], seq.attractors.shape
    (7, 6, (2, 7))
    """
    rng = check_random_state(random_state)
    seq = make_lasa_sequence(shapes, random_state=rng, **sequence_options)
    n_sub = len(shapes)
    rotvecs = GOAL_ROTATIONS[np.arange(n_sub) % len(GOAL_ROTATIONS)] \
        if goal_rotations is None else np.asarray(goal_rotations, dtype=float)
    if rotvecs.shape != (n_sub, 3) or not np.all(np.isfinite(rotvecs)):
        raise ValueError(f"goal_rotations must be a finite array of shape ({n_sub}, 3), got "
                         f"shape {rotvecs.shape}.")
    if not (np.isfinite(start_spread) and 0 <= start_spread < np.pi):
        raise ValueError(f"start_spread must be in [0, pi), got {start_spread!r}.")
    goals = Rotation.from_rotvec(rotvecs)
    positions = np.c_[seq.data, np.zeros(len(seq.data))]
    linear = np.c_[seq.target, np.zeros(len(seq.target))]
    quats = np.empty((len(seq.data), 4))
    omega = np.empty((len(seq.data), 3))
    ids, labels = seq.sequence_ids, seq.subtasks
    new = np.r_[True, (ids[1:] != ids[:-1]) | (labels[1:] != labels[:-1])]
    bounds = np.r_[np.flatnonzero(new), len(ids)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        goal = goals[labels[a]]
        if a == 0 or ids[a] != ids[a - 1]:
            axis = rng.normal(size=3)
            turn = rng.uniform(0, start_spread) * axis / np.linalg.norm(axis)
            start = Rotation.from_rotvec(turn) * goals[n_sub - 1 if seq.periodic else 0]
        else:
            start = Rotation.from_quat(quats[a - 1])
        relative = (goal * start.inv()).as_rotvec()
        step = np.linalg.norm(np.diff(positions[a:b], axis=0), axis=1)
        length = step.sum()
        travelled = np.r_[0.0, np.cumsum(step)] / length if length > 0 else np.ones(b - a)
        quats[a:b] = (Rotation.from_rotvec(travelled[:, None] * relative) * start).as_quat()
        speed = np.linalg.norm(linear[a:b], axis=1)
        omega[a:b] = (speed / length if length > 0 else 0 * speed)[:, None] * relative
    attractors = np.hstack([np.c_[seq.attractors, np.zeros(n_sub)], goals.as_quat()])
    attractors[attractors[:, 6] < 0, 3:] *= -1
    return Bunch(data=np.hstack([positions, quats]), target=np.hstack([linear, omega]),
                 sequence_ids=ids, subtasks=labels, time=seq.time, attractors=attractors,
                 shapes=list(shapes), periodic=seq.periodic)
