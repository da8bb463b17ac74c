"""All of a warp's steps fitted together: the policy's velocities matched through it.

The greedy fits (:mod:`.warp_fit`) place one bump at a time and never move
it again. Here every step's centre, width and displacement is optimized at
once, from a greedy warp as the start, on the velocity error of the warped
policy with the latent LPV system ``f`` held fixed (Euclideanizing Flows'
objective, Rana et al. 2020),

    sum_i |J_Phi(x_i)^{-1} f(Phi(x_i)) - x_dot_i|^2  +  N |Phi(x*) - z*|^2
        +  N JOINT_CENTER_RIDGE sum_j |c_j - c_j^0|^2,

the second term keeping the attractor ``x*`` where it was (``z*`` is the
latent system's), the third the centres near the start's (a bump the data do
not want is shrunk rather than moved away from them, where it would bend a
flow no demonstration constrains). It is minimized by a trust-region
Gauss-Newton method (:func:`scipy.optimize.least_squares`) with the Jacobian
in closed form: every step's derivatives multiplied through the later steps
(:func:`warp_tangents`) and the Jacobian of eq. 6
(:func:`~lpv_estimators.policy.mixture.velocity_jacobian`).

Every step stays invertible whatever the optimizer does: a step is
parametrized by ``(c, s, w)`` with

    rho = exp(s),   v = (BOUND / rho) tanh(|w|) w / |w|,

so ``rho |v| = BOUND tanh(|w|) < BOUND`` (a slack of at least
``1 - JOINT_STEP_FRACTION``), and the displacement stays bounded, so ``Phi``
stays a radially unbounded diffeomorphism and the certificate exact.

All in the estimators' dimensionless units.
"""

from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares

from ..policy.gaussian import cholesky_precisions
from ..policy.mixture import velocity as mixture_velocity, velocity_jacobian
from ..policy.warp import STEP_BOUND, TranslationWarp

__all__ = ["JOINT_STEP_FRACTION", "WarpedPolicy", "blank_warp", "optimize_warp", "pack",
           "unpack", "velocity_residuals", "warp_tangents", "warped_policy"]

#: the fraction of the invertibility bound a jointly fitted step may approach
JOINT_STEP_FRACTION = 0.95
#: samples the joint fit matches (an even stride through the data above it)
JOINT_MAX_SAMPLES = 400
#: weight of the centres' squared moves, per sample (dimensionless: a unit move costs
#: as much as a unit velocity error at every sample)
JOINT_CENTER_RIDGE = 1.0
#: residual evaluations of one joint fit (each accepted one with a Jacobian)
JOINT_MAX_EVALUATIONS = 30

_BOUND = JOINT_STEP_FRACTION * STEP_BOUND


def pack(warp):
    """The parameters ``(c_j, s_j, w_j)`` of every step of ``warp``, one vector.

    Inverse of :func:`unpack` for steps inside the joint bound; a step
    beyond it (a greedy step at its own, larger fraction is not) is
    shortened to 99.9% of it.
    """
    rho = warp.widths
    length = np.linalg.norm(warp.displacements, axis=1)
    ratio = np.minimum(rho * length / _BOUND, 0.999)
    w = np.arctanh(ratio) / np.maximum(length, 1e-300)
    rows = np.column_stack([warp.centers, np.log(rho), warp.displacements * w[:, None]])
    return rows.ravel()


def unpack(theta, n_state):
    """The :class:`TranslationWarp` of a parameter vector (:func:`pack`)."""
    rows = np.reshape(theta, (-1, 2 * n_state + 1))
    centers, s, w = rows[:, :n_state], rows[:, n_state], rows[:, n_state + 1:]
    rho = np.exp(s)
    return TranslationWarp(centers, rho, w * (_BOUND / rho * _phi(np.linalg.norm(w, axis=1)))
                           [:, None])


def _phi(r):
    """``tanh(r) / r`` (1 at 0)."""
    small = r < 1e-4
    return np.where(small, 1.0 - r * r / 3.0, np.tanh(r) / np.where(small, 1.0, r))


def _phi_slope(r):
    """``phi'(r) / r`` (``-2/3`` at 0)."""
    small = r < 1e-3
    safe = np.where(small, 1.0, r)
    exact = (safe / np.cosh(safe) ** 2 - np.tanh(safe)) / safe ** 3
    return np.where(small, -2.0 / 3.0 + 8.0 * r * r / 15.0, exact)


def warp_tangents(theta, x, vector):
    """``Phi(x)``, ``J_Phi(x) vector`` and their derivatives in the parameters.

    Step ``j`` maps ``(y, omega)`` (a state and the vector pushed forward to
    it) to ``(y + g v, omega + a v)`` with the bump ``g = exp(-rho^2 |d|^2)``,
    ``d = y - c`` and ``a = grad g . omega = -2 rho^2 g d . omega``. Its
    derivative in its input is, per state, the 2n x 2n matrix

        [[I + v alpha^T, 0], [v beta^T, I + v alpha^T]],
        alpha = -2 rho^2 g d,   beta = 4 rho^4 g (d . omega) d - 2 rho^2 g omega,

    so a parameter of step ``j`` moves the output by the product of the
    later steps' matrices times its own step's derivative: one backward pass
    accumulates that product, all in closed form.

    Parameters
    ----------
    theta : ndarray of shape (K (2n + 1),)
        :func:`pack`'s parameters.
    x, vector : ndarrays of shape (N, n)
        The states and a vector at each (held fixed).

    Returns
    -------
    z, pushed : ndarrays of shape (N, n)
    dz, dpushed : ndarrays of shape (N, n, P)
        ``d Phi(x) / d theta_p`` and ``d (J_Phi(x) vector) / d theta_p``.
    """
    N, n = x.shape
    rows = np.reshape(theta, (-1, 2 * n + 1))
    K, width = rows.shape
    c, w = rows[:, :n], rows[:, n + 1:]
    r2 = np.exp(2.0 * rows[:, n])  # rho^2
    length = np.linalg.norm(w, axis=1)
    scale = _BOUND * np.exp(-rows[:, n])  # BOUND / rho
    v = (scale * _phi(length))[:, None] * w  # (K, n)
    dv = scale[:, None, None] * (_phi(length)[:, None, None] * np.eye(n)
                                 + _phi_slope(length)[:, None, None] * w[:, :, None] * w[:, None])
    # states as columns, (n, N): every operation on contiguous rows of length N
    y, om = np.array(x, dtype=float).T.copy(), np.array(vector, dtype=float).T.copy()
    d, inputs = np.empty((K, n, N)), np.empty((K, n, N))
    g, a, sd = np.empty((K, N)), np.empty((K, N)), np.empty((K, N))
    for j in range(K):  # forward: every step's input
        np.subtract(y, c[j][:, None], out=d[j])
        inputs[j] = om
        g[j] = np.exp(-r2[j] * np.sum(d[j] * d[j], axis=0))
        sd[j] = np.sum(d[j] * om, axis=0)  # d . omega
        a[j] = -2.0 * r2[j] * g[j] * sd[j]
        y += v[j][:, None] * g[j]
        om += v[j][:, None] * a[j]
    k2 = (2.0 * r2)[:, None]
    alpha = (-k2 * g)[:, None] * d  # (K, n, N): the bump's gradient
    beta = (k2 * k2 * g * sd)[:, None] * d - (k2 * g)[:, None] * inputs
    # d g and d a in the width s (in c they are -alpha and -beta, in w zero)
    dg_s = -k2 * g * np.sum(d * d, axis=1)
    da_s = -2.0 * k2 * g * sd - k2 * dg_s * sd
    # d v in (s, w) (in c zero), one row per parameter
    dv_sw = np.concatenate([-v[:, None], np.swapaxes(dv, 1, 2)], axis=1)  # (K, n + 1, n)
    out = np.empty((2 * n, K * width, N))
    # backward: the product L of the later steps' maps, each I + U W^T with
    # U = [[v, 0], [0, v]] and W^T = [[alpha^T, 0], [beta^T, alpha^T]] (rank 2)
    later = np.broadcast_to(np.eye(2 * n)[:, :, None], (2 * n, 2 * n, N)).copy()
    for j in range(K - 1, -1, -1):
        lu0, lu1 = np.matmul(v[j], later[:, :n]), np.matmul(v[j], later[:, n:])  # L U
        cols = out[:, j * width:(j + 1) * width]
        # L times the step's own derivative [[g dv + v dg^T], [a dv + v da^T]]
        cols[:, :n] = -(lu0[:, None] * alpha[j] + lu1[:, None] * beta[j])
        moved = np.matmul(dv_sw[j], later[:, :n] * g[j] + later[:, n:] * a[j])
        cols[:, n] = lu0 * dg_s[j] + lu1 * da_s[j] + moved[:, 0]
        cols[:, n + 1:] = moved[:, 1:]
        later[:, :n] += lu0[:, None] * alpha[j] + lu1[:, None] * beta[j]
        later[:, n:] += lu1[:, None] * alpha[j]
    out = np.moveaxis(out, 2, 0)
    return y.T.copy(), om.T.copy(), out[:, :n], out[:, n:]


def velocity_residuals(theta, params, state, velocity, pin, weight, *, jacobian=True,
                       policy=None):
    """The residuals of the joint fit and (``jacobian=True``) their Jacobian in ``theta``.

    Rows: ``J_Phi(x_i)^{-1} f(Phi(x_i)) - x_dot_i`` (flattened), then
    ``sqrt(weight) (Phi(pin) - z*)``.

    Parameters
    ----------
    theta : ndarray of shape (K (2n + 1),)
        :func:`pack`'s parameters.
    params : LPVParams
        The latent LPV system (held fixed).
    state, velocity : ndarrays of shape (N, n)
        The demonstrations' samples.
    pin : ndarray of shape (n,)
        ``x*``, whose image is held at ``z*``.
    weight : float
        The pin term's weight.
    jacobian : bool, default=True
        Also the Jacobian.
    policy : WarpedPolicy, optional
        :func:`warped_policy` of the same ``theta``, ``params`` and ``state``
        where the caller has it (the residuals at a point, then the Jacobian
        there); otherwise computed here.

    Returns
    -------
    residuals : ndarray of shape (N n + n,)
    jacobian : ndarray of shape (N n + n, P)
        Only with ``jacobian=True``.
    """
    n = state.shape[1]
    warp, z, J, predicted, chol = (warped_policy(theta, params, state) if policy is None
                                   else policy)  # (a WarpedPolicy)
    root = np.sqrt(weight)
    if not jacobian:
        return np.concatenate([(predicted - velocity).ravel(),
                               root * (warp.transform(pin[None])[0] - params.attractor)])
    _, Jf = velocity_jacobian(z, params.attractor, params.A, params.weights, params.means,
                              chol)
    points = np.vstack([state, pin[None]])
    carried = np.vstack([predicted, np.zeros((1, n))])
    z_all, _, dz, dpush = warp_tangents(theta, points, carried)
    # J p = f(z)  =>  dp = J^{-1} (Jf dz - d(J p)|_p)
    dp = np.linalg.solve(J, Jf @ dz[:-1] - dpush[:-1])  # (N, n, P)
    residuals = np.concatenate([(predicted - velocity).ravel(),
                                root * (z_all[-1] - params.attractor)])
    jacobian = np.vstack([dp.reshape(-1, dp.shape[2]), root * dz[-1]])
    return residuals, jacobian


class WarpedPolicy(NamedTuple):
    """The warped policy at a parameter vector, at a set of states (:func:`warped_policy`)."""

    #: the warp of the parameters (:func:`unpack`)
    warp: TranslationWarp
    #: ``Phi(x)``, shape (N, n)
    latent: np.ndarray
    #: ``J_Phi(x)``, shape (N, n, n)
    jacobian: np.ndarray
    #: ``J_Phi(x)^{-1} f(Phi(x))``, shape (N, n)
    velocity: np.ndarray
    #: the Cholesky factors of the latent components' precisions, shape (C, n, n)
    precisions_chol: np.ndarray


def warped_policy(theta, params, state, chol=None):
    """The warp of ``theta`` and the policy's velocities through it, at rows ``state``.

    Parameters
    ----------
    theta : ndarray of shape (K (2n + 1),)
        :func:`pack`'s parameters.
    params : LPVParams
        The latent LPV system ``f``.
    state : ndarray of shape (N, n)
    chol : ndarray of shape (C, n, n), optional
        The Cholesky factors of the latent components' precisions
        (:func:`~lpv_estimators.policy.gaussian.cholesky_precisions`), formed
        here if not given.

    Returns
    -------
    WarpedPolicy
    """
    warp = unpack(theta, state.shape[1])
    z, J = warp.transform_jacobian(state)
    if chol is None:
        chol = cholesky_precisions(params.covariances)
    f = mixture_velocity(z, z, params.attractor, params.A, params.weights, params.means, chol)
    return WarpedPolicy(warp, z, J, np.linalg.solve(J, f[:, :, None])[:, :, 0], chol)


def blank_warp(state, n_steps):
    """A start for :func:`optimize_warp` that moves nothing: ``n_steps`` bumps, no displacement.

    Where no greedy warp helps (a zig-zag, whose monotone targets ask for more
    than bounded bumps can give), the joint fit starts instead from the
    identity map written with ``n_steps`` steps: centres at the k-means
    centres of ``state`` (a fixed seed and one thread: the fit stays
    deterministic), every width the median distance between neighbouring
    centres, every displacement zero. Its transform is exactly the identity, so LPV-EM under
    it is no warp's fit.

    Returns
    -------
    TranslationWarp
        ``min(n_steps, n_samples // 2)`` steps (at least one).
    """
    from sklearn.cluster import KMeans

    from .._core.threads import one_thread, sklearn_lock

    k = max(1, min(n_steps, state.shape[0] // 2))
    with one_thread(), sklearn_lock():  # as the package's other k-means: thread-safe fits
        centers = KMeans(k, n_init=1, random_state=0).fit(state).cluster_centers_
    if k > 1:
        gaps = np.linalg.norm(centers[:, None] - centers[None], axis=2)
        spacing = float(np.median(np.sort(gaps, axis=1)[:, 1]))
    else:
        spacing = float(np.sqrt(state.var(axis=0).sum()))
    return TranslationWarp(centers, np.full(k, 1.0 / max(spacing, 1e-3)),
                           np.zeros_like(centers))


def optimize_warp(params, warp, state, velocity, attractor, *, max_samples=JOINT_MAX_SAMPLES,
                  max_evaluations=JOINT_MAX_EVALUATIONS, center_ridge=JOINT_CENTER_RIDGE):
    """``warp`` with all its steps refitted together, the latent system ``params`` fixed.

    Parameters
    ----------
    params : LPVParams
        The latent LPV system (its attractor ``z*`` stays).
    warp : TranslationWarp
        The start (a greedy warp); at least one step.
    state, velocity : ndarrays of shape (n_samples, n)
        The demonstrations (dimensionless).
    attractor : ndarray of shape (n,)
        ``x*``, kept at ``Phi^{-1}(z*)`` by a term as heavy as all samples.
    center_ridge : float
        Weight per sample of the centres' squared moves from the start.

    Returns
    -------
    TranslationWarp or None
        Every step inside ``JOINT_STEP_FRACTION`` of its bound; None when
        the optimizer failed or did not lower the objective.
    """
    stride = max(1, -(-state.shape[0] // max_samples))
    x, u = state[::stride], velocity[::stride]
    weight = float(x.shape[0])

    start = pack(warp)
    n = state.shape[1]
    # the centres held near the start's: a bump the data do not want is shrunk, not
    # moved away from them (where it would bend the flow the data never saw)
    # (rows for the centres only: zero rows would only lengthen the solver's factorizations)
    center_rows = np.tile(np.r_[np.ones(n, dtype=bool), np.zeros(n + 1, dtype=bool)],
                          warp.n_steps)
    ridge = np.sqrt(center_ridge * weight)
    ridge_jacobian = ridge * np.eye(start.size)[center_rows]

    chol = cholesky_precisions(params.covariances)
    last = {}  # the policy at the last point whose residuals were evaluated

    def residuals(theta):
        with np.errstate(all="ignore"):  # a trial step far out: rejected as not finite
            policy = warped_policy(theta, params, x, chol)
            r = velocity_residuals(theta, params, x, u, attractor, weight, jacobian=False,
                                   policy=policy)
        last.clear()
        last[theta.tobytes()] = policy
        return np.concatenate([r, ridge * (theta - start)[center_rows]])

    def jacobian(theta):
        with np.errstate(all="ignore"):
            J = velocity_residuals(theta, params, x, u, attractor, weight,
                                   policy=last.get(theta.tobytes()))[1]
        # 0 * inf: a bump so narrow (rho overflowing) that it moves nothing, nor
        # does its parameters' change
        return np.vstack([np.nan_to_num(J, nan=0.0, posinf=0.0, neginf=0.0), ridge_jacobian])

    initial = residuals(start)
    if not np.all(np.isfinite(initial)):
        return None
    try:
        # a trial step far out has finite but huge residuals, whose cost overflows in
        # scipy's own sum of squares: it is inf there, and the step rejected
        with np.errstate(over="ignore"):
            result = least_squares(residuals, start, jac=jacobian, method="trf",
                                   x_scale="jac", max_nfev=max_evaluations)
    except (ValueError, np.linalg.LinAlgError):
        return None
    with np.errstate(over="ignore"):
        fitted = unpack(result.x, state.shape[1])
    fitted = _without_narrow_steps(fitted)
    # a bump wider than 1e3 of the data's spread moves them all alike, and its
    # squared width may underflow in evaluation
    usable = (fitted is not None and np.all(np.isfinite(fitted.centers))
              and np.all(np.isfinite(fitted.displacements))
              and np.all(fitted.widths > 1e-3) and fitted.slack().min() > 0)
    # (the objective at the optimizer's point: the dropped steps moved nothing it saw)
    return fitted if usable and 2.0 * result.cost < initial @ initial else None


def _without_narrow_steps(warp):
    """``warp`` without its steps narrower than 1e-3 of the data's spread; None if none is left.

    Such a bump moves no point by more than ``STEP_BOUND / rho`` (1e-3 of the
    spread), nothing the data can see, and its squared width may overflow in
    evaluation. The other steps keep their bounds, so the warp stays a
    diffeomorphism.
    """
    keep = np.isfinite(warp.widths) & (warp.widths < 1e3)
    if not np.any(keep):
        return None
    if np.all(keep):
        return warp
    return TranslationWarp(warp.centers[keep], warp.widths[keep], warp.displacements[keep])
