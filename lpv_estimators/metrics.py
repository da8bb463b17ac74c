"""Evaluation metrics for learned motion policies.

The paper's velocity error (Medina & Billard 2017, §2.4), the attractor error,
and the two standard reproduction metrics of the learning-from-demonstration
literature that compare a rollout with the demonstration it should
reproduce: the dynamic-time-warping distance and the swept error area
(Khansari-Zadeh & Billard 2014). numpy and scipy only.
"""

import numpy as np
from scipy.spatial.distance import cdist

__all__ = ["attractor_error", "dtw_distance", "lyapunov_dtw_bound", "swept_error_area",
           "velocity_rmse"]


def _as_2d(a, name):
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"{name} must be 1-D or 2-D, got shape {a.shape}.")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinity.")
    return a


def velocity_rmse(y_true, y_pred):
    """The paper's velocity error: the mean Euclidean norm of the residuals.

    Medina & Billard (2017, §2.4) call it the RMSE of the estimated velocity
    but define it as ``(1/M) sum_i ||xi_dot_i - xi_dot_hat_i||``, the mean of
    the per-sample error norms (not the root of the mean squared error); this
    function computes that definition.

    Parameters
    ----------
    y_true : array-like of shape (n_samples, n_state) or (n_samples,)
        Demonstrated velocities.
    y_pred : array-like of the same shape
        Predicted velocities.

    Returns
    -------
    float
        ``mean_i ||y_true[i] - y_pred[i]||``, in the units of ``y``.

    Examples
    --------
    >>> from lpv_estimators.metrics import velocity_rmse
    >>> velocity_rmse([[0.0, 0.0], [1.0, 1.0]], [[3.0, 4.0], [1.0, 1.0]])
    2.5
    """
    y_true, y_pred = _as_2d(y_true, "y_true"), _as_2d(y_pred, "y_pred")
    if y_true.shape != y_pred.shape:
        raise ValueError(f"y_true and y_pred shapes differ: {y_true.shape} vs {y_pred.shape}.")
    if len(y_true) == 0:
        raise ValueError("velocity_rmse needs at least one sample.")
    return float(np.linalg.norm(y_true - y_pred, axis=1).mean())


def attractor_error(attractor_true, attractor_pred):
    """Euclidean distance between the true and the estimated attractor.

    Parameters
    ----------
    attractor_true : array-like of shape (n_state,) or (n_attractors, n_state)
    attractor_pred : array-like of the same shape

    Returns
    -------
    float or ndarray of shape (n_attractors,)
        ``||attractor_pred - attractor_true||`` (one value per row for 2-D
        input, e.g. the subtask attractors of an HMM-LPV model).

    Raises
    ------
    ValueError
        If the shapes differ, are not 1-D or 2-D, or an input contains NaN
        or infinity (like the other metrics; no NaN is returned).

    Examples
    --------
    >>> from lpv_estimators.metrics import attractor_error
    >>> attractor_error([0.0, 0.0], [3.0, 4.0])
    5.0
    >>> attractor_error([[0.0, 0.0], [1.0, 1.0]], [[0.0, 1.0], [1.0, 1.0]])
    array([1., 0.])
    """
    t = np.asarray(attractor_true, dtype=float)
    p = np.asarray(attractor_pred, dtype=float)
    if t.shape != p.shape:
        raise ValueError(f"attractor shapes differ: {t.shape} vs {p.shape}.")
    if t.ndim not in (1, 2):
        raise ValueError(f"attractors must be 1-D or 2-D, got shape {t.shape}.")
    for a, name in ((t, "attractor_true"), (p, "attractor_pred")):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or infinity.")
    d = np.linalg.norm(p - t, axis=-1)
    return float(d) if t.ndim == 1 else d


def dtw_distance(a, b, *, normalize=False):
    """Dynamic-time-warping distance between two trajectories.

    The minimum, over monotone alignments (warping paths) of the two point
    sequences that start at ``(0, 0)`` and end at ``(len(a) - 1, len(b) - 1)``,
    of the summed Euclidean distances between aligned points (steps
    ``(1, 0)``, ``(0, 1)`` and ``(1, 1)``, no window). Computed exactly by the
    classic dynamic programme, vectorized over anti-diagonals (O(n m) time,
    O(n m) memory for the local costs).

    Parameters
    ----------
    a : array-like of shape (n, n_state) or (n,)
    b : array-like of shape (m, n_state) or (m,)
    normalize : bool, default=False
        Divide the accumulated cost by ``n + m`` (a path-length
        normalization that makes values comparable across trajectory
        lengths).

    Returns
    -------
    float

    Examples
    --------
    >>> from lpv_estimators.metrics import dtw_distance
    >>> dtw_distance([0.0, 1.0, 2.0], [0.0, 1.0, 1.0, 2.0])
    0.0
    >>> dtw_distance([[0.0, 0.0], [1.0, 0.0]], [[0.0, 1.0], [1.0, 1.0]])
    2.0
    """
    a, b = _as_2d(a, "a"), _as_2d(b, "b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"a and b have different dimensions: {a.shape[1]} vs {b.shape[1]}.")
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        raise ValueError("dtw_distance needs non-empty trajectories.")
    # cdist, not the Gram-matrix expansion: that loses ~1e-7 to cancellation
    # between nearby points, and DTW sums thousands of such costs.
    cost = cdist(a, b)
    # D[i, j] = cost[i, j] + min(D[i-1, j], D[i, j-1], D[i-1, j-1]); the cells of
    # one anti-diagonal i + j = k depend only on the two previous diagonals. They
    # are stored skewed, S[k, i] = D[i, k - i] (1-based padded indices), so every
    # diagonal is a slice: no index arrays inside the loop.
    S = np.full((n + m + 1, n + 1), np.inf)
    S[0, 0] = 0.0
    i, j = np.meshgrid(np.arange(1, n + 1), np.arange(1, m + 1), indexing="ij")
    skewed = np.full_like(S, np.inf)
    skewed[i + j, i] = cost
    for k in range(2, n + m + 1):
        lo, hi = max(1, k - m), min(n, k - 1) + 1
        S[k, lo:hi] = skewed[k, lo:hi] + np.minimum(
            np.minimum(S[k - 1, lo - 1:hi - 1], S[k - 1, lo:hi]), S[k - 2, lo - 1:hi - 1])
    d = float(S[n + m, n])
    return d / (n + m) if normalize else d


def lyapunov_dtw_bound(demonstration, attractor, lyapunov_matrix):
    """Least DTW distance to a demonstration of any path that never climbs ``V``.

    ``V(x) = (x - x*)^T P (x - x*)`` does not increase along the rollouts of a
    model certified by it (``warp=None`` with either Lyapunov form, SEDS with
    ``P = I``, LPV-DS), so a rollout from the demonstration's start
    ``d_0`` stays in the ellipsoid ``E = {x : V(x) <= V(d_0)}``. Every
    demonstrated point is aligned with at least one rollout point in
    :func:`dtw_distance`, hence

        ``dtw_distance(demonstration, rollout) >= sum_i dist(d_i, E)``,

    which this returns. It is a property of the demonstration and of ``P``,
    not of a fit: where it is large, no model certified by this ``P`` can
    follow the demonstration, however its local systems are chosen (a
    learned warp can, since its ``V`` is quadratic in the warped state
    only). It holds for the exact flow; a numerical integrator may climb
    ``V`` by its local error.

    Parameters
    ----------
    demonstration : array-like of shape (n_points, n_state)
        Its first point is the rollout's start.
    attractor : array-like of shape (n_state,)
        ``x*``, the centre of ``V`` (a fitted model's ``attractor_``).
    lyapunov_matrix : array-like of shape (n_state, n_state)
        ``P``, symmetric positive definite with condition number at most
        ``1e12`` (a fitted model's ``lyapunov_matrix_``; its scale does not
        matter).

    Returns
    -------
    float
        In the units of the demonstration.

    Examples
    --------
    A demonstration that leaves the attractor from 1 to 3 units away: every
    path from its start stays inside the unit circle, 0.5 + 1 + 2 away from
    its other points.

    >>> from lpv_estimators.metrics import lyapunov_dtw_bound
    >>> demo = [[1.0, 0.0], [1.5, 0.0], [2.0, 0.0], [3.0, 0.0]]
    >>> round(lyapunov_dtw_bound(demo, [0, 0], [[1, 0], [0, 1]]), 9)
    3.5
    """
    d = _as_2d(demonstration, "demonstration")
    if not len(d):
        raise ValueError("lyapunov_dtw_bound needs a non-empty demonstration.")
    n = d.shape[1]
    center = np.asarray(attractor, dtype=float).reshape(-1)
    P = np.asarray(lyapunov_matrix, dtype=float)
    if center.shape != (n,):
        raise ValueError(f"attractor must have {n} entries, got shape {center.shape}.")
    if P.shape != (n, n):
        raise ValueError(f"lyapunov_matrix must be a ({n}, {n}) array, got {P.shape}.")
    for name, value in (("attractor", center), ("lyapunov_matrix", P)):
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{name} contains NaN or infinity.")
    if not np.allclose(P, P.T, rtol=1e-10, atol=1e-12 * np.abs(P).max()):
        raise ValueError("lyapunov_matrix must be symmetric.")
    w, V = np.linalg.eigh(P)
    if not w[0] > 1e-12 * w[-1]:  # beyond, the squared semi-axes lose all precision
        raise ValueError("lyapunov_matrix must be positive definite with a condition number "
                         f"of at most 1e12; its eigenvalues span [{w[0]:.3g}, {w[-1]:.3g}].")
    y = np.abs((d - center) @ V)  # the ellipsoid's axes, first orthant (it is symmetric)
    level = float(y[0] ** 2 @ w)
    if level <= 0.0:  # a start at the attractor: E is that point
        return float(np.linalg.norm(y, axis=1).sum())
    return float(_ellipsoid_distances(y, level / w).sum())


def _ellipsoid_distances(y, axes2):
    """Distances of the points ``y >= 0`` to ``{u : sum_k u_k^2 / axes2_k <= 1}``.

    The nearest boundary point is ``u_k = axes2_k y_k / (axes2_k + t)`` with
    ``t > 0`` the root of ``sum_k axes2_k y_k^2 / (axes2_k + t)^2 = 1``,
    decreasing in ``t`` and at most 1 at ``t = |y| max_k sqrt(axes2_k)``:
    found by bisection (relative error about 1e-13 up to condition number 1e6,
    1e-7 at 1e12).
    """
    outside = (y ** 2 / axes2).sum(axis=1) > 1.0
    y = y[outside]
    low = np.zeros(len(y))
    high = np.linalg.norm(y, axis=1) * np.sqrt(axes2.max())
    for _ in range(64):
        t = 0.5 * (low + high)
        excess = (axes2 * y ** 2 / (axes2 + t[:, None]) ** 2).sum(axis=1) > 1.0
        low, high = np.where(excess, t, low), np.where(excess, high, t)
    t = 0.5 * (low + high)
    out = np.zeros(len(outside))
    out[outside] = np.linalg.norm(y * t[:, None] / (axes2 + t[:, None]), axis=1)
    return out


def _resample(x, n):
    """Linear interpolation of the rows of ``x`` at ``n`` uniformly spaced indices."""
    if len(x) == n:
        return x
    s_old = np.linspace(0.0, 1.0, len(x))
    s_new = np.linspace(0.0, 1.0, n)
    return np.column_stack([np.interp(s_new, s_old, x[:, d]) for d in range(x.shape[1])])


def _cross(o, a, b):
    return (a[:, 0] - o[:, 0]) * (b[:, 1] - o[:, 1]) - (a[:, 1] - o[:, 1]) * (b[:, 0] - o[:, 0])


def swept_error_area(demonstration, reproduction):
    """Swept error area between a 2-D demonstration and its reproduction.

    Both trajectories are taken at corresponding times (point ``t`` of one
    with point ``t`` of the other; if their lengths differ, both are linearly
    resampled in index to the longer length). The area is the sum over
    ``t`` of the area of the quadrilateral ``(d_t, d_{t+1}, r_{t+1}, r_t)``
    (Khansari-Zadeh & Billard 2014). A quadrilateral whose sides cross (a
    "bow tie", where the trajectories cross between two samples) counts as
    its two triangles on either side of the crossing, so crossings add area
    instead of cancelling it.

    Parameters
    ----------
    demonstration : array-like of shape (n_points, 2)
    reproduction : array-like of shape (n_points_2, 2)

    Returns
    -------
    float
        Area in squared units of the trajectories.

    Examples
    --------
    Two parallel segments one unit apart, three units long:

    >>> from lpv_estimators.metrics import swept_error_area
    >>> swept_error_area([[0, 0], [1, 0], [3, 0]], [[0, 1], [1, 1], [3, 1]])
    3.0

    Two crossing segments (the diagonals of the unit square):

    >>> swept_error_area([[0, 0], [1, 1]], [[0, 1], [1, 0]])
    0.5
    """
    d, r = _as_2d(demonstration, "demonstration"), _as_2d(reproduction, "reproduction")
    if d.shape[1] != 2 or r.shape[1] != 2:
        raise ValueError("swept_error_area is defined for 2-D trajectories.")
    if len(d) < 2 or len(r) < 2:
        raise ValueError("swept_error_area needs at least two points per trajectory.")
    n = max(len(d), len(r))
    d, r = _resample(d, n), _resample(r, n)
    p0, p1, q1, q0 = d[:-1], d[1:], r[1:], r[:-1]
    # Shoelace area of the polygon p0 -> p1 -> q1 -> q0.
    pts = [p0, p1, q1, q0]
    signed = 0.5 * sum(pts[k][:, 0] * pts[(k + 1) % 4][:, 1]
                       - pts[(k + 1) % 4][:, 0] * pts[k][:, 1] for k in range(4))
    area = np.abs(signed)
    # Bow ties: side p0-p1 crosses side q1-q0 (the trajectories cross), or side
    # p1-q1 crosses side q0-p0 (the connecting rungs cross). Split at the crossing.
    for (a0, a1, b0, b1) in [(p0, p1, q0, q1), (p0, q0, p1, q1)]:
        c1, c2 = _cross(a0, a1, b0), _cross(a0, a1, b1)
        c3, c4 = _cross(b0, b1, a0), _cross(b0, b1, a1)
        hit = (c1 * c2 < 0) & (c3 * c4 < 0)
        if np.any(hit):
            # Intersection x = a0 + s (a1 - a0) with s = c3 / (c3 - c4).
            s = (c3[hit] / (c3[hit] - c4[hit]))[:, None]
            x = a0[hit] + s * (a1[hit] - a0[hit])
            # The two triangles: (a0, b0, x) and (a1, b1, x).
            t1 = 0.5 * np.abs(_cross(a0[hit], b0[hit], x))
            t2 = 0.5 * np.abs(_cross(a1[hit], b1[hit], x))
            area[hit] = t1 + t2
    return float(area.sum())
