"""LPV-EM (paper section 2.3) as pure functions on standardized data.

Notation: ``state`` is xi, ``velocity`` is xi_dot, ``alpha`` the scheduling
parameters (the state itself for a quasi-LPV model), ``resp`` the
responsibilities ``P(C_i = c)`` of eq. 9. Every matrix problem is the
weighted least squares ``sum_i r_i (y_i + M u_i)^T W (y_i + M u_i)`` in
``vec(M)`` (row-major), with Hessian ``kron(W, S_uu)`` and linear term
``vec(W S_yu)``, solved under stability LMIs by
:func:`~lpv_estimators._core.stable_qp.solve_stable_lsq`. In a fit, every sum over
samples (the E-step's log-densities, the M-step's moments) is a matrix product
with the samples' quadratic features
(:class:`~lpv_estimators.lpv.features.QuadraticFeatures`).
"""

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
from joblib import parallel_config
from sklearn.neighbors import NearestNeighbors

from .._core.em import EMResult, em_loop
from .features import QuadraticFeatures
from ..policy.gaussian import (
    cholesky_precisions, log_gaussian, logsumexp_rows, row_chunks, row_sq_norms,
    small_matmul,
)
from .lyapunov_step import (
    LyapunovSearch, forward_objective, lyapunov_gradient, lyapunov_subset, m_step_lyapunov,
    refine_lyapunov, residual_moments,
)
from ..policy.lyapunov import LyapunovConstraint, StabilityRepairError
from .._core.lsq_results import SolverDiagnostics
from .._core.qp_backend import QPSolverError
from .._core.stable_qp import solve_stable_lsq
from .._core.threads import sklearn_lock
from .._core.units import STATIONARY_SPEED

ATTRACTOR_ESTIMATORS = ("inverse-hetero", "inverse", "inverse-weighted", "likelihood")
ATTRACTOR_INITS = ("sink", "mean")
LYAPUNOV_FORMS = ("learned", "likelihood", "identity")


@dataclass
class LPVParams:
    """Parameters of a Gaussian-mixture LPV system (paper eq. 3-4)."""

    weights: np.ndarray  # (C,)         pi_c
    means: np.ndarray  # (C, m)         mu_{c, alpha}
    covariances: np.ndarray  # (C, m, m) Sigma_{c, alpha}
    attractor: np.ndarray  # (n,)        xi*
    A: np.ndarray  # (C, n, n)           forward dynamics matrices
    noise_covariances: np.ndarray  # (C, n, n) Sigma_{c, eps} of the velocity
    inverse_covariances: np.ndarray  # (C, n, n) residual covariances of eq. 5
    lyapunov_matrix: np.ndarray | None = None  # (n, n) P of V = d^T P d; None: identity

    @classmethod
    def from_policy(cls, policy):
        """The parameters of a fitted (latent) mixture policy of LPV-EM, in its units."""
        return cls(policy.weights, policy.means, policy.covariances, policy.attractor, policy.A,
                   policy.optional["noise_covariances"], policy.optional["inverse_covariances"],
                   policy.lyapunov_matrix)

    @property
    def constraint(self):
        """The stability LMI these parameters satisfy."""
        if self.lyapunov_matrix is None:
            return LyapunovConstraint(self.A.shape[1])
        return LyapunovConstraint(self.lyapunov_matrix)


@dataclass
class EMSettings:
    """Constants of one LPV-EM run (standardized units)."""

    eps: float
    eps_inv: float
    reg_covar: float
    solver: str
    attractor_estimator: str = "inverse-hetero"
    fixed_attractor: np.ndarray | None = None
    attractor_init: str = "sink"
    speed_offset: float = 0.1  # delta_v of the "inverse-hetero" noise scale
    dist_offset: float = 0.01  # delta_d of the "inverse-hetero" noise scale
    # once an inverse step moves the attractor less than this, it is kept
    # (the inverse QP is skipped; the other blocks of the M-step continue)
    attractor_tol: float = 1e-3
    # "learned": the P-step (descent of the demonstrations) runs before the inverse
    # step; "likelihood": its first P refined for the fit at every forward step;
    # "identity": P = I
    lyapunov: str = "identity"
    demo_ends: np.ndarray | None = None  # last sample of each demonstration, if known
    lyapunov_ridge: float = 1e-4  # pull of P towards I, per sample (P-step)
    lyapunov_margin: float = 0.02  # relative decay rate the P-step asks of V
    # the likelihood refinement of P settles once a step gains less than this much mean
    # per-sample log-likelihood, or once the constraints cost less than this fraction
    # of the velocities' variance over the unconstrained optimum (an R^2 gap)
    lyapunov_tol: float = 1e-4
    lyapunov_cost_tol: float = 1e-3


@dataclass
class MStepMemory:
    """What an M-step of one EM run hands to the next.

    The cutting planes of each constrained least squares (per component,
    their warm start: :func:`~lpv_estimators._core.stable_qp.solve_stable_lsq`),
    how far the last inverse step moved the attractor (once below
    ``EMSettings.attractor_tol`` the attractor and ``P`` are kept), and the
    run's solver diagnostics.
    """

    diagnostics: SolverDiagnostics
    forward_cuts: list | None = None
    inverse_cuts: list | None = None
    lyapunov_cuts: list | None = None
    attractor_shift: float = np.inf
    lyapunov_search: LyapunovSearch | None = None


def _moments(resp, U, Y):
    """Weighted moments ``N, sum r u, sum r y, sum r u u^T, sum r y u^T``.

    The outer products are summed a block of rows at a time, so no
    (n_samples, n^2) array is formed.
    """
    nk = resp.sum(axis=0)
    su = resp.T @ U
    sy = resp.T @ Y
    n_samples, n = U.shape
    n_comp = resp.shape[1]
    suu = np.zeros((n_comp, n * n))
    syu = np.zeros((n_comp, n * n))
    for rows in row_chunks(n_samples, n * n):
        u, r_t = U[rows], resp[rows].T
        suu += r_t @ (u[:, :, None] * u[:, None, :]).reshape(-1, n * n)
        syu += r_t @ (Y[rows, :, None] * u[:, None, :]).reshape(-1, n * n)
    return nk, su, sy, suu.reshape(n_comp, n, n), syu.reshape(n_comp, n, n)


def _joint_factors(params):
    """What :func:`log_joint` evaluates at every sample: precisions, stacked factors, constants."""
    n_comp, n = params.A.shape[:2]
    U = cholesky_precisions(params.noise_covariances)
    # whitened residuals (xi_dot + A_c d) U_c = [xi_dot, d] @ [U_c; A_c^T U_c] for all
    # components in one narrow product, without forming the residuals
    factors = np.concatenate([U, np.swapaxes(params.A, 1, 2) @ U], axis=1)  # (C, 2n, n)
    stacked = np.swapaxes(factors, 0, 1).reshape(2 * n, n_comp * n)
    log_det = np.sum(np.log(np.diagonal(U, axis1=1, axis2=2)), axis=1)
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
    log_det = sum(np.sum(np.log(np.diagonal(U, axis1=1, axis2=2)), axis=1)
                  for U in (U_alpha, U_noise))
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


def m_step_inverse(state, velocity, resp, weight_matrices, eps_inv, solver, cuts=None,
                   constraint=None, diagnostics=None, attractor_penalty=None, moments=None):
    """Attractor and inverse dynamics (eq. 12) under ``B_c^T P + P B_c >= eps_inv P``.

    ``P`` is the Lyapunov matrix of ``constraint`` (default the identity:
    ``B_c + B_c^T >= eps_inv I``, the paper).

    Minimizes ``sum_c sum_i r_ic e^T W_c e / 2`` with ``e = xi_i - xi* + B_c xi_dot_i``
    jointly over ``xi*`` and ``B_c = A_c^{-1}``. ``attractor_penalty``, a pair
    ``(H, g)``, adds ``xi*^T H xi* / 2 + g^T xi*`` (the HMM's termination term).
    ``moments``, the weighted sums ``(N_c, sum r v, sum r x, sum r v v^T, sum r x
    v^T)`` if already known, replace ``state``, ``velocity`` and ``resp``.

    Returns
    -------
    attractor : ndarray of shape (n,)
    B : ndarray of shape (C, n, n)
    cuts : list
        Cutting planes, to warm-start the next call.
    """
    nk, sv, sx, svv, sxv = moments if moments is not None else _moments(resp, velocity, state)
    n_comp, n = sv.shape
    n_var = n + n_comp * n * n
    H = np.zeros((n_var, n_var))
    q = np.zeros(n_var)
    for c in range(n_comp):
        W = weight_matrices[c]
        sl = slice(n + c * n * n, n + (c + 1) * n * n)
        cross = -np.kron(W, sv[c][None, :])  # (n, n*n)
        H[:n, :n] += nk[c] * W
        H[:n, sl] = cross
        H[sl, :n] = cross.T
        H[sl, sl] = np.kron(W, svv[c])
        q[:n] -= W @ sx[c]
        q[sl] = (W @ sxv[c]).ravel()
    if attractor_penalty is not None:
        H[:n, :n] += attractor_penalty[0]
        q[:n] += attractor_penalty[1]
    blocks = [(n + c * n * n, n) for c in range(n_comp)]
    res = solve_stable_lsq(H, q, blocks, eps=eps_inv, solver=solver, cuts=cuts,
                           constraint=constraint)
    if diagnostics is not None:
        diagnostics.add(res)
    return res.x[:n], res.x[n:].reshape(n_comp, n, n), res.cuts


def free_systems(sdd, svd):
    """The unconstrained forward optima ``A_c = -S_vd S_dd^{-1}`` (independent of ``W``).

    Least squares (the minimum-norm solution) where ``S_dd`` is singular,
    and where a component holds so little responsibility that its moments
    underflow (the solve overflows): then from the moments divided by their
    trace, zero where even those are empty.
    """
    try:
        A = -np.swapaxes(np.linalg.solve(sdd, np.swapaxes(svd, 1, 2)), 1, 2)
    except np.linalg.LinAlgError:
        A = np.stack([-np.linalg.lstsq(sdd[c], svd[c].T, rcond=None)[0].T
                      for c in range(len(sdd))])
    for c in np.flatnonzero(~np.all(np.isfinite(A), axis=(1, 2))):
        scale = np.trace(sdd[c])
        if not scale > 0:
            A[c] = 0.0
            continue
        A[c] = -np.linalg.lstsq(sdd[c] / scale, svd[c].T / scale, rcond=None)[0].T
        if not np.all(np.isfinite(A[c])):
            A[c] = 0.0
    return A


def m_step_forward(state, velocity, resp, attractor, noise_precisions, eps, solver,
                   cuts=None, constraint=None, diagnostics=None, moments=None, previous=None):
    """Dynamics matrices given the attractor, under ``A_c^T P + P A_c >= eps P``.

    The components decouple. A component whose unconstrained least-squares
    solution is already stable keeps it (it is the constrained optimum); the
    others are solved together as one block-diagonal QP, so each
    cutting-plane round costs one solver call. ``moments``, the weighted sums
    ``(sum r d d^T, sum r v d^T)`` with ``d = xi - xi*`` if already known,
    replace ``state``, ``velocity`` and ``resp``. ``previous``, the last
    iteration's (certified) matrices: where no QP backend solves the problem
    (data that determine next to nothing, e.g. a component of two samples in
    5-D), the violating components keep them, a generalized M-step
    (``diagnostics.n_kept``); without ``previous`` the failure is raised.
    """
    if moments is None:
        moments = _moments(resp, state - attractor, velocity)[3:]
    sdd, svd = moments
    n_comp, n = sdd.shape[:2]
    constraint = constraint if constraint is not None else LyapunovConstraint(n)
    cuts = cuts if cuts is not None else [[] for _ in range(n_comp)]
    A = free_systems(sdd, svd)
    violated = np.flatnonzero(constraint.margin(A) < eps)
    if len(violated):
        size = n * n
        H = scipy.linalg.block_diag(*[np.kron(noise_precisions[c], sdd[c]) for c in violated])
        q = np.concatenate([(noise_precisions[c] @ svd[c]).ravel() for c in violated])
        blocks = [(k * size, n) for k in range(len(violated))]
        try:
            res = solve_stable_lsq(H, q, blocks, eps=eps, solver=solver,
                                   cuts=[cuts[c] for c in violated], constraint=constraint)
        except (QPSolverError, StabilityRepairError):
            if previous is None:
                raise
            A[violated] = constraint.certify(previous[violated], eps)[0]  # P may have moved
            if diagnostics is not None:
                diagnostics.n_kept += len(violated)
            return A, cuts
        if diagnostics is not None:
            diagnostics.add(res)
        for k, c in enumerate(violated):
            A[c] = res.x[k * size:(k + 1) * size].reshape(n, n)
            cuts[c] = res.cuts[k]
    return A, cuts


def m_step_attractor(state, velocity, resp, A, noise_precisions):
    """Closed-form attractor maximizing the forward likelihood given ``A_c``."""
    n = state.shape[1]
    nk = resp.sum(axis=0)
    sx = resp.T @ state
    sv = resp.T @ velocity
    H = np.zeros((n, n))
    g = np.zeros(n)
    for c in range(len(nk)):
        AW = A[c].T @ noise_precisions[c]
        H += nk[c] * AW @ A[c]
        g += AW @ (sv[c] + A[c] @ sx[c])
    return np.linalg.solve(H, g)


def _centred(M, cols_a, cols_b, shift_a, shift_b):
    """``sum_i r_i (a_i - shift_a)(b_i - shift_b)^T`` per component, from the moments of ``z``."""
    S = M[:, cols_a, cols_b]
    S = S - M[:, 0, cols_a][:, :, None] * shift_b[None, None, :]
    S = S - shift_a[None, :, None] * M[:, 0, cols_b][:, None, :]
    return S + M[:, 0, 0, None, None] * np.outer(shift_a, shift_b)


def gaussians_from_moments(M, cols, reg_covar):
    """Weights, means and covariances of the columns ``cols`` of ``z`` (closed-form M-step)."""
    nk = M[:, 0, 0] + 10 * np.finfo(float).eps
    means = M[:, 0, cols] / nk[:, None]
    cov = M[:, cols, cols] / nk[:, None, None] - means[:, :, None] * means[:, None, :]
    return nk / nk.sum(), means, _regularized(cov, reg_covar)


def _regularized(cov, reg_covar):
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    n = cov.shape[1]
    cov[:, np.arange(n), np.arange(n)] += reg_covar
    return cov


def residual_covariances(S_uu, S_uw, S_ww, M, normalizer, reg_covar):
    """Covariances of the residuals ``e_c = u + M_c w`` from their moments.

    ``sum_i r_i e e^T = S_uu + S_uw M^T + M S_uw^T + M S_ww M^T``, divided by
    ``normalizer`` (per component).
    """
    cov = residual_moments(S_uu, S_uw, S_ww, M) / (normalizer + 10 * np.finfo(float).eps)[:, None, None]
    # a sum of outer products is positive semidefinite; where M is huge (moments of a
    # few collinear samples) the sum above cancels, and rounding can leave eigenvalues
    # below -reg_covar: those are set to 0 (the residuals vanish along them)
    w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    cancelled = w[:, 0] < -0.5 * reg_covar
    if np.any(cancelled):
        cov[cancelled] = (V[cancelled] * np.maximum(w[cancelled], 0.0)[:, None]) \
            @ np.swapaxes(V[cancelled], 1, 2)
    return _regularized(cov, reg_covar)


def _inverse_noise_scale(state, velocity, attractor, settings, use_distance):
    """Per-sample variance factor ``s_i^2`` of the inverse residuals.

    ``Cov(e_i | c) = s_i^2 Sigma_c`` with ``s_i^2 = (|xi_dot_i|^2 + delta_v)
    (|xi_i - xi*_old|^2 + delta_d)``: a linear inverse model is trusted most
    for slow samples near the current attractor estimate. The factor is frozen
    at the previous attractor (iteratively reweighted least squares), so the
    M-step stays the convex problem of eq. 12.
    """
    scale = np.sum(velocity ** 2, axis=1) + settings.speed_offset
    if use_distance:
        scale = scale * (np.sum((state - attractor) ** 2, axis=1) + settings.dist_offset)
    return scale


_RESET_SHIFT = 10.0  # an attractor step this many attractor_tol re-opens a settled P search


def _lyapunov_refinement(moments, M, v, noise_prec, params, settings, memory, P):
    """The likelihood refinement of ``P`` (:func:`~lpv_estimators.lpv.lyapunov_step.refine_lyapunov`).

    One line-searched step from ``P`` on the constrained forward M-step's
    fit at the current attractor (``moments``: ``(S_dd, S_vd, S_vv)``;
    ``noise_prec``: the noise precisions that M-step weighs by). Returns the
    new ``P`` and ``(A, cuts)``, the forward M-step solved under it.
    """
    search = memory.lyapunov_search
    diagnostics = memory.diagnostics
    n_samples = M[:, 0, 0].sum()

    def evaluate(P):
        cuts = None if memory.forward_cuts is None else list(memory.forward_cuts)
        A, cuts = m_step_forward(
            None, None, None, None, noise_prec, settings.eps, settings.solver, cuts,
            constraint=LyapunovConstraint(P), diagnostics=diagnostics, moments=moments[:2],
            previous=params.A)
        return forward_objective(A, moments, noise_prec), (A, cuts)

    def gradient(P, solution):
        return lyapunov_gradient(solution[0], P, moments, noise_prec, settings.eps)

    # what the constraints cost in the data's own terms: the unwhitened residual over
    # the unconstrained optimum's, against the velocities' variance
    eye = np.broadcast_to(np.eye(P.shape[0]), noise_prec.shape)
    free = forward_objective(free_systems(*moments[:2]), moments, eye)
    mean_v = M[:, 0, v].sum(axis=0) / n_samples
    spread = np.trace(M[:, v, v].sum(axis=0)) - n_samples * mean_v @ mean_v

    def done(value, solution):
        return forward_objective(solution[0], moments, eye) - free <= (
            settings.lyapunov_cost_tol * spread)

    steps, refused = search.n_steps, search.n_refused
    P, _, solution = refine_lyapunov(
        P, *evaluate(P), evaluate, gradient, search,
        tol=2.0 * n_samples * settings.lyapunov_tol, done=done)
    diagnostics.n_lyapunov_steps += search.n_steps - steps
    diagnostics.n_lyapunov_refused += search.n_refused - refused
    return P, solution


def m_step(alpha, state, velocity, resp, params, settings, memory=None, first=False,
           attractor_penalty=None, features=None, lyapunov_rows=None):
    """One full M-step; returns new parameters and the updated :class:`MStepMemory`.

    ``memory``: the previous M-step's of the same run (None: a new one).
    ``attractor_penalty`` ``(H, g)`` adds ``xi*^T H xi* / 2 + g^T xi*`` to the
    attractor step (see :func:`m_step_inverse`). ``features``: the samples'
    :class:`~lpv_estimators.lpv.features.QuadraticFeatures` (built when not
    given), from which every sum over samples is one matrix product;
    ``lyapunov_rows``: their :func:`lyapunov_subset` (found when not given).
    Both depend on the samples only, so a fit passes them to every M-step.

    Order: Gaussians; the Lyapunov matrix (``lyapunov="learned"``, at the
    current attractor: the descent of the demonstrations; ``"likelihood"``:
    that ``P`` at the first M-step only); the attractor with the inverse
    dynamics under that ``P``; with ``"likelihood"``, one step on ``P`` for
    the forward fit at the new attractor (whose forward M-step it solves);
    the forward dynamics under the final ``P``; the noise covariances.
    """
    features = features if features is not None else QuadraticFeatures(alpha, state, velocity)
    x, v = features.state, features.velocity
    M = features.moments(resp)
    weights, means, covariances = gaussians_from_moments(M, features.alpha, settings.reg_covar)
    attractor = params.attractor
    inverse_cov = params.inverse_covariances
    mode = settings.attractor_estimator
    memory = memory if memory is not None else MStepMemory(SolverDiagnostics(settings.solver))
    settled = memory.attractor_shift < settings.attractor_tol
    lyapunov_matrix = params.lyapunov_matrix
    diagnostics = memory.diagnostics
    if settings.lyapunov == "learned" or (settings.lyapunov == "likelihood" and first):
        if first or not settled:
            # the descent P depends on the data and the attractor only: refreshed while
            # it moves ("learned"); the likelihood refinement starts from the first one
            lyapunov_matrix, memory.lyapunov_cuts = m_step_lyapunov(
                state, velocity, attractor, settings.lyapunov_ridge, settings.solver,
                lyapunov_matrix, memory.lyapunov_cuts, margin=settings.lyapunov_margin,
                diagnostics=diagnostics, subset=lyapunov_rows)
    constraint = replace(params, lyapunov_matrix=lyapunov_matrix).constraint
    if settings.fixed_attractor is None and (first or mode != "likelihood") and not settled:
        if mode == "inverse":
            W = (resp.sum(axis=0) / resp.shape[0])[:, None, None] * np.eye(state.shape[1])
        else:
            W = np.linalg.inv(inverse_cov)
        resp_inv = resp
        if mode == "inverse-hetero":
            resp_inv = resp / _inverse_noise_scale(
                state, velocity, attractor, settings,
                use_distance=not first or settings.attractor_init == "sink",
            )[:, None]
        # a sample at rest says only "this is an equilibrium": away from the
        # attractor (a pause, or an HMM subtask's boundary sample that belongs
        # to the previous subtask) it would drag the attractor to itself
        resting = np.sum(velocity ** 2, axis=1) <= STATIONARY_SPEED ** 2
        if np.any(resting):
            resp_inv = np.where(resting[:, None], 0.0, resp_inv)
        previous = attractor
        M_inv = features.moments(resp_inv)
        attractor, B, memory.inverse_cuts = m_step_inverse(
            state, velocity, resp_inv, W, settings.eps_inv, settings.solver,
            memory.inverse_cuts, constraint=constraint, diagnostics=diagnostics,
            attractor_penalty=attractor_penalty,
            moments=(M_inv[:, 0, 0], M_inv[:, 0, v], M_inv[:, 0, x], M_inv[:, v, v],
                     M_inv[:, x, v]),
        )
        if not first:
            memory.attractor_shift = float(np.linalg.norm(attractor - previous))
        # maximum-likelihood Sigma_c under the (scaled) residual model
        zero = np.zeros_like(attractor)
        inverse_cov = residual_covariances(
            _centred(M_inv, x, x, attractor, attractor), _centred(M_inv, x, v, attractor, zero),
            M_inv[:, v, v], B, M[:, 0, 0], settings.reg_covar)
    noise_prec = np.linalg.inv(params.noise_covariances)
    if settings.fixed_attractor is None and mode == "likelihood" and not first:
        attractor = m_step_attractor(state, velocity, resp, params.A, noise_prec)
    sdd = _centred(M, x, x, attractor, attractor)
    svd = _centred(M, v, x, np.zeros_like(attractor), attractor)
    refined = None
    if settings.lyapunov == "likelihood":
        search = memory.lyapunov_search
        if search is None:
            search = memory.lyapunov_search = LyapunovSearch()
        if settings.fixed_attractor is None and (
                memory.attractor_shift > _RESET_SHIFT * settings.attractor_tol):
            search.settled = False  # the objective has moved with the attractor
        if not search.settled:
            lyapunov_matrix, refined = _lyapunov_refinement(
                (sdd, svd, M[:, v, v]), M, v, noise_prec, params, settings, memory,
                lyapunov_matrix)
            constraint = LyapunovConstraint(lyapunov_matrix)
    if refined is not None:
        # the refinement solved this very problem (same moments, P and noise)
        A, memory.forward_cuts = refined
    else:
        A, memory.forward_cuts = m_step_forward(
            state, velocity, resp, attractor, noise_prec, settings.eps, settings.solver,
            memory.forward_cuts, constraint=constraint, diagnostics=diagnostics,
            moments=(sdd, svd), previous=params.A,
        )
    noise = residual_covariances(M[:, v, v], svd, sdd, A, M[:, 0, 0], settings.reg_covar)
    new = replace(params, weights=weights, means=means, covariances=covariances,
                  attractor=attractor, A=A, noise_covariances=noise,
                  inverse_covariances=inverse_cov, lyapunov_matrix=lyapunov_matrix)
    return new, memory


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
    their goal) and an even spread over the samples sorted by position, so
    the choice depends on the set of samples, not on their order. ``ends``
    (indices of the demonstrations' last samples, when known) are always
    candidates.
    """
    n_samples = state.shape[0]
    if n_samples < 3:
        return state.mean(axis=0)
    k = min(n_samples - 1, max(5, min(n_samples // 100, 500)))  # 1% of the samples, <= 500
    if n_samples <= n_candidates:
        candidates = np.arange(n_samples)
    else:
        speed = np.linalg.norm(velocity, axis=1)
        by_position = np.lexsort(state.T[::-1])
        by_speed = np.lexsort(tuple(state.T[::-1]) + (speed,))  # ties by position
        half = n_candidates // 2
        spread = by_position[np.linspace(0, n_samples - 1, half).astype(int)]
        candidates = np.union1d(by_speed[:half], spread)
    if ends is not None:
        candidates = np.union1d(candidates, np.asarray(ends, dtype=int))
    # the queries in this thread: inside a search that joblib parallelizes (on dask,
    # say) kneighbors would submit them as nested tasks, while holding the lock
    with sklearn_lock(), parallel_config(backend="sequential"):
        _, idx = NearestNeighbors(n_neighbors=k + 1).fit(state).kneighbors(state[candidates])
    towards = state[candidates][:, None, :] - state[idx]  # neighbour -> candidate
    dist = np.linalg.norm(towards, axis=2)
    v = velocity[idx]
    valid = dist > 0
    along = np.where(valid, np.sum(towards * v, axis=2) / np.where(valid, dist, 1.0), 0.0)
    speed = np.where(valid, np.linalg.norm(v, axis=2), 0.0).sum(axis=1)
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


def initial_params(state, resp, settings, velocity=None):
    """Starting point: the initial attractor, identity noise.

    Without ``velocity`` the ``"sink"`` initialization falls back to the mean.
    """
    n_comp = resp.shape[1]
    n = state.shape[1]
    attractor = initial_attractor(state, velocity, settings)
    eye = np.broadcast_to(np.eye(n), (n_comp, n, n)).copy()
    return LPVParams(
        weights=np.full(n_comp, 1.0 / n_comp), means=None, covariances=None,
        attractor=np.asarray(attractor, dtype=float), A=eye.copy(),
        noise_covariances=eye.copy(), inverse_covariances=eye.copy(),
    )


class LPVRun:
    """The state of one LPV-EM run between its E- and M-steps.

    Built with the first M-step (from initial responsibilities); then
    :meth:`expectation` and :meth:`maximization` are :func:`em_loop`'s two
    steps. ``params`` (:class:`LPVParams`) and ``memory``
    (:class:`MStepMemory`) are the run's current parameters and what the
    next M-step starts from; ``features`` and ``lyapunov_rows`` depend on the
    samples only and serve every step.
    """

    def __init__(self, alpha, state, velocity, resp, settings):
        self.samples = (alpha, state, velocity)
        self.settings = settings
        self.features = QuadraticFeatures(alpha, state, velocity)
        self.lyapunov_rows = lyapunov_subset(state)
        initial = initial_params(state, resp, settings, velocity=velocity)
        self.params, self.memory = self._m_step(resp, initial, None, first=True)

    def _m_step(self, resp, params, memory, first=False):
        return m_step(*self.samples, resp, params, self.settings, memory, first=first,
                      features=self.features, lyapunov_rows=self.lyapunov_rows)

    def expectation(self):
        """``(lower bound, responsibilities)`` at the current parameters."""
        resp, lower_bound = e_step(*self.samples, self.params, self.features)
        return lower_bound, resp

    def maximization(self, resp):
        """Update the parameters from the responsibilities ``resp``."""
        self.params, self.memory = self._m_step(resp, self.params, self.memory)


def fit_lpv_em(alpha, state, velocity, resp, settings, max_iter, tol):
    """Run LPV-EM from initial responsibilities.

    Returns
    -------
    EMResult
        ``params`` (LPVParams) and the mean per-sample log-likelihood at them.
    """
    run = LPVRun(alpha, state, velocity, resp, settings)
    monitor = em_loop(run.expectation, run.maximization, max_iter, tol)
    return EMResult(run.params, monitor, run.memory.diagnostics)
