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
segment's end and the next one's start). Where exactly a visit hands over
is the place's *meeting point*, the sample that most visits pass closest
to: a subtask ends at its attractor, where every demonstration arrives,
while the slowest points only surround it.
"""

from dataclasses import dataclass

import numpy as np
import scipy.cluster.hierarchy
from scipy.ndimage import uniform_filter1d

__all__ = ["Place", "find_places", "find_stops", "handover_cuts", "meeting_point",
           "place_visits", "smoothed_speed", "visit_window"]

SMOOTHING = 1 / 16  # moving-average width, as a fraction of a subtask's samples
MIN_SEPARATION = 1 / 8  # two slow points of a demo, as a fraction of a subtask
CANDIDATE_DEPTH = 0.7  # slow: below this fraction of the demonstration's median speed
# a single sample's speed counts (``raw``) where the smoothed speed is below this many
# times the depth: a one-sample rest lies in a slow region; elsewhere a slow sample is
# noise (velocities derived from noisy positions at a high rate)
RAW_GATE = 1.5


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
    >>> from lpv_estimators.hmm.handovers import find_stops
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
    data) of every slow point there, ``slowness`` their speeds over their
    demonstration's median speed.
    """

    support: float
    depth: float
    centre: np.ndarray
    samples: np.ndarray
    slowness: np.ndarray


def _slow_points(state, velocity, starts, n_subtasks, depth, raw, skip_start):
    """Slow points of every demonstration: (sample index, demo, depth).

    ``skip_start``: leave out the slow points within two ``MIN_SEPARATION``
    of a subtask of the demonstration's first sample (the rest before it first
    moves, no hand-over).
    """
    points = []
    for d, (lo, hi) in enumerate(zip(starts[:-1], starts[1:])):
        T = hi - lo
        speed = smoothed_speed(velocity[lo:hi], SMOOTHING * T / n_subtasks)
        median = np.median(speed) or 1.0
        if raw:  # stops a single sample long too, inside slow regions only
            slow = speed < RAW_GATE * depth * median
            speed = np.where(slow, np.minimum(speed, np.linalg.norm(velocity[lo:hi], axis=1)),
                             speed)
        gap = max(2, int(MIN_SEPARATION * T / n_subtasks))
        first = 2 * gap if skip_start else 0
        points += [(lo + c, d, speed[c] / median) for c in find_stops(speed, gap, depth)
                   if c > first]
    return points


def find_places(state, velocity, starts, n_subtasks, *, depth=CANDIDATE_DEPTH, radius=0.25,
                extra=(), raw=False, skip_start=False):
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
    raw : bool
        Also take the raw speed's minima (a stop one sample long, between a
        slow approach and a finite-difference spike, which the smoothing
        averages away), where the smoothed speed is below ``RAW_GATE`` times
        ``depth`` (a slow region; elsewhere a slow sample is noise).
    skip_start : bool
        Leave out the slow points near each demonstration's start (see
        :func:`_slow_points`), so that a rest before a left-to-right
        demonstration moves cannot join a hand-over place nearby.

    Returns
    -------
    list of Place
        Sorted by decreasing support, then increasing depth.
    """
    points = _slow_points(state, velocity, starts, n_subtasks, depth, raw, skip_start)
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
        tree = scipy.cluster.hierarchy.linkage(state[index] / spread, method="single")
        groups = scipy.cluster.hierarchy.fcluster(tree, radius, criterion="distance")
    n_demos = len(starts) - 1
    places = []
    for g in np.unique(groups):
        member = groups == g
        order = np.argsort(index[member])
        places.append(Place(len(set(owner[member])) / n_demos, float(np.median(slowness[member])),
                            np.median(state[index[member]], axis=0), index[member][order],
                            slowness[member][order]))
    return sorted(places, key=lambda p: (-p.support, p.depth))


def handover_cuts(state, velocity, starts, n_subtasks, topology):
    """Hand-over places and where each demonstration leaves them.

    The hand-overs are the ``n_subtasks`` (periodic) or ``n_subtasks - 1``
    (left-to-right) slowest places that at least half of the demonstrations
    share, the demonstrations' last samples pooled in at speed 0 (a periodic
    demonstration ends at an attractor; a left-to-right one at the last
    attractor, which is then no hand-over, nor is the rest where
    left-to-right demonstrations start). Each visit of a place is cut
    once, after its sample nearest to the place's meeting point (see
    :func:`meeting_point`), within ``MIN_SEPARATION`` of a subtask of its
    slowest point.

    Returns
    -------
    places : list of Place
        The hand-over places, slowest first, or ``[]`` when fewer are found
        than needed.
    cuts : list of list of (int, int)
        Per demonstration in time order: the first sample of the next piece
        and the place's index.
    """
    n_needed = n_subtasks if topology == "periodic" else n_subtasks - 1
    ends = starts[1:] - 1
    places = find_places(state, velocity, starts, n_subtasks,
                         extra=[(i, d) for d, i in enumerate(ends)],
                         skip_start=topology == "left-to-right")
    shared = sorted((p for p in places if p.support >= 0.5), key=lambda p: p.depth)
    if topology == "left-to-right":  # where the demonstrations start or end is no hand-over
        shared = [p for p in shared if np.isin(p.samples, ends).sum() < 0.5 * len(ends)]
    chosen = shared[:n_needed] if len(shared) >= n_needed else []
    cuts = [[] for _ in range(len(starts) - 1)]
    for k, place in enumerate(chosen):
        visits = place_visits(place, starts, ends)
        if not visits:  # only demonstrations' last samples: a destination, nothing to cut
            continue
        windows = [visit_window(starts, d, i, n_subtasks) for d, i in visits]
        centre, _ = meeting_point(state, np.linalg.norm(velocity, axis=1), windows)
        for d, (a, b) in zip((d for d, _ in visits), windows):
            # the last of equally near samples: a pause at the attractor stays in the
            # arriving piece (Baum-Welch then hands it over, eq. 18; cutting at the first
            # one started Baum-Welch worse: docs/sequences.rst, "Pauses: which subtask")
            dist = np.linalg.norm(state[a:b] - centre, axis=1)
            nearest = a + int(np.flatnonzero(dist <= dist.min() * (1 + 1e-9) + 1e-12)[-1])
            cuts[d].append((nearest + 1, k))
    return chosen, [sorted(c) for c in cuts]


def place_visits(place, starts, ends):
    """(demo, slowest point) of every visit of a place: consecutive slow points of a
    demonstration there are one visit (the place's points, demonstration ends left out)."""
    demo = np.searchsorted(starts, place.samples, side="right") - 1
    out = []
    for d in np.unique(demo):
        rows = np.flatnonzero((demo == d) & ~np.isin(place.samples, ends))
        if len(rows) == 0:
            continue
        # two visits of one place are at least a subtask apart (the others in between);
        # slow points of one visit lie within an eighth of the demonstration
        idx = place.samples[rows]
        breaks = np.flatnonzero(np.diff(idx) > (starts[d + 1] - starts[d]) // 8) + 1
        for group in np.split(np.arange(len(rows)), breaks):
            best = rows[group][np.argmin(place.slowness[rows[group]])]
            out.append((int(d), int(place.samples[best])))
    return out


def visit_window(starts, d, i, n_subtasks):
    """Samples ``[first, stop)`` of demonstration ``d`` within ``MIN_SEPARATION`` of a
    subtask (``1 / n_subtasks`` of the demonstration) of its slow point ``i``."""
    lo, hi = starts[d], starts[d + 1]
    reach = max(2, int(MIN_SEPARATION * (hi - lo) / n_subtasks))
    return max(lo, i - reach), min(hi, i + reach + 1)


def meeting_point(state, speed, windows):
    """The sample (of any window) that most visits pass closest to, and how close.

    A subtask ends exactly at its attractor, so every demonstration passes
    through it; the slow points only surround it (the smoothed speed is
    lowest where a slow arrival or departure is, which can be either side).
    The point minimizes the 75th percentile, over the visits, of the
    distance from it to the visit's nearest sample (returned with it);
    ties (demonstrations that coincide) go to the slowest sample.

    Parameters
    ----------
    state : ndarray of shape (n_samples, n_state)
    speed : ndarray of shape (n_samples,)
    windows : list of (int, int)
        Sample ranges ``[first, stop)``, one per visit.
    """
    rows = np.concatenate([np.arange(a, b) for a, b in windows])
    dist = np.column_stack([
        np.min(np.linalg.norm(state[rows, None] - state[None, a:b], axis=2), axis=1)
        for a, b in windows])
    cost = np.percentile(dist, 75, axis=1)
    tied = np.flatnonzero(cost <= cost.min() + 1e-9 * (1.0 + cost.min()))
    best = rows[tied[np.argmin(speed[rows[tied]])]]
    return state[best], float(cost.min())
