"""Fitting the warp: demonstrations that approach the goal, for one quadratic V.

One quadratic Lyapunov function ``|z - z*|^2`` decreases along a path only
where the path approaches ``z*``. A demonstration that loops away from its
goal cannot be followed by such a system. The warp moves every sample
*radially* (along the ray from the goal through it) to the distance it
must have for the path to approach the goal all the way,

    r~_i = max(r_i, r~_{i+1} + slope * |x_{i+1} - x_i|),   r~_last = r_last,

the smallest non-increasing profile above the demonstration's own distance
``r_i = |x_i - x*|`` that still falls by ``slope`` per unit of path length:
where a demonstration already approaches, nothing moves. A zig-zag asks these
targets for more than bounded bumps can give (each stroke that turns away
from the goal is pushed out along its rays); there the other targets,
:func:`straightened_targets`, serve instead: every sample moved part of the way
to the straight segment from its demonstration's start to the goal, at its
fraction of the demonstration's arc length (the latent paths of
Euclideanizing Flows, Rana et al. 2020, are such segments). The warp is then
fitted greedily to either targets (:func:`fit_translation_warp`), one bump per
step, each step the best one found and kept inside its invertibility bound.

All in the estimators' dimensionless units (one scale for the state), so the
result does not depend on the data's units.
"""

from dataclasses import replace

import numpy as np

from ..policy.gaussian import cholesky_precisions
from ..policy.mixture import prepared_velocity
from ..policy.rollout import rk4_step
from ..policy.warp import STEP_BOUND, TranslationWarp
from ..metrics import dtw_distance

__all__ = ["arrival_fractions", "fit_translation_warp", "latent_rollouts", "monotone_targets",
           "path_agreement", "refine_warp", "rollout_errors", "rollout_velocity",
           "sequence_bounds", "straightened_targets"]

#: the fraction of the invertibility bound a fitted step may use (its slack: 10%)
STEP_FRACTION = 0.9
#: inverse widths tried for every step (dimensionless units: the state's RMS spread is 1)
WIDTHS = np.geomspace(0.3, 4.0, 16)
#: the largest errors whose samples are tried as the next step's centre
N_CANDIDATES = 10
#: the least distance between two candidate centres of one step (dimensionless)
SEPARATION = 0.15
#: samples the warp is fitted on (an even stride through the data above it)
MAX_FIT_SAMPLES = 1000
#: decrease of the target distance to the goal per unit path length
SLOPE = 0.05
#: a demonstration whose path through its samples is longer by more than this fraction
#: than through the means of TARGET_POINTS blocks of them is noisy: its targets are
#: computed on those means
NOISE_PATH_EXCESS = 0.02
#: points (block means) a demonstration is seen at to tell noise from its path
TARGET_POINTS = 100
#: a step that removes less than this fraction of the initial squared error ends the fit
GAIN_TOL = 1e-5
#: targets within this RMS distance of the samples (dimensionless) are met: no step is fitted
#: (the targets of demonstrations that already approach the goal differ from them by rounding)
TARGET_TOL = 1e-9
#: rollout_error compares at most this many points of every demonstration
ROLLOUT_POINTS = 60


def sequence_bounds(sequence_ids, state):
    """``(start, stop)`` of every demonstration, in sample order.

    With ``sequence_ids`` the contiguous runs of equal ids. Without, a new
    demonstration starts wherever consecutive samples are more than 20
    times the median step apart (concatenated demonstrations jump from one
    goal to the next start).
    """
    n = state.shape[0]
    if sequence_ids is not None:
        ids = np.asarray(sequence_ids)
        cuts = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    else:
        step = np.linalg.norm(np.diff(state, axis=0), axis=1)
        typical = np.median(step) if step.size else 0.0
        cuts = np.flatnonzero(step > 20.0 * typical) + 1 if typical > 0 else np.array([], int)
    edges = np.concatenate([[0], cuts, [n]]).astype(int)
    return list(zip(edges[:-1], edges[1:]))


def monotone_targets(state, bounds, goal, slope=SLOPE, n_points=TARGET_POINTS):
    """Every sample moved along its ray from ``goal`` to the approaching distance.

    A recording noisy at the scale of its samples would have its noise
    count as path length and as distance that rises and falls, and the
    targets would ask the warp to straighten the noise. So where a
    demonstration's path through its samples is more than
    ``NOISE_PATH_EXCESS`` longer than through the means of ``n_points``
    consecutive blocks of them, the profile is computed on those means and
    each sample is scaled along its ray by its block's factor, interpolated
    between block centres (1 past the last: the end stays).

    Parameters
    ----------
    state : ndarray of shape (n_samples, n)
    bounds : list of (start, stop)
        The demonstrations (:func:`sequence_bounds`).
    goal : ndarray of shape (n,)
    slope : float
        Decrease of the target distance per unit path length.
    n_points : int
        Points a noisy demonstration is seen at.

    Returns
    -------
    ndarray of shape (n_samples, n)
    """
    targets = state.copy()
    for start, stop in bounds:
        x = state[start:stop]
        coarse, centres = _block_means(x, n_points)
        noisy = _path_length(x) > (1 + NOISE_PATH_EXCESS) * _path_length(coarse)
        scale = _approach_scale(coarse if noisy else x, goal, slope)
        if noisy:
            scale = np.interp(np.arange(len(x)), centres, scale, right=1.0)
        targets[start:stop] = goal + (x - goal) * scale[:, None]
    return targets


def straightened_targets(state, bounds, goal, fraction):
    """Every sample moved ``fraction`` of the way to its demonstration's straight path.

    The straight path of a demonstration is the segment from its first
    sample to ``goal``; sample ``i`` is paired with the segment's point at
    the fraction ``s_i`` of the demonstration's arc length it has covered,
    and its target is ``x_i + fraction (x_0 + s_i (goal - x_0) - x_i)``. So
    the start stays, a demonstration straight at the goal stays, and with
    ``fraction=1`` every demonstration becomes its segment, covered at its
    own pace. A recording's noise lengthens its path about evenly, so the
    fractions, and the targets, move by about as much as the noise.

    Parameters
    ----------
    state : ndarray of shape (n_samples, n)
    bounds : list of (start, stop)
        The demonstrations (:func:`sequence_bounds`).
    goal : ndarray of shape (n,)
    fraction : float
        In ``[0, 1]``: how far each sample moves towards its straight path.

    Returns
    -------
    ndarray of shape (n_samples, n)
    """
    targets = state.copy()
    for start, stop in bounds:
        x = state[start:stop]
        straight = x[0] + _arc_fractions(x)[:, None] * (goal - x[0])
        targets[start:stop] = x + fraction * (straight - x)
    return targets


def _arc_lengths(path):
    """The length of ``path`` covered at each of its points (0 at the first)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def _arc_fractions(path):
    """The fraction of ``path``'s length covered at each of its points (0 if it has none)."""
    covered = _arc_lengths(path)
    return covered / covered[-1] if covered[-1] > 0 else np.zeros_like(covered)


def path_agreement(state, velocity, bounds, n_points=TARGET_POINTS):
    """How well the recorded velocities point along the recorded paths, in [-1, 1].

    The mean cosine between each step of a demonstration's path and the
    mean velocity at its ends, weighted by the step's length, with both
    seen at ``n_points`` block means per demonstration (so a recording's
    noise averages out). Trajectories score near 1; samples in no time
    order, or velocities unrelated to the path, near 0.
    """
    along = length = 0.0
    for start, stop in bounds:
        if stop - start < 2:
            continue
        path, _ = _block_means(state[start:stop], n_points)
        mean_velocity, _ = _block_means(velocity[start:stop], n_points)
        steps = np.diff(path, axis=0)
        ends = 0.5 * (mean_velocity[1:] + mean_velocity[:-1])
        speed = np.linalg.norm(ends, axis=1)
        moving = speed > 0
        along += np.sum(np.sum(steps * ends, axis=1)[moving] / speed[moving])
        length += np.sum(np.linalg.norm(steps, axis=1)[moving])
    return along / length if length > 0 else 0.0


def _block_means(x, n_points):
    """The means of ``min(len(x), n_points)`` consecutive blocks of rows, and their centres."""
    edges = np.linspace(0, len(x), min(len(x), n_points) + 1).astype(int)
    sizes = np.diff(edges)
    return np.add.reduceat(x, edges[:-1], axis=0) / sizes[:, None], edges[:-1] + (sizes - 1) / 2


def _path_length(path):
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def _approach_scale(path, goal, slope):
    """``r~_i / r_i`` along ``path`` (1 where it is at the goal)."""
    r = np.linalg.norm(path - goal, axis=1)
    fall = slope * np.linalg.norm(np.diff(path, axis=0), axis=1)
    # r~_i = max_{k >= i} (r_k + slope * path length from i to k): a reversed running max
    ahead = np.concatenate([np.cumsum(fall[::-1])[::-1], [0.0]])  # path from i to the end
    profile = np.maximum.accumulate((r - ahead)[::-1])[::-1] + ahead
    return np.divide(profile, r, out=np.ones_like(r), where=r > 0)


def fit_translation_warp(state, targets, n_steps, *, widths=WIDTHS,
                         n_candidates=N_CANDIDATES, separation=SEPARATION,
                         max_samples=MAX_FIT_SAMPLES, gain_tol=GAIN_TOL):
    """Greedy fit of ``Phi`` with ``Phi(state) ~ targets``, at most ``n_steps`` steps.

    Each step tries as its centre the ``n_candidates`` samples of largest
    error that are at least ``separation`` apart (so one region whose
    targets cannot all be met does not take every candidate), with every
    inverse width in ``widths``; for each pair the
    displacement is the least-squares one, shortened to ``STEP_FRACTION``
    of the step bound; the pair that lowers the squared error most is kept.
    The fit ends after ``n_steps`` steps or when a step removes less than
    ``gain_tol`` of the initial squared error; where the targets are met to
    ``TARGET_TOL`` (RMS) from the start, it has no steps.

    Parameters
    ----------
    state, targets : ndarrays of shape (n_samples, n)
    n_steps : int

    Returns
    -------
    TranslationWarp
    """
    stride = max(1, -(-state.shape[0] // max_samples))
    y = np.array(state[::stride], dtype=float)
    goal = np.asarray(targets[::stride], dtype=float)
    widths = np.asarray(widths, dtype=float)
    longest = STEP_FRACTION * STEP_BOUND / widths
    first = None
    centers, chosen_widths, displacements = [], [], []
    for _ in range(n_steps):
        error = goal - y
        squared = np.einsum("ij,ij->i", error, error)
        if first is None:
            first = squared.sum()
            if not first > TARGET_TOL ** 2 * squared.size:
                break  # every target met: nothing to move
        candidates = y[_spread_worst(y, squared, n_candidates, separation)]
        if not len(candidates):
            break  # every target met: nothing left to move
        d2 = np.sum((y[None] - candidates[:, None]) ** 2, axis=2)  # (K, N)
        bumps = np.exp(-(widths ** 2)[None, :, None] * d2[:, None])  # (K, W, N)
        K, W, N = bumps.shape
        pull = (bumps.reshape(K * W, N) @ error).reshape(K, W, -1)
        mass = np.square(bumps).sum(axis=2)
        v = pull / mass[..., None]
        length = np.linalg.norm(v, axis=2)
        v *= np.minimum(1.0, longest[None] / np.maximum(length, 1e-300))[..., None]
        gain = 2 * np.einsum("kwj,kwj->kw", v, pull) - np.einsum("kwj,kwj->kw", v, v) * mass
        k, w = np.unravel_index(np.argmax(gain), gain.shape)
        if not gain[k, w] > gain_tol * first:
            break
        centers.append(candidates[k].copy())
        chosen_widths.append(widths[w])
        displacements.append(v[k, w].copy())
        y += bumps[k, w][:, None] * v[k, w]
    n = state.shape[1]
    return TranslationWarp(np.reshape(centers, (-1, n)), np.asarray(chosen_widths),
                           np.reshape(displacements, (-1, n)))


def _spread_worst(y, squared, n_candidates, separation):
    """Indices of the largest errors, greedily, each ``separation`` from those before."""
    order = np.argsort(squared)[::-1]
    order = order[squared[order] > 0]
    chosen = []
    free = np.ones(order.size, dtype=bool)
    points = y[order]
    for _ in range(n_candidates):
        left = np.flatnonzero(free)
        if left.size == 0:
            break
        first = left[0]
        chosen.append(order[first])
        free &= np.sum((points - points[first]) ** 2, axis=1) >= separation ** 2
    return np.asarray(chosen, dtype=int)


def rollout_errors(params, warp, state, velocity, bounds, n_points=ROLLOUT_POINTS):
    """DTW between every demonstration and the model's rollout from its start.

    The rollout integrates the latent system ``z_dot = f(z)`` (RK4) from
    ``Phi(x_0)`` over the demonstration's duration and maps it back by
    ``Phi^{-1}`` (the warped policy's trajectory exactly, since ``Phi``
    conjugates the two systems; ``warp=None``: the identity), see
    :func:`latent_rollouts`. Quasi-LPV models, dimensionless units.

    Returns
    -------
    ndarray of shape (n_demonstrations,)
        ``inf`` where a rollout diverged.
    """
    samples, paths = latent_rollouts(params, warp, state, velocity, bounds, n_points)
    finite = np.array([np.all(np.isfinite(p)) for p in paths], dtype=bool)
    if warp is not None and np.any(finite):
        back = warp.inverse(np.concatenate([p for p, ok in zip(paths, finite) if ok]))
        cuts = np.cumsum([len(p) for p, ok in zip(paths, finite) if ok])[:-1]
        for i, p in zip(np.flatnonzero(finite), np.split(back, cuts)):
            paths[i] = p
    return np.array([dtw_distance(x, p) if ok else np.inf
                     for x, p, ok in zip(samples, paths, finite)])


def latent_rollouts(params, warp, state, velocity, bounds, n_points=ROLLOUT_POINTS,
                    durations=1):
    """Every demonstration's samples and the latent system's rollout at their times.

    The time step of a demonstration is estimated from its samples
    (``median |x_{i+1} - x_i| / |x_dot_i|``) and taken ``len / n_points``
    samples at a time, from ``Phi(x_0)`` (RK4); all demonstrations are
    integrated together, one row each, at their own time steps, for
    ``durations`` times their own durations.

    Parameters
    ----------
    bounds : list of (start, stop)
        The demonstrations, each of 2 samples or more.
    durations : int, default=1
        How many times each demonstration's duration to integrate for.

    Returns
    -------
    samples : list of ndarrays of shape (m_k, n)
        Every so-many-th sample of every demonstration.
    paths : list of ndarrays of shape (durations (m_k - 1) + 1, n)
        The latent rollouts ``z(t)`` at those samples' times, and as far
        again for every further duration (not finite where a rollout diverged).
    """
    velocity_of = rollout_velocity(params)
    samples, steps = [], []
    for start, stop in bounds:
        x, v = state[start:stop], velocity[start:stop]
        step = np.linalg.norm(np.diff(x, axis=0), axis=1)
        speed = np.linalg.norm(v[:-1], axis=1)
        moving = speed > 0
        dt = float(np.median(step[moving] / speed[moving])) if np.any(moving) else 0.0
        stride = max(1, -(-(stop - start) // n_points))
        samples.append(x[::stride])
        steps.append(dt * stride)
    if not samples:
        return [], []
    h = np.array(steps)[:, None]
    z = np.array([x[0] for x in samples])
    if warp is not None:
        z = warp.transform(z)
    path = [z]
    with np.errstate(all="ignore"):
        for _ in range(durations * (max(len(x) for x in samples) - 1)):
            z = rk4_step(velocity_of, z, h)
            path.append(z)
    path = np.stack(path, axis=1)  # (n_demos, n_points, n)
    return samples, [path[i, :durations * (len(x) - 1) + 1] for i, x in enumerate(samples)]


def arrival_fractions(params, warp, state, velocity, bounds, durations):
    """How near each rollout from a demonstration's start gets to the attractor.

    The rollout of :func:`latent_rollouts` over ``durations`` times the
    demonstration's duration, mapped back by ``x = Phi^{-1}(z)``; quasi-LPV
    models, dimensionless units.

    Parameters
    ----------
    params : LPVParams
        The latent system (its attractor ``z*``).
    warp : TranslationWarp or None
    state, velocity : ndarrays of shape (n_samples, n)
    bounds : list of (start, stop)
        The demonstrations, each of 2 samples or more.
    durations : int
        Demonstration durations to integrate for.

    Returns
    -------
    ndarray of shape (n_demonstrations,)
        ``|x(T) - x*| / |x(0) - x*|`` (``inf`` where the rollout diverged).
    """
    _, paths = latent_rollouts(params, warp, state, velocity, bounds, durations=durations)
    ends = np.array([p[-1] for p in paths])
    goal = params.attractor[None]
    finite = np.all(np.isfinite(ends), axis=1)
    if warp is not None:
        ends[finite], goal = warp.inverse(ends[finite]), warp.inverse(goal)
    with np.errstate(over="ignore", invalid="ignore"):  # a far end: a large fraction
        start = np.linalg.norm(state[[a for a, _ in bounds]] - goal, axis=1)
        end = np.linalg.norm(ends - goal, axis=1)
        return np.where(finite, end / np.maximum(start, 1e-300), np.inf)


def rollout_velocity(params):
    """The quasi-LPV velocity ``f(z)`` (eq. 6) of ``params``, for a few rows at a time.

    :func:`~lpv_estimators.policy.mixture.prepared_velocity` of the mixture
    (its per-call work done once).

    Returns
    -------
    callable
        ``f(z)`` for rows ``z`` of shape (n_rows, n).
    """
    return prepared_velocity(params.attractor, params.A, params.weights, params.means,
                             cholesky_precisions(params.covariances))


def refine_warp(params, warp, state, velocity, bounds, n_steps, errors):
    """``Phi`` followed by steps that move the demonstrations onto the model's own flow.

    The latent model's rollout from a demonstration's start, ``z(s)``, is
    parametrized by its fraction ``s`` of arc length; a warp ``Phi'`` with
    ``Phi'(x_i) = z(s_i)``, ``s_i`` the fraction the demonstration has
    covered at ``x_i`` (both measured in the current latent coordinates),
    makes the same latent flow, mapped back by ``Phi'^{-1}``, pass through
    the ``x_i``. The added steps are fitted greedily
    (:func:`fit_translation_warp`) from ``Phi(x_i)`` to ``z(s_i)`` on every
    so-many-th sample (:func:`latent_rollouts`), with ``z*`` held in place;
    the latent system (and its certificate) is unchanged but for its
    attractor, carried along by the new steps so that ``x* = Phi^{-1}(z*)``
    stays where it was. Kept only if the mean rollout error falls below
    that of ``warp`` (``errors``, per demonstration, :func:`rollout_errors`).

    Returns
    -------
    (TranslationWarp, params, ndarray) or None
        The refined warp, the latent parameters with their attractor moved
        and the errors per demonstration, or None.
    """
    more = _correction(params, warp, state, velocity, bounds, n_steps)
    if more is None:
        return None
    # the latent attractor moves with the new steps, so x* = Phi^{-1}(z*) stays
    params = replace(params, attractor=more.transform(params.attractor[None])[0])
    refined = warp.then(more)
    refined_errors = rollout_errors(params, refined, state, velocity, bounds)
    if not np.mean(refined_errors) < np.mean(errors):
        return None
    return refined, params, refined_errors


def _correction(params, warp, state, velocity, bounds, n_steps):
    """The steps :func:`refine_warp` adds after ``warp`` (None: no step)."""
    samples, paths = latent_rollouts(params, warp, state, velocity, bounds)
    current = [warp.transform(x) for x in samples]
    pairs = [(y, _arc_matched(y, p)) for y, p in zip(current, paths) if np.all(np.isfinite(p))]
    if not pairs:
        return None
    # z* stays where it is (weighed as one demonstration's samples)
    pin = np.repeat(params.attractor[None], len(pairs[0][0]), axis=0)
    more = fit_translation_warp(np.vstack([y for y, _ in pairs] + [pin]),
                                np.vstack([t for _, t in pairs] + [pin]), n_steps)
    return more if more.n_steps else None


def _arc_matched(demo, path):
    """The points of ``path`` at ``demo``'s fractions of its arc length (linear)."""
    s_demo, s_path = _arc_lengths(demo), _arc_lengths(path)
    if s_demo[-1] <= 0 or s_path[-1] <= 0:
        return path
    where = s_demo / s_demo[-1] * s_path[-1]
    return np.column_stack([np.interp(where, s_path, path[:, j]) for j in range(path.shape[1])])

