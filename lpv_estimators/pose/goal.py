"""The goal orientation: where the demonstrations come to rest, averaged on the rotation group."""

import numpy as np

__all__ = ["mean_orientation", "rest_orientation"]

#: without sequence ids, the goal orientation is averaged over this fraction of the
#: samples, those nearest the learned goal position
NEAREST_FRACTION = 0.02


def mean_orientation(quaternions, weights=None):
    """The weighted mean rotation of unit quaternions (signs do not matter).

    The unit eigenvector of the largest eigenvalue of ``sum_i w_i q_i q_i^T``
    (Markley et al. 2007): the rotation that minimizes the weighted sum of
    squared chordal distances; ``q`` and ``-q`` contribute alike. Returned in
    the hemisphere ``w >= 0``.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.pose.goal import mean_orientation
    >>> q = np.array([[0, 0, 0, 1.0], [0, 0, 0, -1.0]])    # one rotation, both signs
    >>> mean_orientation(q)
    array([0., 0., 0., 1.])
    """
    q = np.asarray(quaternions, dtype=float)
    w = np.ones(len(q)) if weights is None else np.asarray(weights, dtype=float)
    M = np.einsum("n,ni,nj->ij", w, q, q)
    mean = np.linalg.eigh(M)[1][:, -1]
    return mean if mean[3] >= 0 else -mean


def rest_orientation(positions, quaternions, goal_position, demo_ends=None):
    """The goal orientation learned from the data.

    With the demonstrations' ends known (``demo_ends``, sample indices), the
    mean of their last orientations; otherwise the mean orientation of the
    ``NEAREST_FRACTION`` of samples nearest the learned goal position (at
    least 3), which is where the demonstrations end.
    """
    if demo_ends is not None and len(demo_ends) > 0:
        return mean_orientation(quaternions[demo_ends])
    distance = np.linalg.norm(positions - goal_position, axis=1)
    k = min(len(distance), max(3, int(np.ceil(NEAREST_FRACTION * len(distance)))))
    return mean_orientation(quaternions[np.argsort(distance)[:k]])
