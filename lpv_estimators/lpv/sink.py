"""Where LPV-EM's attractor starts: the sink of the demonstrations.

:func:`sink_point` finds the sample the demonstrations' velocities point at
(where they end) from the data alone; :func:`initial_attractor` picks the
run's starting attractor from the settings (fixed, that sink, or the mean
state). Apart from the EM run (:mod:`~lpv_estimators.lpv.em`) because the
estimator also needs the goal before any run: the warp search centres its
targets there.
"""

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["initial_attractor", "sink_point"]


def sink_point(state, velocity, n_candidates=2000, ends=None):
    """The sample where the demonstrations end: the best-aligned sink.

    Each candidate sample is scored by how well the velocities of its nearest
    samples point at it: ``sum_i v_i . u_i / sum_i |v_i|`` with ``u_i`` the
    unit vector from neighbour ``i`` to the candidate. Weighting by speed
    turns sample counts into arc length, so slow, densely sampled stretches
    (a demonstration accelerating from rest) do not look like sinks. Where
    demonstrations end every neighbour moves towards the point (score near
    1); along a path the neighbours behind approach and those ahead leave
    (near 0); at a start they leave (near -1).

    Candidates: every sample when there are at most ``n_candidates``;
    otherwise the slowest half of that budget (demonstrations slow down at
    their goal) and an even spread over the samples sorted by position.
    ``ends`` (indices of the demonstrations' last samples, when known) are
    always candidates. The samples are put in one canonical order first
    (sorted by position, then velocity), so that where samples repeat
    exactly (a quantized sensor, a pause) the neighbours tied at the k-th
    distance, and so the choice, depend on the set of samples, not on their
    order.
    """
    n_samples = state.shape[0]
    if n_samples < 3:
        return state.mean(axis=0)
    canonical = np.lexsort(tuple(velocity.T[::-1]) + tuple(state.T[::-1]))
    state, velocity = state[canonical], velocity[canonical]
    if ends is not None:
        ends = np.argsort(canonical)[np.asarray(ends, dtype=int)]
    k = min(n_samples - 1, max(5, min(n_samples // 100, 500)))  # 1% of the samples, <= 500
    if n_samples <= n_candidates:
        candidates = np.arange(n_samples)
    else:
        # the samples are sorted by position already: a stable sort by speed breaks
        # ties by position, and an even spread of indices is one over the positions
        by_speed = np.argsort(np.linalg.norm(velocity, axis=1), kind="stable")
        half = n_candidates // 2
        spread = np.linspace(0, n_samples - 1, half).astype(int)
        candidates = np.union1d(by_speed[:half], spread)
    if ends is not None:
        candidates = np.union1d(candidates, ends)
    points = state[candidates]
    # exact neighbours (a k-d tree, in this thread: no joblib, no scikit-learn lock)
    dist, idx = cKDTree(state).query(points, k=k + 1)
    towards = points[:, None, :] - state[idx]  # neighbour -> candidate
    v = velocity[idx]
    valid = dist > 0
    along = np.where(valid, np.einsum("ijk,ijk->ij", towards, v) / np.where(valid, dist, 1.0),
                     0.0)
    speed = np.where(valid, np.sqrt(np.einsum("ijk,ijk->ij", v, v)), 0.0).sum(axis=1)
    score = np.where(speed > 0, along.sum(axis=1) / np.where(speed > 0, speed, 1.0), -np.inf)
    if not np.any(np.isfinite(score)):
        return state.mean(axis=0)
    return state[candidates[int(np.argmax(score))]].copy()


def initial_attractor(state, velocity, settings):
    """The attractor EM starts from: fixed, the sink point, or the mean state."""
    if settings.fixed_attractor is not None:
        return np.asarray(settings.fixed_attractor, dtype=float)
    if settings.attractor_init == "sink" and velocity is not None:
        return sink_point(state, velocity, ends=settings.demo_ends)
    return state.mean(axis=0)
