"""Where one subtask hands over to the next: slow regions the demonstrations share.

A goal-directed subtask slows down as it arrives at its attractor, and the
next one starts from there, so a hand-over is a *slow region* of a
demonstration, at a place every demonstration passes. Recorded data never
rest exactly (the sampling clock misses the instant of rest, velocities are
differentiated from noisy positions, a person pauses for some time or not
at all), so the slow regions are found on the speed of the *smoothed
velocity* (a moving average over a fixed fraction of a subtask's duration:
noise averages out, rests and sharp turns of direction both lower it), and a
place counts only where at least half of the demonstrations slow down
there (single linkage of their slowest points, within ``radius`` times the
RMS spread of the positions: wide enough for gaps of a few mm between a
segment's end and the next one's start).
"""

from dataclasses import dataclass

import numpy as np
import scipy.cluster.hierarchy
from scipy.ndimage import uniform_filter1d

__all__ = ["Place", "find_places", "find_stops", "handover_cuts", "smoothed_speed"]

SMOOTHING = 1 / 16  # moving-average width, as a fraction of a subtask's samples
MIN_SEPARATION = 1 / 8  # two slow points of a demo, as a fraction of a subtask
CANDIDATE_DEPTH = 0.7  # slow: below this fraction of the demonstration's median speed


def smoothed_speed(velocity, width):
    """Speed of the moving average (``width`` samples) of the velocity vectors."""
    return np.linalg.norm(uniform_filter1d(velocity, size=max(1, int(width)), axis=0,
                                           mode="nearest"), axis=1)


def find_stops(speed, gap, depth=0.1):
    """Indices of the slow points of one demonstration, slowest first.

    Candidates are the samples slower than ``depth`` times the median
    speed, taken slowest first and at least ``gap`` samples apart (and from
    both ends): one index per slow region.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators._handovers import find_stops
    >>> speed = np.ones(100)
    >>> speed[[30, 31, 32, 70]] = [0.2, 0.05, 0.2, 0.0]
    >>> find_stops(speed, gap=10)
    [70, 31]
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


@dataclass
class Place:
    """A place where demonstrations slow down.

    ``support``: fraction of the demonstrations slowing down there;
    ``depth``: median speed at those points over each demonstration's median
    speed; ``centre``: median position; ``samples``: indices (into the
    data) of every slow point there.
    """

    support: float
    depth: float
    centre: np.ndarray
    samples: np.ndarray


def _slow_points(state, velocity, starts, n_subtasks, depth):
    """Slow points of every demonstration: (sample index, demo, depth)."""
    points = []
    for d, (lo, hi) in enumerate(zip(starts[:-1], starts[1:])):
        T = hi - lo
        speed = smoothed_speed(velocity[lo:hi], SMOOTHING * T / n_subtasks)
        median = np.median(speed) or 1.0
        gap = max(2, int(MIN_SEPARATION * T / n_subtasks))
        points += [(lo + c, d, speed[c] / median) for c in find_stops(speed, gap, depth)]
    return points


def find_places(state, velocity, starts, n_subtasks, *, depth=CANDIDATE_DEPTH, radius=0.25,
                extra=()):
    """Places where the demonstrations slow down, slowest first.

    Parameters
    ----------
    state, velocity : ndarrays of shape (n_samples, n_state)
    starts : ndarray of int
        First sample of every demonstration, then ``n_samples``.
    n_subtasks : float
        Expected subtask visits per demonstration over the number of cycles
        (sets the smoothing width, ``SMOOTHING / n_subtasks`` of a
        demonstration, and the minimum distance between two slow points of a
        demonstration, ``MIN_SEPARATION / n_subtasks``); a rough value is
        enough.
    depth : float
        Slow points are below ``depth`` times their demonstration's median
        (smoothed) speed.
    radius : float
        Slow points closer than ``radius`` times the RMS spread of the
        positions are one place.
    extra : sequence of (index, demo)
        More points pooled with the slow points at depth 0 (e.g. the
        demonstrations' last samples).

    Returns
    -------
    list of Place
        Sorted by decreasing support, then increasing depth.
    """
    points = _slow_points(state, velocity, starts, n_subtasks, depth)
    points += [(i, d, 0.0) for i, d in extra]
    if not points:
        return []
    index = np.array([p[0] for p in points])
    owner = np.array([p[1] for p in points])
    slowness = np.array([p[2] for p in points])
    if len(points) == 1:
        groups = np.ones(1, dtype=int)
    else:
        spread = np.sqrt(np.mean(np.var(state, axis=0))) or 1.0
        tree = scipy.cluster.hierarchy.linkage(state[index] / spread, method="average")
        groups = scipy.cluster.hierarchy.fcluster(tree, radius, criterion="distance")
    n_demos = len(starts) - 1
    places = []
    for g in np.unique(groups):
        member = groups == g
        places.append(Place(len(set(owner[member])) / n_demos, float(np.median(slowness[member])),
                            np.median(state[index[member]], axis=0), np.sort(index[member])))
    return sorted(places, key=lambda p: (-p.support, p.depth))


def handover_cuts(state, velocity, starts, n_subtasks, topology):
    """Hand-over places and where each demonstration leaves them.

    The hand-overs are the ``n_subtasks`` (periodic) or ``n_subtasks - 1``
    (left-to-right) slowest places that at least half of the demonstrations
    share, the demonstrations' last samples pooled in at speed 0 (a periodic
    demonstration ends at an attractor; a left-to-right one at the last
    attractor, which is then no hand-over). A slow region ends a subtask: the cut follows the slowest point
    of each region over the rest of it (samples slower than a quarter of
    the way from that point's speed to the median speed, e.g. a pause).

    Returns
    -------
    places : list of Place
        The hand-over places, slowest first, or ``[]`` when fewer are found
        than needed.
    cuts : list of list of (int, int)
        Per demonstration, ``(first sample of the next piece, place index)``
        in time order.
    """
    n_needed = n_subtasks if topology == "periodic" else n_subtasks - 1
    ends = starts[1:] - 1
    places = find_places(state, velocity, starts, n_subtasks,
                         extra=[(i, d) for d, i in enumerate(ends)])
    shared = sorted((p for p in places if p.support >= 0.5), key=lambda p: p.depth)
    if topology == "left-to-right":  # where the demonstrations end is no hand-over
        shared = [p for p in shared if np.isin(p.samples, ends).sum() < 0.5 * len(ends)]
    chosen = shared[:n_needed] if len(shared) >= n_needed else []
    cuts = [[] for _ in range(len(starts) - 1)]
    for k, place in enumerate(chosen):
        for i in place.samples[~np.isin(place.samples, ends)]:
            d = int(np.searchsorted(starts, i, side="right") - 1)
            cuts[d].append((_end_of_slow_region(velocity, starts, d, i, n_subtasks), k))
    return chosen, [sorted(c) for c in cuts]


def _end_of_slow_region(velocity, starts, d, i, n_subtasks):
    lo, hi = starts[d], starts[d + 1]
    T = hi - lo
    speed = smoothed_speed(velocity[lo:hi], SMOOTHING * T / n_subtasks)
    level = speed[i - lo] + 0.25 * (np.median(speed) - speed[i - lo])
    j = i - lo
    limit = min(T - 1, j + int(T / n_subtasks / 2))
    while j < limit and speed[j + 1] < level:
        j += 1
    return lo + j + 1
