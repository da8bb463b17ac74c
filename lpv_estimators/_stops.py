"""The number of subtasks the demonstrations' shared slow places imply.

A goal-directed subtask slows down as it arrives at its attractor, so the
places where the demonstrations slow down are the subtasks' attractors
(:mod:`._handovers`). The likelihood cannot
count them: on trajectories it keeps rising with the number of subtasks (more
states in sequence describe a path better, even with the total number of
components fixed; see the user guide's "Choosing the number of subtasks").
"""

import numpy as np
from sklearn.utils.validation import check_array

from ._handovers import CANDIDATE_DEPTH, MIN_SEPARATION, find_places
from ._validation import check_sequence_ids

__all__ = ["estimate_n_subtasks"]

COUNT_DEPTH = 0.45  # a place counts where the demonstrations slow below this


def estimate_n_subtasks(X, y, sequence_ids=None, *, depth=COUNT_DEPTH, min_gap=0.03,
                        radius=0.25):
    """Number of subtasks: the distinct places where the demonstrations slow down.

    The slow regions of each demonstration (minima of the speed of its
    smoothed velocity, see :mod:`lpv_estimators._handovers`, at least
    ``min_gap`` of its length apart) and its last sample are pooled; slow
    points closer than ``radius`` times the RMS spread of the positions are
    one place (average linkage), and the places where at least half of the
    demonstrations slow down below ``depth`` times their median speed
    (median over the demonstrations) are counted. Left-to-right and periodic
    tasks alike: a periodic demonstration visits each attractor once per
    cycle. No sample needs to be at rest: recorded data (sampled at any
    phase, noisy or differentiated velocities, pauses of any length, small
    gaps between the segments) work as well.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Positions in the first ``y.shape[1]`` columns.
    y : array-like of shape (n_samples, n_state)
        Velocities.
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration of each sample (contiguous, in time order); None: one.
    depth : float, default=0.45
        A place counts where the demonstrations are slower than ``depth``
        times their median speed (the smoothed speed).
    min_gap : float, default=0.03
        Minimum distance between two slow points of one demonstration, as a
        fraction of its number of samples (the velocity is smoothed over
        half of that).
    radius : float, default=0.25
        Slow points closer than ``radius`` times the RMS spread of the
        positions are the same place.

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
    >>> rec = make_lasa_sequence(["Angle", "CShape", "Sshape"], periodic=True,
    ...                          keep_end=False, phase="random", velocity_noise=0.05,
    ...                          random_state=0)
    >>> estimate_n_subtasks(rec.data, rec.target, rec.sequence_ids)
    3
    """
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
    ends = [(i, d) for d, i in enumerate(starts[1:] - 1)]
    places = find_places(state, Y, starts, MIN_SEPARATION / min_gap,
                         depth=max(depth, CANDIDATE_DEPTH), radius=radius, extra=ends)
    return max(1, sum(p.support >= 0.5 and p.depth < depth for p in places))
