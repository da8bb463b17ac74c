"""Eq. 6: the velocity of a stable Gaussian-mixture LPV system.

``xi_dot = -sum_c h_c(alpha) A_c (xi - xi*)`` with the activations
``h_c(alpha) = pi_c N(alpha | mu_c, Sigma_c) / sum_j pi_j N(alpha | mu_j, Sigma_j)``,
as pure functions of one mixture's arrays (``precisions_chol`` from
:func:`~.gaussian.cholesky_precisions` of the covariances). The fitted
:class:`~.fitted.MixturePolicy` and the reference evaluator of exported
policies (:mod:`.evaluator`) both call them: there is one implementation.

Far from every component (``|alpha|`` from about 1e154, where the squared
Mahalanobis distances overflow) the activations are their limit: 1 at the
component nearest in its own metric, 0 elsewhere; a component without weight
contributes nothing, also where its local velocity overflowed.
"""

import math

import numpy as np

from .gaussian import (
    cholesky_log_det, log_gaussian, logsumexp_rows, normalized_rows, small_matmul,
)

__all__ = [
    "activation_logs", "activations", "local_velocities", "log_normalizers",
    "log_weighted_densities", "mixed", "nearest_component_logs", "prepared_velocity",
    "prepare_one", "velocity", "velocity_and_log_density", "velocity_and_log_density_one",
    "velocity_jacobian", "velocity_one",
]


def log_weighted_densities(alpha, weights, means, precisions_chol):
    """``log pi_c N(alpha | mu_c, Sigma_c)``, shape (n_samples, C)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # a weight 0: -inf
        return log_gaussian(alpha, means, precisions_chol) + np.log(weights)


def nearest_component_logs(alpha, means, precisions_chol):
    """0 at the component nearest in its own metric, ``-inf`` elsewhere.

    The differences are divided by their largest entry first, so that their
    squares stay finite.
    """
    diff = alpha[:, None, :] - means[None]  # (N, C, m)
    scale = np.abs(diff).max(axis=(1, 2), keepdims=True)
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    white = np.einsum("icj,cjk->ick", diff / scale, precisions_chol)
    nearest = np.argmin(np.sum(white ** 2, axis=2), axis=1)
    out = np.full((alpha.shape[0], means.shape[0]), -np.inf)
    out[np.arange(alpha.shape[0]), nearest] = 0.0
    return out


def activation_logs(alpha, weights, means, precisions_chol):
    """Unnormalized log activations, finite in every row (the limit far away)."""
    log_p = log_weighted_densities(alpha, weights, means, precisions_chol)
    far = ~np.isfinite(log_p.max(axis=1))
    if np.any(far):
        log_p[far] = nearest_component_logs(alpha[far], means, precisions_chol)
    return log_p


def activations(alpha, weights, means, precisions_chol):
    """``h_c(alpha)``, shape (n_samples, C); rows sum to one."""
    return normalized_rows(activation_logs(alpha, weights, means, precisions_chol))[1]


def local_velocities(state, attractor, A):
    """``A_c (x_i - x*)`` for every row and component, shape (n_samples, C, n).

    One product with the stacked ``A_c``; far from the attractor (``|x|``
    near the largest float) an entry may overflow, see :func:`mixed`.
    """
    C, n = A.shape[:2]
    with np.errstate(over="ignore", invalid="ignore"):
        local = small_matmul(state - attractor, A.reshape(C * n, n).T)
    return local.reshape(-1, C, n)


def mixed(h, local):
    """``sum_c h_ic local_ic`` for every row ``i``: the weighted local velocities.

    A component without weight adds nothing, also where its local velocity
    overflowed (``0 * inf`` would be NaN): far from every component only the
    nearest one has weight, and the velocity is its local system's.
    """
    with np.errstate(invalid="ignore"):
        out = np.einsum("ic,icj->ij", h, local)
    bad = ~np.all(np.isfinite(out), axis=1)
    if np.any(bad):
        weighted = np.where(h[bad, :, None] > 0, local[bad], 0.0)
        with np.errstate(over="ignore", invalid="ignore"):
            out[bad] = np.einsum("ic,icj->ij", h[bad], weighted)
    return out


def velocity(state, alpha, attractor, A, weights, means, precisions_chol, chunk=4096):
    """Eq. 6 at every row of ``state`` (n_samples, n), evaluated in cache-sized chunks."""
    out = np.empty_like(state, dtype=float)
    for start in range(0, state.shape[0], chunk):
        rows = slice(start, start + chunk)
        out[rows] = -mixed(activations(alpha[rows], weights, means, precisions_chol),
                           local_velocities(state[rows], attractor, A))
    return out


def velocity_and_log_density(state, alpha, attractor, A, weights, means, precisions_chol):
    """Eq. 6 and ``log P(alpha)`` (``-inf`` where every density underflows) in one pass."""
    log_p = log_weighted_densities(alpha, weights, means, precisions_chol)
    log_density = logsumexp_rows(log_p)
    far = ~np.isfinite(log_density)
    if np.any(far):
        log_p[far] = nearest_component_logs(alpha[far], means, precisions_chol)
    h = np.exp(log_p - np.where(far, 0.0, log_density)[:, None])
    return -mixed(h, local_velocities(state, attractor, A)), log_density


def velocity_jacobian(state, attractor, A, weights, means, precisions_chol):
    """Eq. 6 of a quasi-LPV mixture (``alpha = xi``) and its Jacobian in the state.

    ``f(x) = -sum_c h_c(x) A_c (x - x*)``, so

        df/dx = -sum_c h_c A_c - sum_c A_c (x - x*) grad h_c^T,
        grad h_c = h_c (g_c - sum_k h_k g_k),   g_c = -Sigma_c^{-1} (x - mu_c),

    the gradient of the log-density ``g_c``. What a warp fitted through
    the latent system differentiates (and an implicit integrator would).

    Returns
    -------
    velocity : ndarray of shape (n_samples, n)
    jacobian : ndarray of shape (n_samples, n, n)
    """
    h = activations(state, weights, means, precisions_chol)  # (N, C)
    local = local_velocities(state, attractor, A)  # (N, C, n)
    precisions = precisions_chol @ np.swapaxes(precisions_chol, 1, 2)  # (C, n, n)
    g = -np.einsum("cjk,ick->icj", precisions, state[:, None, :] - means[None])  # (N, C, n)
    grad_h = h[:, :, None] * (g - np.einsum("ic,icj->ij", h, g)[:, None, :])
    jacobian = -np.einsum("ic,cjk->ijk", h, A) - np.einsum("icj,ick->ijk", local, grad_h)
    return -np.einsum("ic,icj->ij", h, local), jacobian


def log_normalizers(weights, precisions_chol):
    """``log pi_c - 0.5 m log(2 pi) + log det(precisions_chol_c)``, shape (C,)."""
    log_det = cholesky_log_det(precisions_chol)
    m = precisions_chol.shape[1]
    return np.log(weights) + log_det - 0.5 * m * np.log(2 * np.pi)


def prepare_one(attractor, A, weights, means, precisions_chol, *, quasi_lpv=True):
    """The arrays :func:`velocity_one` takes, formed once per mixture.

    Plain arrays and Python floats (planar quasi-LPV states take a path with
    the coordinates unrolled); the mixture's arrays come last. With
    ``quasi_lpv=False`` the activations are of a separate ``alpha``.
    """
    C, n = A.shape[:2]
    arrays = (attractor, A, weights, means, precisions_chol)
    if n == 2 and quasi_lpv:
        log_norm = log_normalizers(weights, precisions_chol)
        components = [tuple(map(float, (*mu, *p.ravel(), ln, *a.ravel())))
                      for mu, p, ln, a in zip(means, precisions_chol, log_norm, A)]
        return ("planar", components, float(attractor[0]), float(attractor[1]), arrays)
    stacked, shift, log_norm, dynamics = _prepared_arrays(A, weights, means, precisions_chol)
    return ("general", stacked, shift.ravel(), log_norm, dynamics.T,
            (C, means.shape[1]), (C, n), arrays)


def velocity_one(state, prepared, alpha=None):
    """Eq. 6 at one state (n,), the single-state fast path of a control loop.

    ``prepared`` is :func:`prepare_one` of the mixture; a call is then a
    handful of small array operations (planar states: Python floats, which
    are faster still at this size). ``alpha`` None: quasi-LPV (the
    activations are of the state); otherwise the mixture must have been
    prepared with ``quasi_lpv=False``. Far from every component, or where a
    local velocity overflowed, it falls back on :func:`velocity`.
    """
    if prepared[0] == "planar":
        v = _velocity_planar(state, *prepared[1:4])
        if v is not None:
            return v
    else:
        _, stacked, shift, log_norm, dynamics, gate_shape, shape, (attractor, *_) = prepared
        white = ((state if alpha is None else alpha) @ stacked - shift).reshape(gate_shape)
        log_p = log_norm - 0.5 * np.einsum("ck,ck->c", white, white)
        top = log_p.max()
        if top > -np.inf:  # else far from every component: see activation_logs
            h = np.exp(log_p - top)
            v = (h @ (dynamics @ (state - attractor)).reshape(shape)) / -h.sum()
            # not finite: an unweighted component's local velocity overflowed (see
            # mixed), which only states near the largest float can do
            if np.isfinite(v.sum()):
                return v
    alpha = state if alpha is None else alpha
    return velocity(state[None], alpha[None], *prepared[-1])[0]


def velocity_and_log_density_one(state, prepared, alpha=None):
    """:func:`velocity_and_log_density` at one state (n,): ``(velocity (n,), log P(alpha))``.

    The single-state path of :func:`velocity_one` (its general form), which
    has the log-density at hand; planar and far states (every density
    underflows, or a local velocity overflowed) fall back on
    :func:`velocity_and_log_density`.
    """
    if prepared[0] == "general":
        _, stacked, shift, log_norm, dynamics, gate_shape, shape, (attractor, *_) = prepared
        white = ((state if alpha is None else alpha) @ stacked - shift).reshape(gate_shape)
        log_p = log_norm - 0.5 * np.einsum("ck,ck->c", white, white)
        top = log_p.max()
        if top > -np.inf:
            h = np.exp(log_p - top)
            total = h.sum()
            v = (h @ (dynamics @ (state - attractor)).reshape(shape)) / -total
            if np.isfinite(v.sum()):
                return v, float(top + math.log(total))
    alpha = state if alpha is None else alpha
    v, log_density = velocity_and_log_density(state[None], alpha[None], *prepared[-1])
    return v[0], float(log_density[0])


def _velocity_planar(state, components, a0, a1):
    """:func:`velocity_one` for n = 2 in Python floats; None where it must fall back."""
    x0, x1 = float(state[0]), float(state[1])
    logs = []
    for m0, m1, p00, p01, p10, p11, ln, *_ in components:
        d0, d1 = x0 - m0, x1 - m1
        w0, w1 = d0 * p00 + d1 * p10, d0 * p01 + d1 * p11
        logs.append(ln - 0.5 * (w0 * w0 + w1 * w1))
    top = max(logs)
    if not top > -math.inf:
        return None
    e0, e1 = x0 - a0, x1 - a1
    total = v0 = v1 = 0.0
    for lp, (*_, b00, b01, b10, b11) in zip(logs, components):
        h = math.exp(lp - top)
        total += h
        v0 += h * (b00 * e0 + b01 * e1)
        v1 += h * (b10 * e0 + b11 * e1)
    v0, v1 = -v0 / total, -v1 / total
    if math.isfinite(v0) and math.isfinite(v1):
        return np.array((v0, v1))
    return None


def _prepared_arrays(A, weights, means, precisions_chol):
    """The stacked factors, their shifts, :func:`log_normalizers` and the stacked ``A_c``."""
    C, n, m = A.shape[0], A.shape[1], precisions_chol.shape[1]
    stacked = np.swapaxes(precisions_chol, 0, 1).reshape(m, C * m)
    shift = np.einsum("cj,cjk->ck", means, precisions_chol)
    return stacked, shift, log_normalizers(weights, precisions_chol), A.reshape(C * n, n).T


def prepared_velocity(attractor, A, weights, means, precisions_chol):
    """Eq. 6 as a function of quasi-LPV rows, its per-call work done once.

    For many calls on a few rows (an RK4 rollout of every demonstration at
    once): the stacked factors, :func:`log_normalizers` and the stacked
    ``A_c`` are formed here, not at every call. Rows that come out not
    finite (far from every component, an overflowed local velocity) are
    evaluated again by :func:`velocity`.

    Returns
    -------
    callable
        ``f(x)`` for rows ``x`` of shape (n_rows, n).
    """
    C, n = A.shape[:2]
    stacked, shift, log_norm, dynamics = _prepared_arrays(A, weights, means, precisions_chol)

    def prepared(x):
        with np.errstate(over="ignore", invalid="ignore"):
            white = (x @ stacked).reshape(-1, C, n) - shift
            white *= white
            log_p = log_norm - 0.5 * white.sum(axis=2)
            h = np.exp(log_p - log_p.max(axis=1, keepdims=True))
            local = ((x - attractor) @ dynamics).reshape(-1, C, n)
            out = (h[:, None, :] @ local)[:, 0]
            out /= -h.sum(axis=1, keepdims=True)
        if np.isfinite(out).all():
            return out
        bad = ~np.all(np.isfinite(out), axis=1)
        out[bad] = velocity(x[bad], x[bad], attractor, A, weights, means, precisions_chol)
        return out

    return prepared
