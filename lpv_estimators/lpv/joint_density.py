"""The joint density of LPV-EM and its E-step (paper eq. 3-4 and 9).

``log pi_c + log N(alpha | mu_c, Sigma_c) + log N(xi_dot | -A_c (xi - xi*),
Sigma_c,eps)`` per sample and component: :func:`log_joint` evaluates it a
cache-sized block of rows at a time (a fitted model's densities, the warp
search's posteriors); :func:`e_step` writes it as quadratic forms in the
samples' features (:class:`~lpv_estimators.lpv.features.QuadraticFeatures`),
so the E-step of a fit is one matrix product, and returns the
responsibilities and the mean per-sample log-likelihood. The M-step that
follows it is :mod:`~lpv_estimators.lpv.mstep`.
"""

import numpy as np

from .features import QuadraticFeatures
from ..policy.gaussian import (
    cholesky_log_det, cholesky_precisions, log_gaussian, logsumexp_rows, row_chunks,
    row_sq_norms, small_matmul,
)

__all__ = ["e_step", "log_joint"]


def _joint_factors(params):
    """What :func:`log_joint` evaluates at every sample: precisions, stacked factors, constants."""
    n_comp, n = params.A.shape[:2]
    U = cholesky_precisions(params.noise_covariances)
    # whitened residuals (xi_dot + A_c d) U_c = [xi_dot, d] @ [U_c; A_c^T U_c] for all
    # components in one narrow product, without forming the residuals
    factors = np.concatenate([U, np.swapaxes(params.A, 1, 2) @ U], axis=1)  # (C, 2n, n)
    stacked = np.swapaxes(factors, 0, 1).reshape(2 * n, n_comp * n)
    log_det = cholesky_log_det(U)
    return cholesky_precisions(params.covariances), stacked, log_det


def _log_joint_rows(alpha, state, velocity, params, factors):
    n_comp, n = params.A.shape[:2]
    alpha_prec, stacked, log_det = factors
    log_alpha = log_gaussian(alpha, params.means, alpha_prec)
    white = small_matmul(np.hstack([velocity, state - params.attractor]), stacked)
    maha = row_sq_norms(white.reshape(-1, n_comp, n), axis=2)
    log_dyn = log_det - 0.5 * (n * np.log(2 * np.pi) + maha)
    return np.log(params.weights) + log_alpha + log_dyn


def _joint_chunks(alpha, state, params):
    """Row blocks of the E-step: its per-sample temporaries stay cache-sized."""
    n_comp, n = params.A.shape[:2]
    return row_chunks(len(state), n_comp * (n + alpha.shape[1]))


def log_joint(alpha, state, velocity, params):
    """``log pi_c + log N(alpha) + log N(xi_dot | xi, c)``, shape (n_samples, C)."""
    factors = _joint_factors(params)
    out = np.empty((len(state), params.A.shape[0]))
    for rows in _joint_chunks(alpha, state, params):
        out[rows] = _log_joint_rows(alpha[rows], state[rows], velocity[rows], params, factors)
    return out


def _joint_quadratic_forms(params, features):
    """``Q_c`` and ``const_c`` with ``log pi_c N(alpha) N(xi_dot | xi) = const_c - z^T Q_c z / 2``.

    The whitened residuals are ``G z`` with ``G = [-mu_c, I]`` on the columns
    ``(1, alpha)`` for the Gaussian of ``alpha`` and ``G = [-A_c xi*, A_c, I]``
    on ``(1, xi, xi_dot)`` for the dynamics.
    """
    n_comp, n = params.A.shape[:2]
    m = params.means.shape[1]
    U_alpha = cholesky_precisions(params.covariances)
    U_noise = cholesky_precisions(params.noise_covariances)
    G_alpha = np.zeros((n_comp, m, features.size))
    G_alpha[:, :, 0] = -params.means
    G_alpha[:, :, features.alpha] = np.eye(m)
    G_dyn = np.zeros((n_comp, n, features.size))
    G_dyn[:, :, 0] = -params.A @ params.attractor
    G_dyn[:, :, features.state] = params.A
    G_dyn[:, :, features.velocity] = np.eye(n)
    Q = np.zeros((n_comp, features.size, features.size))
    for U, G in ((U_alpha, G_alpha), (U_noise, G_dyn)):
        white = np.swapaxes(U, 1, 2) @ G  # U^T G: |U^T G z|^2 is the Mahalanobis distance
        Q += np.swapaxes(white, 1, 2) @ white
    log_det = sum(cholesky_log_det(U) for U in (U_alpha, U_noise))
    return Q, np.log(params.weights) + log_det - 0.5 * (m + n) * np.log(2 * np.pi)


def e_step(alpha, state, velocity, params, features=None):
    """Responsibilities (eq. 9) and the mean per-sample log-likelihood.

    ``features`` (:class:`~lpv_estimators.lpv.features.QuadraticFeatures` of the
    samples, built when not given) turn the log-densities into one matrix
    product; large data are taken a block of rows at a time.
    """
    features = features if features is not None else QuadraticFeatures(alpha, state, velocity)
    Q, const = _joint_quadratic_forms(params, features)
    coef = features.coefficients(Q)
    resp = np.empty((len(features), len(const)))
    total = 0.0
    for rows in features.chunks(len(const)):
        log_p = const - 0.5 * (features.block(rows) @ coef)
        log_norm = logsumexp_rows(log_p)
        resp[rows] = np.exp(log_p - log_norm[:, None])
        total += log_norm.sum()
    return resp, float(total / len(features))
