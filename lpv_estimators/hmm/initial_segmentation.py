"""Where a Baum-Welch run starts: the initial segmentation of the demonstrations.

:func:`initial_labels` gives every sample its first subtask, as
``init_params`` asks: equal-length parts (:func:`_equal_parts`), the
hand-overs (:func:`handover_labels`: each piece labelled by where it goes)
or k-means clusters, both numbered in the order the demonstrations visit
them (:func:`order_clusters`). A hand-over :class:`Segmentation` also says
where subtasks end (:func:`piece_ends`), and :func:`attractor_prior` turns
those ends into a prior of each attractor. Apart from the run
(:mod:`~lpv_estimators.hmm.em`), which fits its first model on these labels:
they depend on the data and the restart only.
"""

from typing import NamedTuple, Optional

import numpy as np

from .._core.em import kmeans_labels
from .handovers import handover_cuts

__all__ = [
    "Segmentation", "attractor_prior", "handover_labels", "initial_labels", "order_clusters",
    "piece_ends",
]


class Segmentation(NamedTuple):
    """An initial segmentation: the labels, and where subtasks are known to end."""

    labels: np.ndarray
    ends: Optional[np.ndarray] = None


def handover_labels(state, velocity, starts, S, topology, rng, run):
    """Initial labels from the hand-overs (:func:`~lpv_estimators.hmm.handovers.handover_cuts`).

    Each demonstration is cut where it leaves a hand-over place, and each
    piece is labelled by where it goes: the place it ends at (its
    subtask's attractor), or for the last piece the last subtask
    (left-to-right) or the place nearest to its end (periodic). Labelling by
    destination keeps a missed or extra slow point local to one piece. The
    places are then numbered in the order the demonstrations visit them.
    Restarts (``run > 0``) jitter the cuts. Without enough shared slow
    places, equal-length parts.

    Returns
    -------
    Segmentation
        ``ends`` marks the pieces' last samples, where their subtasks end
        (None for the equal-parts fallback).
    """
    places, cuts = handover_cuts(state, velocity, starts, S, topology)
    if not places:
        return Segmentation(_equal_parts(starts, S, None))
    centres = np.array([p.centre for p in places])
    raw = np.empty(len(state), dtype=int)
    for (lo, hi), demo_cuts in zip(zip(starts[:-1], starts[1:]), cuts):
        T = hi - lo
        jitter = max(1, T // (16 * S))
        bounds, dest = [lo], []
        for c, k in demo_cuts:
            if run > 0:
                c = int(np.clip(c + rng.randint(-jitter, jitter + 1), lo + 1, hi - 1))
            if c > bounds[-1]:
                bounds.append(c)
                dest.append(k)
        last = np.argmin(np.sum((centres - state[hi - 1]) ** 2, axis=1))
        dest.append(len(places) if topology == "left-to-right" else last)
        bounds.append(hi)
        raw[lo:hi] = np.repeat(dest, np.diff(bounds))
    labels = order_clusters(raw, starts, S, topology)
    return Segmentation(labels, piece_ends(labels, starts))


def order_clusters(raw, starts, S, topology):
    """Relabel k-means clusters in the order the demonstrations visit them."""
    N = len(raw)
    rel = np.empty(N)
    for lo, hi in zip(starts[:-1], starts[1:]):
        rel[lo:hi] = np.linspace(0.0, 1.0, hi - lo)
    if topology == "left-to-right":
        centre = np.array([rel[raw == k].mean() if np.any(raw == k) else 2.0
                           for k in range(S)])
        order = np.argsort(centre)
    else:
        counts = np.zeros((S, S))
        for lo, hi in zip(starts[:-1], starts[1:]):
            r = raw[lo:hi]
            ch = np.flatnonzero(r[1:] != r[:-1])
            np.add.at(counts, (r[ch], r[ch + 1]), 1.0)
        first = np.bincount(raw[starts[:-1]], minlength=S).argmax()
        order = [first]
        while len(order) < S:
            row = counts[order[-1]].copy()
            row[order] = -1.0
            order.append(int(np.argmax(row)))
        order = np.array(order)
    relabel = np.empty(S, dtype=int)
    relabel[order] = np.arange(S)
    return relabel[raw]


def _equal_parts(starts, S, rng):
    """Each demonstration in ``S`` equal-length parts (random lengths with an ``rng``)."""
    labels = np.empty(starts[-1], dtype=int)
    for lo, hi in zip(starts[:-1], starts[1:]):
        T = hi - lo
        cuts = np.arange(1, S) / S
        if rng is not None:
            cuts = np.sort(np.cumsum(rng.dirichlet(np.full(S, 5.0)))[:-1])
        bounds = np.concatenate([[0], np.round(cuts * T).astype(int), [T]])
        labels[lo:hi] = np.repeat(np.arange(S), np.diff(bounds))
    return labels


def initial_labels(alpha, state, velocity, starts, settings, rng, run):
    """Initial subtask of every sample: equal parts, hand-overs or ordered k-means.

    Restarts (``run > 0``) jitter the split points / reseed k-means.

    Returns
    -------
    Segmentation
    """
    S, topology = settings.n_subtasks, settings.topology
    if settings.init_params == "speed":
        return handover_labels(state, velocity, starts, S, topology, rng, run)
    if settings.init_params == "uniform":
        return Segmentation(_equal_parts(starts, S, rng if run > 0 else None))
    return Segmentation(order_clusters(kmeans_labels(alpha, S, rng), starts, S, topology))


def piece_ends(labels, starts):
    """Last sample of every run of equal labels in every sequence."""
    last = np.r_[labels[1:] != labels[:-1], True]
    last[starts[1:-1] - 1] = True
    return last


def attractor_prior(state, at_end, resolution):
    """Gaussian prior of a subtask's attractor where its initial pieces end.

    A subtask ends at its attractor (eq. 18), so where the hand-over
    segmentation's pieces of it end is direct evidence of where the
    attractor is, up to how the ends scatter and to the sampling
    resolution (the attractor lies within about a step of a piece's last
    sample; a recording misses the instant of arrival)::

        xi*  ~  N(m, (cov(ends) + r^2 / n_state I) / n),

    ``m`` the mean of the ``n`` ends, ``r`` the RMS step into them
    (:func:`~lpv_estimators.hmm.termination.arrival_step`; 0 where the
    pieces end at rest, which then pins the place). A fixed prior:
    Baum-Welch then maximizes the posterior (MAP-EM), whose iterations
    increase it monotonically as plain EM's do the likelihood.

    Parameters
    ----------
    state : ndarray of shape (n_samples, n_state)
    at_end : ndarray of bool, shape (n_samples,)
        The last samples of the subtask's pieces.
    resolution : float
        ``r`` (standardized units).

    Returns
    -------
    (H, g) : the penalty ``xi*^T H xi* / 2 + g^T xi*`` (minus the log prior,
        up to a constant).
    """
    ends = state[at_end]
    n, dim = ends.shape
    spread = np.cov(ends.T, bias=True).reshape(dim, dim) if n > 1 else 0.0
    cov = spread + (resolution ** 2 / dim + 1e-6) * np.eye(dim)
    H = n * np.linalg.inv(cov)
    return H, -H @ ends.mean(axis=0)
