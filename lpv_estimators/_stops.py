"""Where demonstrations come to rest: stops, and the number of subtasks they imply.

A goal-directed subtask ends at rest at its attractor, so the places where
the demonstrations stop are the subtasks' attractors. The likelihood cannot
count them: on trajectories it keeps rising with the number of subtasks (more
states in sequence describe a path better, even with the total number of
components fixed; see the user guide's "Choosing the number of subtasks").
"""

import numpy as np
import scipy.cluster.hierarchy
from sklearn.utils.validation import check_array

from ._threads import sklearn_lock
from ._validation import check_sequence_ids

__all__ = ["estimate_n_subtasks", "find_stops"]


def find_stops(speed, gap, depth=0.1):
    """Indices of the stops of one demonstration, deepest first.

    Cut candidates are the samples slower than ``depth`` times the median
    speed, taken deepest first and at least ``gap`` samples apart (and from
    both ends), which keeps one index per stop: a stop is often a single
    sample at rest between a slow approach and a finite-difference spike, so
    the raw speed is used (a moving average blurs it away).
    """
    T = len(speed)
    threshold = depth * np.median(speed)
    stops = []
    for c in np.argsort(speed, kind="stable"):
        if speed[c] >= threshold:
            break
        if gap <= c <= T - gap and all(abs(c - k) >= gap for k in stops):
            stops.append(int(c))
    return stops


def estimate_n_subtasks(X, y, sequence_ids=None, *, depth=0.1, min_gap=0.02, radius=0.1):
    """Number of subtasks: the distinct places where the demonstrations stop.

    Each demonstration's stops (:func:`find_stops`, at least ``min_gap`` of
    its length apart) and its last sample are pooled; stops closer than
    ``radius`` times the RMS spread of the positions are one place (single
    linkage), and the places where at least half of the demonstrations stop
    are counted. Left-to-right and periodic tasks alike: a periodic
    demonstration visits each attractor once per cycle.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Positions in the first ``y.shape[1]`` columns.
    y : array-like of shape (n_samples, n_state)
        Velocities.
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration of each sample (contiguous, in time order); None: one.
    depth : float, default=0.1
        A stop is slower than ``depth`` times the demonstration's median speed.
    min_gap : float, default=0.02
        Minimum distance between two stops of one demonstration, as a
        fraction of its number of samples.
    radius : float, default=0.1
        Stops closer than ``radius`` times the RMS spread of the positions
        are the same place.

    Returns
    -------
    int

    Examples
    --------
    >>> from lpv_estimators import estimate_n_subtasks
    >>> from lpv_estimators.datasets import make_lasa_sequence
    >>> seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], periodic=True,
    ...                          random_state=0)
    >>> estimate_n_subtasks(seq.data, seq.target, seq.sequence_ids)
    3
    """
    with sklearn_lock():
        X = check_array(X, dtype=np.float64)
        Y = check_array(y, dtype=np.float64, ensure_2d=False)
    Y = Y.reshape(-1, 1) if Y.ndim == 1 else Y
    if Y.ndim != 2 or Y.shape[0] != X.shape[0] or Y.shape[1] > X.shape[1]:
        raise ValueError(f"y must have shape (n_samples={X.shape[0]}, n_state <= "
                         f"{X.shape[1]}), got {np.shape(y)}.")
    for value, name in ((depth, "depth"), (min_gap, "min_gap"), (radius, "radius")):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value!r}.")
    _, starts = check_sequence_ids(sequence_ids, X.shape[0])
    state = X[:, :Y.shape[1]]
    speed = np.linalg.norm(Y, axis=1)
    places, owner = [], []
    for d, (lo, hi) in enumerate(zip(starts[:-1], starts[1:])):
        gap = max(2, int(min_gap * (hi - lo)))
        for k in find_stops(speed[lo:hi], gap, depth) + [hi - lo - 1]:
            places.append(state[lo + k])
            owner.append(d)
    places, owner = np.array(places), np.array(owner)
    if len(places) == 1:
        return 1
    spread = np.sqrt(np.mean(np.var(state, axis=0))) or 1.0
    tree = scipy.cluster.hierarchy.linkage(places / spread, method="single")
    groups = scipy.cluster.hierarchy.fcluster(tree, radius, criterion="distance")
    n_demos = len(starts) - 1
    counts = [len(set(owner[groups == g])) for g in np.unique(groups)]
    return max(1, sum(c >= 0.5 * n_demos for c in counts))
