"""The blocks of the LPV-EM M-step, each one least-squares problem.

Notation: ``state`` is xi, ``velocity`` is xi_dot, ``resp`` the
responsibilities ``P(C_i = c)`` of eq. 9. Every matrix problem is the
weighted least squares ``sum_i r_i (y_i + M u_i)^T W (y_i + M u_i)`` in
``vec(M)`` (row-major), with Hessian ``kron(W, S_uu)`` and linear term
``vec(W S_yu)``, solved under stability LMIs by
:func:`~lpv_estimators._core.stable_qp.solve_stable_lsq`:

* :func:`m_step_inverse` -- the attractor and the inverse dynamics (eq. 12);
* :func:`m_step_forward` -- the forward dynamics given the attractor (their
  unconstrained optima :func:`free_systems`; the moments of their prior
  :func:`prior_moments`);
* :func:`m_step_attractor` -- the attractor of the forward likelihood;
* :func:`gaussians_from_moments`, :func:`residual_covariances` -- the
  closed-form Gaussians of the scheduling parameters and of the residuals.

Each reads the weighted moments of the samples (:func:`centred_moments`
shifts them); the order they run in, and what one M-step hands to the next,
is :mod:`~lpv_estimators.lpv.mstep`'s.
"""

import numpy as np
import scipy.linalg

from .lyapunov_step import residual_moments
from ..policy.gaussian import row_chunks
from ..policy.lyapunov import LyapunovConstraint, StabilityRepairError
from .._core.qp_backend import QPSolverError
from .._core.stable_qp import solve_stable_lsq

__all__ = ["centred_moments", "free_systems", "gaussians_from_moments", "m_step_attractor",
           "m_step_forward", "m_step_inverse", "prior_moments", "dynamics_prior_for",
           "residual_covariances", "DYNAMICS_PRIOR"]

#: the systems' prior weight ``dynamics_prior="auto"`` uses from 3-D on (see dynamics_prior_for)
DYNAMICS_PRIOR = 0.003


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

    The components decouple. A component whose moments hold next to nothing
    keeps ``previous`` (the identity without it), repaired under the current
    constraint. A component whose unconstrained least-squares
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
    empty = _empty_components(sdd)
    if empty.any():  # nothing to fit: the last system (or a decay at the data's pace)
        kept = previous[empty] if previous is not None else np.broadcast_to(
            np.eye(n), (int(empty.sum()), n, n))
        A[empty] = constraint.certify(kept, eps)[0]
    violated = np.flatnonzero((constraint.margin(A) < eps) & ~empty)
    if len(violated):
        size = n * n
        H = scipy.linalg.block_diag(*[np.kron(noise_precisions[c], sdd[c]) for c in violated])
        q = np.concatenate([(noise_precisions[c] @ svd[c]).ravel() for c in violated])
        blocks = [(k * size, n) for k in range(len(violated))]
        try:
            res = solve_stable_lsq(H, q, blocks, eps=eps, solver=solver,
                                   cuts=[cuts[c] for c in violated], constraint=constraint)
        except (QPSolverError, StabilityRepairError, np.linalg.LinAlgError):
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


def _empty_components(sdd):
    """The components whose moments ``S_dd`` hold next to nothing (a trace at most 1e-12
    of the largest): their systems are not determined by the data, and rounding can
    leave their moments indefinite, which would make the interior point's start singular."""
    trace = np.trace(sdd, axis1=1, axis2=2)
    return ~(trace > 1e-12 * max(float(np.max(trace)), 0.0))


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


def centred_moments(M, cols_a, cols_b, shift_a, shift_b):
    """``sum_i r_i (a_i - shift_a)(b_i - shift_b)^T`` per component, from the moments of ``z``."""
    S = M[:, cols_a, cols_b]
    S = S - M[:, 0, cols_a][:, :, None] * shift_b[None, None, :]
    S = S - shift_a[None, :, None] * M[:, 0, cols_b][:, None, :]
    return S + M[:, 0, 0, None, None] * np.outer(shift_a, shift_b)


def prior_moments(sdd, svd, svv, counts, strength):
    """The forward moments ``(S_dd, S_vd, S_vv)`` with the pseudo-samples of the systems' prior.

    The prior of every ``A_c`` is centred on the identity: ``xi_dot = -(xi - xi*)``,
    a decay at the data's own time scale (the units are the standardized ones,
    :class:`~lpv_estimators._core.units.Standardizer`). It is worth ``strength``
    times the component's count ``counts[c]`` of samples, one at unit distance
    along every axis (``S_dd += k I``, ``S_vd -= k I``, ``S_vv += k I``, ``k = strength
    counts[c]``), weighed by the component's noise like the data. Where the samples determine a
    direction, it hardly moves the fit; where they leave one undetermined (a single
    demonstration: nothing says how the motion turns back to the path), the least
    squares nearest the origin would decay there at the bare margin ``eps``, and
    rollouts that start off the data crawl home. The prior makes them decay at the
    data's pace instead. ``strength = 0``: the moments as they are (the paper's
    M-step).
    """
    if strength == 0:
        return sdd, svd, svv
    k = (strength * np.asarray(counts, dtype=float))[:, None, None] * np.eye(sdd.shape[1])
    return sdd + k, svd - k, svv + k


def dynamics_prior_for(dynamics_prior, n_state):
    """The prior weight a fit uses: ``"auto"`` is ``DYNAMICS_PRIOR`` from 3-D on, else 0.

    In 3-D and above demonstrations often leave directions the samples hardly
    move along (a plane, one demonstration, the approach to the goal along one
    line, rest points scattered around it), and the prior brings rollouts off
    them home. On 2-D LASA, whose demonstrations cover their plane, it did not
    help: it only moved EM's path (the user guide's "The systems' prior").
    """
    if isinstance(dynamics_prior, str):
        return DYNAMICS_PRIOR if n_state >= 3 else 0.0
    return float(dynamics_prior)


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
    cov = residual_moments(S_uu, S_uw, S_ww, M) \
        / (normalizer + 10 * np.finfo(float).eps)[:, None, None]
    # a sum of outer products is positive semidefinite; where M is huge (moments of a
    # few collinear samples) the sum above cancels, and rounding can leave eigenvalues
    # below -reg_covar: those are set to 0 (the residuals vanish along them)
    w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
    cancelled = w[:, 0] < -0.5 * reg_covar
    if np.any(cancelled):
        cov[cancelled] = (V[cancelled] * np.maximum(w[cancelled], 0.0)[:, None]) \
            @ np.swapaxes(V[cancelled], 1, 2)
    return _regularized(cov, reg_covar)
