"""The number of subtasks the demonstrations' shared slow places imply.

A goal-directed subtask slows down as it arrives at its attractor, so the
places where the demonstrations slow down are the subtasks' attractors
(:mod:`lpv_estimators.hmm.handovers`). The likelihood cannot
count them: on trajectories it keeps rising with the number of subtasks (more
states in sequence describe a path better, even with the total number of
components fixed; see the user guide's "Choosing the number of subtasks").
"""

import numpy as np
from sklearn.utils.validation import check_array

from .handovers import MIN_SEPARATION, find_places, meeting_point, place_visits, visit_window
from .._core.threads import sklearn_lock
from .._core.validation import check_sequence_ids

__all__ = ["estimate_n_subtasks"]

COUNT_DEPTH = 0.85  # a place counts below this score: depth + MISS_WEIGHT * miss / spread
MISS_WEIGHT = 40.0  # how much the demonstrations' miss of a common point counts
MERGE = 0.1  # meeting points closer than this (times the spread) are one attractor
# a stop: this slow (a place visited once counts only then). 0.1 sat on the noise floor
# of velocities derived from positions with 0.5 mm noise (about 0.1 of the median speed
# at 20 Hz): right on 48% of such fits; 0.2 on 96-100% (see estimate_n_subtasks)
STOP_DEPTH = 0.2
REST_GAP, REST_RADIUS = 0.02, 0.2  # stops apart, and one place, as before recorded data


def estimate_n_subtasks(X, y, sequence_ids=None, *, depth=COUNT_DEPTH, min_gap=0.03,
                        radius=0.15):
    """Number of subtasks: the distinct places where the demonstrations stop or meet.

    A goal-directed subtask ends at its attractor, where every
    demonstration arrives. Two rules, the first that applies:

    1. *Stops.* The places where at least half of the demonstrations are
       slower than ``STOP_DEPTH`` (0.2) times their median speed (smoothed
       speed; inside slow regions also the raw speed, so one sample at rest
       counts), pooled with each demonstration's last sample (single linkage
       within ``REST_RADIUS`` times the RMS spread of the positions), when
       there are at least two.
    2. *Meeting points.* Otherwise (demonstrations that only slow down a
       little between subtasks): the places where at least half of them
       slow down (minima of the speed of the smoothed velocity, see
       :mod:`lpv_estimators.hmm.handovers`, at least ``min_gap`` of a
       demonstration apart, within ``radius`` times the spread), scored by
       their depth (median speed there over the median speed) plus
       ``MISS_WEIGHT`` times how far the demonstrations pass from one common
       point (the 75th percentile over the visits, over the spread); the
       places scoring below ``depth`` count, those meeting at one point
       (within ``MERGE`` times the spread, e.g. split by a gap) once.

    Left-to-right and periodic tasks alike: a periodic demonstration visits
    each attractor once per cycle. No sample needs to be exactly at rest.
    ``STOP_DEPTH`` sits above the noise floor of velocities derived from
    noisy positions (Savitzky-Golay), so that such demonstrations count as
    stopped at every hand-over, not at some. Noisier or sparser data are
    harder; how often the count is right is in the user guide, "Choosing
    the number of subtasks".

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Positions in the first ``y.shape[1]`` columns.
    y : array-like of shape (n_samples, n_state)
        Velocities.
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration of each sample (contiguous, in time order); None: one.
    depth : float, default=0.85
        Score below which a slow place counts (rule 2).
    min_gap : float, default=0.03
        Minimum distance between two slow points of one demonstration, as a
        fraction of its number of samples (the velocity is smoothed over
        half of that; rule 2).
    radius : float, default=0.15
        Slow points closer than ``radius`` times the RMS spread of the
        positions are the same place (rule 2).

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
    ends = starts[1:] - 1
    extra = [(i, d) for d, i in enumerate(ends)]
    # demonstrations that rest between subtasks: the places where they rest
    rests = find_places(state, Y, starts, MIN_SEPARATION / REST_GAP, depth=STOP_DEPTH,
                        radius=REST_RADIUS, extra=extra, raw=True)
    n_rests = sum(p.support >= 0.5 for p in rests)
    if n_rests > 1:
        return n_rests
    # otherwise the slow places the demonstrations meet at
    n_visits = MIN_SEPARATION / min_gap
    spread = np.sqrt(np.mean(np.var(state, axis=0))) or 1.0
    speed = np.linalg.norm(Y, axis=1)
    points = []
    for place in find_places(state, Y, starts, n_visits, radius=radius, raw=True,
                             extra=extra):
        if place.support < 0.5:
            continue
        windows = [visit_window(starts, d, i, n_visits)
                   for d, i in place_visits(place, starts, ends)]
        windows += [(i, i + 1) for i in place.samples if i in ends]
        point, miss = meeting_point(state, speed, windows)
        if len(windows) < 2:  # one visit: no meeting to measure, only a stop counts
            miss = np.inf if place.slowness.min() >= STOP_DEPTH else 0.0
        if place.depth + MISS_WEIGHT * miss / spread < depth:
            points.append(point)
    # places whose meeting points coincide are one attractor (e.g. split by a gap)
    distinct = []
    for point in points:
        if all(np.linalg.norm(point - q) >= MERGE * spread for q in distinct):
            distinct.append(point)
    return max(1, len(distinct))
