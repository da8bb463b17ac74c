"""Plots of pose policies: 3-D paths with orientation frames, the angle to the goal."""

import numpy as np
from sklearn.utils import Bunch

from ..policy.rotations import quaternion_angle, rotate
from ._common import (
    _axes, _draw_attractor, _equal_3d,
)


def _pose_paths(poses):
    P = np.asarray(poses, dtype=float)
    P = P[None] if P.ndim == 2 else P
    if P.ndim != 3 or P.shape[2] != 7:
        raise ValueError("poses must be (n_paths, n_steps, 7) or (n_steps, 7): position, "
                         f"then a unit quaternion scalar-last; got shape {P.shape}.")
    return P


def plot_pose_paths(poses, *, ax=None, frame_every=25, frame_length=None, color="tab:green",
                    label=None, goal=None, linewidth=1.5):
    """3-D paths of poses, with the orientation drawn as frames along them.

    Every ``frame_every``-th pose gets its body axes x, y, z (red, green,
    blue), of length ``frame_length``.

    Parameters
    ----------
    poses : array-like of shape (n_paths, n_steps, 7) or (n_steps, 7)
        Position, then a unit quaternion (scalar-last), e.g. from
        :meth:`~lpv_estimators.PoseLPVRegressor.simulate` or demonstrations.
    ax : 3-D matplotlib Axes, default=None
        None creates them.
    frame_every : int, default=25
    frame_length : float, default=None
        In the position unit; default 6% of the paths' extent.
    color : color, default="tab:green"
    label : str, default=None
        Legend entry of the first path.
    goal : array-like of shape (7,), default=None
        A goal pose, drawn as a star and its frame.
    linewidth : float, default=1.5

    Returns
    -------
    Bunch
        ``ax``, ``lines`` (one per path), ``frames`` (Line3DCollection of
        every frame's three axes, or None), ``n_frames`` (how many frames),
        ``goal`` (PathCollection or None).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from lpv_estimators.plotting import plot_pose_paths
    >>> t = np.linspace(0, 1, 50)
    >>> poses = np.c_[t, t ** 2, 0 * t, 0 * t, 0 * t, np.sin(t / 2), np.cos(t / 2)]
    >>> out = plot_pose_paths(poses, frame_every=10)
    >>> len(out.lines), out.n_frames
    (1, 5)
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    P = _pose_paths(poses)
    ax = _axes(ax, three_d=True)
    points = P[..., :3].reshape(-1, 3)
    if goal is not None:
        goal = np.asarray(goal, dtype=float)
        points = np.vstack([points, goal[None, :3]])
    if frame_length is None:
        frame_length = 0.06 * max(float(np.ptp(points, axis=0).max()), 1e-9)
    lines = [ax.plot(*path[:, :3].T, color=color, linewidth=linewidth,
                     label=label if k == 0 else None)[0] for k, path in enumerate(P)]
    marked = P[:, ::max(int(frame_every), 1)].reshape(-1, 7)
    if goal is not None:
        marked = np.vstack([marked, goal[None]])
    frames = None
    if len(marked):
        axes = [rotate(marked[:, 3:], np.eye(3)[j]) * frame_length for j in range(3)]
        segments = [np.stack([p, p + a[i]]) for i, p in enumerate(marked[:, :3])
                    for a in axes]
        colors = ["tab:red", "tab:green", "tab:blue"] * len(marked)
        frames = Line3DCollection(segments, colors=colors, linewidths=1.0)
        ax.add_collection3d(frames)
    star = None if goal is None else _draw_attractor(ax, goal[None, :3], label="goal pose")
    _equal_3d(ax, points)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    return Bunch(ax=ax, lines=lines, frames=frames, n_frames=len(marked), goal=star)


def plot_angle_to_goal(poses, goal, *, dt=1.0, ax=None, color="tab:green", label=None):
    """The geodesic angle (degrees) between each path's orientation and the goal's, over time.

    Parameters
    ----------
    poses : array-like of shape (n_paths, n_steps, 7) or (n_steps, 7)
    goal : array-like of shape (7,) or (4,)
        The goal pose (or its quaternion, scalar-last).
    dt : float, default=1.0
        Time between samples.
    ax : matplotlib Axes, default=None
    color : color, default="tab:green"
    label : str, default=None

    Returns
    -------
    Bunch
        ``ax`` and ``lines`` (one per path).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from lpv_estimators.plotting import plot_angle_to_goal
    >>> t = np.linspace(0, 1, 50)
    >>> poses = np.c_[0 * t, 0 * t, 0 * t, 0 * t, 0 * t, np.sin(1 - t), np.cos(1 - t)]
    >>> out = plot_angle_to_goal(poses, [0, 0, 0, 1.0], dt=0.02)
    >>> round(float(out.lines[0].get_ydata()[0]), 1)      # 2 rad at the start
    114.6
    """
    P = _pose_paths(poses)
    goal = np.asarray(goal, dtype=float)[-4:]
    ax = _axes(ax)
    lines = []
    for k, path in enumerate(P):
        angle = np.degrees(quaternion_angle(goal, path[:, 3:]))
        lines.extend(ax.plot(dt * np.arange(len(path)), angle, color=color,
                             label=label if k == 0 else None))
    ax.set_xlabel("time")
    ax.set_ylabel("angle to the goal orientation (deg)")
    return Bunch(ax=ax, lines=lines)
