"""SEDS (Khansari-Zadeh & Billard, IEEE T-RO 2011) as pure functions.

Everything here works in dimensionless units and in SEDS's own sign
convention: the regression of the joint GMM over ``[xi; xi_dot]`` is
``xi_dot = sum_k h_k(xi) A_k (xi - xi*)`` with
``A_k = Sigma_k^{xi_dot xi} (Sigma_k^{xi})^{-1}`` and the constraint
``A_k + A_k^T <= -eps I``. The velocity means are tied to the position
means, ``mu_k^{xi_dot} = A_k (mu_k^{xi} - xi*)``.

Decision vector (as in the original): the logits of the priors, the
position means, the lower-triangular Cholesky factors ``L_k`` of the full
joint covariances (``Sigma_k = L_k L_k^T + reg I``) and, for the unknown
attractor, ``xi*``. Objectives and constraints return analytic gradients.
"""

from dataclasses import dataclass

import numpy as np
from scipy.special import softmax

from ..policy.gaussian import cholesky_precisions, log_gaussian, normalized_rows
from ..policy.mixture import activations
from ..policy.lyapunov import LyapunovConstraint

__all__ = [
    "SEDSSpec", "SEDSParams", "feasible_params", "pack", "unpack", "negative_log_likelihood",
    "mean_squared_error", "stability_constraints", "OBJECTIVES",
]


@dataclass(frozen=True)
class SEDSSpec:
    """Sizes and fixed settings of one SEDS problem."""

    n_components: int
    n_state: int
    reg_covar: float
    eps: float
    fixed_attractor: np.ndarray | None = None  # None: xi* is a decision variable

    @property
    def dim(self):
        return 2 * self.n_state

    @property
    def n_tril(self):
        return self.dim * (self.dim + 1) // 2

    @property
    def n_params(self):
        C, d = self.n_components, self.n_state
        return C + C * d + C * self.n_tril + (d if self.fixed_attractor is None else 0)


@dataclass
class SEDSParams:
    """Unpacked decision variables and the quantities derived from them."""

    logits: np.ndarray      # (C,)
    mu: np.ndarray          # (C, d) position means
    L: np.ndarray           # (C, 2d, 2d) lower-triangular factors
    attractor: np.ndarray   # (d,)
    weights: np.ndarray     # (C,)
    Sigma: np.ndarray       # (C, 2d, 2d) joint covariances
    A: np.ndarray           # (C, d, d) SEDS sign: xi_dot = A (xi - xi*)
    S11_inv: np.ndarray     # (C, d, d)

    @property
    def joint_means(self):
        vel = np.einsum("kij,kj->ki", self.A, self.mu - self.attractor)
        return np.hstack([self.mu, vel])


def unpack(theta, spec):
    """Decision vector -> :class:`SEDSParams`."""
    C, d, D = spec.n_components, spec.n_state, spec.dim
    i = 0
    logits = theta[i:i + C]
    i += C
    mu = theta[i:i + C * d].reshape(C, d)
    i += C * d
    L = np.zeros((C, D, D))
    rows, cols = np.tril_indices(D)
    L[:, rows, cols] = theta[i:i + C * spec.n_tril].reshape(C, spec.n_tril)
    i += C * spec.n_tril
    attractor = theta[i:i + d] if spec.fixed_attractor is None else spec.fixed_attractor
    Sigma = L @ np.swapaxes(L, 1, 2)
    Sigma[:, np.arange(D), np.arange(D)] += spec.reg_covar
    S11_inv = np.linalg.inv(Sigma[:, :d, :d])
    A = Sigma[:, d:, :d] @ S11_inv
    return SEDSParams(logits, mu, L, np.asarray(attractor, dtype=float), softmax(logits),
                      Sigma, A, S11_inv)


def pack(logits, mu, L, attractor, spec):
    """Inverse of :func:`unpack` (``attractor`` ignored if it is fixed)."""
    rows, cols = np.tril_indices(spec.dim)
    parts = [np.ravel(logits), np.ravel(mu), L[:, rows, cols].ravel()]
    if spec.fixed_attractor is None:
        parts.append(np.ravel(attractor))
    return np.concatenate(parts).astype(float)


def _gradient(spec, g_logits, g_mu, G_Sigma, g_attractor, L):
    """Assemble the gradient vector from gradients w.r.t. (logits, mu, Sigma, xi*).

    ``G_Sigma`` holds full-matrix gradients (entries treated as independent);
    with ``Sigma = L L^T + reg I`` the gradient w.r.t. ``L`` is
    ``(G + G^T) L`` restricted to the lower triangle.
    """
    rows, cols = np.tril_indices(spec.dim)
    G_L = (G_Sigma + np.swapaxes(G_Sigma, 1, 2)) @ L
    parts = [g_logits, np.ravel(g_mu), G_L[:, rows, cols].ravel()]
    if spec.fixed_attractor is None:
        parts.append(g_attractor)
    return np.concatenate(parts)


def _add_A_gradient(G_Sigma, G_A, A, S11_inv, d):
    """Add the chain rule of ``A = S21 S11^{-1}`` to full-matrix Sigma gradients.

    ``dA = (dS21 - A dS11) S11^{-1}``, so ``<G_A, dA> = <G_A S11^{-1}, dS21>
    - <A^T G_A S11^{-1}, dS11>``.
    """
    T = G_A @ S11_inv
    G_Sigma[:, d:, :d] += T
    G_Sigma[:, :d, :d] -= np.swapaxes(A, 1, 2) @ T
    return G_Sigma


def negative_log_likelihood(theta, Z, U, spec):
    """Mean negative log-likelihood of ``[Z, U]`` under the joint GMM, and its gradient."""
    p = unpack(theta, spec)
    d = spec.n_state
    W = np.hstack([Z, U])
    N = W.shape[0]
    means = p.joint_means
    prec_chol = cholesky_precisions(p.Sigma)
    with np.errstate(divide="ignore"):  # a weight the optimizer drove to 0: log 0 = -inf
        log_p = log_gaussian(W, means, prec_chol) + np.log(p.weights)
    lse, gamma = normalized_rows(log_p)
    value = -lse.mean()
    Nk = gamma.sum(axis=0)
    g_logits = p.weights - Nk / N
    P = prec_chol @ np.swapaxes(prec_chol, 1, 2)
    # weighted scatter about each component's mean, one batched product
    Dc = W[None, :, :] - means[:, None, :]                 # (C, N, D)
    weighted = gamma.T[:, :, None] * Dc
    scatter = np.swapaxes(Dc, 1, 2) @ weighted             # (C, D, D)
    diff = weighted.sum(axis=1)                            # (C, D)
    G_Sigma = -(0.5 / N) * (P @ scatter @ P - Nk[:, None, None] * P)
    g_m = -np.einsum("kab,kb->ka", P, diff) / N
    g1, g2 = g_m[:, :d], g_m[:, d:]
    At_g2 = np.einsum("kji,kj->ki", p.A, g2)
    g_mu = g1 + At_g2
    g_attractor = -At_g2.sum(axis=0)
    G_A = g2[:, :, None] * (p.mu - p.attractor)[:, None, :]
    _add_A_gradient(G_Sigma, G_A, p.A, p.S11_inv, d)
    return value, _gradient(spec, g_logits, g_mu, G_Sigma, g_attractor, p.L)


def gmr_velocity(Z, p):
    """GMR velocity ``sum_k h_k(z) A_k (z - xi*)`` and the pieces the gradient needs."""
    d = Z.shape[1]
    prec_chol = cholesky_precisions(p.Sigma[:, :d, :d])
    h = activations(Z, p.weights, p.mu, prec_chol)  # eq. 6
    F = np.einsum("ij,kaj->ika", Z - p.attractor, p.A)  # (N, C, d)
    return np.einsum("ik,ika->ia", h, F), h, F, prec_chol


def mean_squared_error(theta, Z, U, spec):
    """Mean squared velocity error ``mean_i ||xi_dot_hat_i - xi_dot_i||^2`` and its gradient."""
    p = unpack(theta, spec)
    d, C = spec.n_state, spec.n_components
    N = Z.shape[0]
    vhat, h, F, prec_chol = gmr_velocity(Z, p)
    E = vhat - U
    value = np.einsum("ij,ij->", E, E) / N
    c = 2.0 / N
    # dJ = sum_ik w_ik d log(pi_k N(z_i; mu_k, S11_k)) through the activations
    w = c * h * (np.einsum("ia,ika->ik", E, F) - np.einsum("ia,ia->i", E, vhat)[:, None])
    g_logits = w.sum(axis=0) - p.weights * w.sum()
    P11 = prec_chol @ np.swapaxes(prec_chol, 1, 2)
    G_Sigma = np.zeros_like(p.Sigma)
    g_mu = np.empty((C, d))
    Eh = E.T @ h  # (d, C): sum_i h_ik e_i
    Zc = Z - p.attractor
    G_A = np.empty((C, d, d))
    for k in range(C):
        Y = (Z - p.mu[k]) @ P11[k]
        wk = w[:, k]
        g_mu[k] = wk @ Y
        G_Sigma[k, :d, :d] = 0.5 * ((Y.T * wk) @ Y - wk.sum() * P11[k])
        G_A[k] = c * (E.T * h[:, k]) @ Zc
    g_attractor = -c * np.einsum("kji,jk->i", p.A, Eh)
    _add_A_gradient(G_Sigma, G_A, p.A, p.S11_inv, d)
    return value, _gradient(spec, g_logits, g_mu, G_Sigma, g_attractor, p.L)


OBJECTIVES = {"likelihood": negative_log_likelihood, "mse": mean_squared_error}


def stability_constraints(theta, spec):
    """Constraint values ``-lambda_j(A_k + A_k^T) - eps >= 0`` and their Jacobian.

    One constraint per eigenvalue and component, as in the original, so the
    Jacobian stays defined when the largest eigenvalue changes.
    """
    p = unpack(theta, spec)
    C, d = spec.n_components, spec.n_state
    lam, V = np.linalg.eigh(p.A + np.swapaxes(p.A, 1, 2))
    values = (-lam - spec.eps).ravel()
    jac = np.empty((C * d, spec.n_params))
    zeros_logits, zeros_mu = np.zeros(C), np.zeros((C, d))
    zeros_x = np.zeros(d)
    for k in range(C):
        for j in range(d):
            # d lambda = v^T (dA + dA^T) v = <2 v v^T, dA>
            G_A = np.zeros((C, d, d))
            G_A[k] = -2.0 * np.outer(V[k, :, j], V[k, :, j])
            G_Sigma = _add_A_gradient(np.zeros_like(p.Sigma), G_A, p.A, p.S11_inv, d)
            jac[k * d + j] = _gradient(spec, zeros_logits, zeros_mu, G_Sigma, zeros_x, p.L)
    return values, jac


def constraint_violation(theta, spec):
    """Largest violation of ``A_k + A_k^T <= -eps I`` (0 if feasible)."""
    return float(max(0.0, -stability_constraints_values(theta, spec).min()))


def stability_constraints_values(theta, spec):
    p = unpack(theta, spec)
    return (-np.linalg.eigvalsh(p.A + np.swapaxes(p.A, 1, 2)) - spec.eps).ravel()


def _floored_cholesky(matrix, floor):
    """Cholesky factor of a symmetric matrix that should be positive definite.

    Where rounding has made it indefinite, its eigenvalues are first raised to
    ``max(floor, 1e-12 lambda_max)``. That happens when a velocity mean moves very far
    to its tied value (an attractor far from the data), so that ``delta delta^T``
    dwarfs the rest of the conditional covariance.
    """
    try:
        return np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(matrix)
        raised = (V * np.maximum(w, max(floor, 1e-12 * max(w[-1], 0.0)))) @ V.T
        return np.linalg.cholesky(0.5 * (raised + raised.T))


def feasible_params(weights, mu, Sigma, attractor, spec, eps=None, velocity_means=None):
    """Make a GMM over ``[xi; xi_dot]`` feasible and return its decision vector.

    Each ``A_k = S21 S11^{-1}`` is replaced by the nearest matrix (Frobenius
    norm) with ``A_k + A_k^T <= -eps I`` (eigenvalue clipping of the
    symmetric part, antisymmetric part kept); ``S21`` and ``S22`` are then
    rebuilt so that the position covariance and the conditional velocity
    covariance ``S22 - A S11 A^T`` are unchanged. With ``velocity_means``
    (the untied means of an EM fit), the conditional covariance also absorbs
    the move of each velocity mean ``delta`` to its tied value (``+ delta
    delta^T``: the second moment of the velocities about the new mean is
    kept), so the start point is not made implausible by the tying. Returns
    the decision vector and the largest eigenvalue shift applied.
    """
    d, D = spec.n_state, spec.dim
    eps = spec.eps if eps is None else eps
    C = len(weights)
    L = np.empty((C, D, D))
    shift = 0.0
    identity_form = LyapunovConstraint(d)  # SEDS as published: A + A^T >= eps I
    for k in range(C):
        S11, S21, S22 = Sigma[k, :d, :d], Sigma[k, d:, :d], Sigma[k, d:, d:]
        A = np.linalg.solve(S11, S21.T).T
        cond = S22 - A @ S11 @ A.T
        cond = 0.5 * (cond + cond.T)
        w, V = np.linalg.eigh(cond)
        cond = (V * np.maximum(w, spec.reg_covar)) @ V.T
        neg_A, s = identity_form.repair(-A, eps)
        shift = max(shift, s)
        A = -neg_A
        if velocity_means is not None:
            delta = velocity_means[k] - A @ (mu[k] - attractor)
            cond = cond + np.outer(delta, delta)
        S21 = A @ S11
        full = np.block([[S11, S21.T], [S21, A @ S11 @ A.T + cond]])
        full = 0.5 * (full + full.T)
        full[np.arange(D), np.arange(D)] -= spec.reg_covar
        try:
            L[k] = np.linalg.cholesky(full)
        except np.linalg.LinAlgError:
            full[np.arange(D), np.arange(D)] += spec.reg_covar
            L[k] = _floored_cholesky(full, spec.reg_covar)
    logits = np.log(np.maximum(weights, 1e-300))
    logits -= logits.mean()
    return pack(logits, mu, L, attractor, spec), shift
