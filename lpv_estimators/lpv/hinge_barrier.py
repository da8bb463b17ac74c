"""The exact minimizer of a hinge loss plus a ridge over ``P >= I``.

The Lyapunov step of LPV-EM (:func:`~lpv_estimators.lpv.lyapunov_step.m_step_lyapunov`)
minimizes, over symmetric ``P``,

    f(P) = sum_i max(0, <S_i, P>) + lam |P - I|_F^2    subject to  P >= I,

a quadratic program in ``(P, t)`` with one linear matrix inequality once
each hinge gets its epigraph variable: ``min sum_i t_i + lam |P - I|^2``
with ``t_i >= 0``, ``t_i >= <S_i, P>``. This module solves it by a
primal-dual interior-point method (Mehrotra's predictor-corrector; the HKM
direction on the LMI, as :mod:`~lpv_estimators._core.lmi_barrier`). The ``2 N``
scalar slacks are eliminated from every Newton system, which leaves a dense
system in the ``n (n + 1) / 2`` entries of ``P``: each step costs
``O(N n^4)``, and 10-30 steps reach a duality gap of ``1e-9`` of the
objective, whatever the conditioning. Every iterate is strictly feasible
(``P > I``), so any iterate is a valid Lyapunov matrix.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["HingePoint", "hinge_lmi", "hinge_objective", "screened_hinge_lmi"]

_STEP = 0.98  # fraction of the step to the boundary of the cones
_DUAL_TOL = 1e-9  # dual residual relative to 1 + |the gradient's parts|
_T_OFFSET = 0.1  # t starts this far above max(0, s): 15% fewer Newton steps than 1 on LASA


@dataclass
class HingePoint:
    """Result of :func:`hinge_lmi`.

    Attributes
    ----------
    P : ndarray of shape (n, n)
        Symmetric with ``P - I`` positive definite.
    value : float
        ``f(P)``.
    n_newton : int
    converged : bool
        The duality gap and the dual residual reached their tolerances.
    """

    P: np.ndarray
    value: float
    n_newton: int
    converged: bool


def _symmetric_basis(n):
    """``E`` of shape (n^2, n (n + 1) / 2): ``vec(P) = E p`` for the upper triangle ``p``."""
    rows, cols = np.triu_indices(n)
    E = np.zeros((n * n, len(rows)))
    E[rows * n + cols, np.arange(len(rows))] = 1.0
    E[cols * n + rows, np.arange(len(rows))] = 1.0
    return E


def hinge_objective(S, lam, P, linear=None):
    """``f(P)`` for rows ``S`` of shape (N, n^2) (row-major ``vec(S_i)``)."""
    n = P.shape[0]
    value = np.maximum(S @ P.ravel(), 0.0).sum() + lam * np.sum((P - np.eye(n)) ** 2)
    return float(value + (0.0 if linear is None else linear @ P.ravel()))


def screened_hinge_lmi(S, lam, P0, band=0.05, min_rows=16):
    """:func:`hinge_lmi` with the hinges far from their kink at ``P0`` held fixed.

    A hinge with ``|<S_i, P0>| > band |S_i| |P0|`` is taken as linear
    (``<S_i, P>`` where positive, 0 where negative), and the interior point
    runs on the others only (a minority of the samples once EM has moved
    ``P`` near its optimum). The answer is then checked: if every fixed hinge
    kept its sign at the new ``P``, the KKT conditions of the full problem
    hold (a fixed hinge's subgradient is 1 or 0), so it is the full problem's
    optimum; otherwise the full problem is solved from it.

    Returns
    -------
    HingePoint
        Of the full problem.
    """
    s = S @ P0.ravel()
    width = band * np.linalg.norm(S, axis=1) * np.linalg.norm(P0)
    near, above = np.abs(s) <= width, s > width
    if near.sum() >= min_rows:
        point = hinge_lmi(S[near], lam, P0, linear=S[above].sum(axis=0))
        s = S @ point.P.ravel()
        if point.converged and np.all(s[above] >= 0) and np.all(s[~(near | above)] <= 0):
            return HingePoint(point.P, hinge_objective(S, lam, point.P), point.n_newton, True)
        P0 = point.P if point.converged else P0
    return hinge_lmi(S, lam, P0)


def _start(P0, n):
    """A strictly feasible start: ``P0``'s eigenvalues raised to 1.1 at least."""
    w, V = np.linalg.eigh(0.5 * (P0 + P0.T))
    return (V * np.maximum(w, 1.0) + 0.1 * V) @ V.T


def hinge_lmi(S, lam, P0=None, *, linear=None, gap_tol=1e-8, max_newton=80):
    """Minimize ``sum_i max(0, <S_i, P>) + <C, P> + lam |P - I|_F^2`` over ``P >= I``.

    Parameters
    ----------
    S : ndarray of shape (N, n^2)
        Row-major ``vec(S_i)`` of symmetric matrices ``S_i``; ``N >= 1``.
    lam : float
        Ridge weight, > 0.
    P0 : ndarray of shape (n, n), optional
        Warm start (any symmetric matrix; raised inside the feasible set).
    linear : ndarray of shape (n^2,), optional
        Row-major ``vec(C)`` of a symmetric ``C`` (default 0).
    gap_tol : float
        Duality gap relative to ``max(1, f)`` at which the method stops.
    max_newton : int
        Budget of Newton steps.

    Returns
    -------
    HingePoint

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.lpv.hinge_barrier import hinge_lmi
    >>> S = np.array([[1.0, 0.0, 0.0, -2.0]])  # <S, P> = P_00 - 2 P_11
    >>> point = hinge_lmi(S, 0.1)
    >>> bool(np.linalg.eigvalsh(point.P)[0] >= 1.0), point.converged
    (True, True)
    """
    n = int(round(np.sqrt(S.shape[1])))
    E = _symmetric_basis(n)
    A = S @ E  # (N, m): <S_i, P> = A_i . p
    eye = np.eye(n).ravel()
    H = 2.0 * lam * (E.T @ E)  # the ridge's Hessian in p; its gradient H p - g
    g = 2.0 * lam * (E.T @ eye) - (0.0 if linear is None else E.T @ linear)
    p = E.T @ _start(np.eye(n) if P0 is None else P0, n).ravel() / np.diag(E.T @ E)
    X = (E @ p).reshape(n, n) - np.eye(n)
    s = A @ p
    # the scalar slacks x = (t, u = t - s) and their multipliers w = (z, y), z + y = 1
    t = np.maximum(s, 0.0) + _T_OFFSET
    x = np.stack([t, t - s])
    w = np.full(x.shape, 0.5)
    Z = (np.sum(x * w) / x.size) * np.linalg.inv(X)
    order = x.size + n
    converged, n_newton = False, 0
    while n_newton < max_newton:
        value = x[0].sum() + lam * np.sum((E @ p - eye) ** 2) + (
            0.0 if linear is None else linear @ (E @ p))
        gap = np.sum(x * w) + np.sum(X * Z)
        ridge_grad, hinge_grad, lmi_grad = H @ p - g, A.T @ w[1], E.T @ Z.ravel()
        r_p = ridge_grad + hinge_grad - lmi_grad
        scale = 1.0 + np.linalg.norm(ridge_grad) + np.linalg.norm(hinge_grad) + np.linalg.norm(
            lmi_grad)
        if gap <= gap_tol * max(1.0, value) and np.linalg.norm(r_p) <= _DUAL_TOL * scale:
            converged = True
            break
        if np.any(x == 0.0):
            # u = t - s recomputed exactly can round to 0 at a hinge: the Newton system
            # divides by it, and its step would not be finite (stop as for that step)
            break
        try:
            dp, dx, dw, dZ, a = _newton_step(A, E, H, X, Z, x, w, r_p, 1.0 - w.sum(axis=0),
                                             gap / order)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(dp)):
            break
        p, x, w, Z = p + a * dp, x + a * dx, w + a * dw, Z + a * dZ
        Z = 0.5 * (Z + Z.T)
        x[1] = x[0] - A @ p  # u = t - s exactly
        X = (E @ p).reshape(n, n) - np.eye(n)
        n_newton += 1
    P = (E @ p).reshape(n, n)
    return HingePoint(P, hinge_objective(S, lam, P, linear), n_newton, converged)


def _newton_step(A, E, H, X, Z, x, w, r_p, r_t, mu):
    """Mehrotra's predictor-corrector step: ``(dp, dx, dw, dZ, step length)``.

    With ``x = (t, u)``, ``du = dt - A dp``: ``dw`` follows from the
    linearized complementarity ``x w = target``, ``dt`` from the dual
    constraint ``dz + dy = r_t``, and ``dZ`` from the HKM linearization of
    ``X Z``; what remains is the system ``(H + A^T diag(c) A + E^T K E) dp =
    rhs`` in ``P``'s entries.
    """
    n = X.shape[0]
    X_inv = np.linalg.inv(X)
    # the LMI's barrier Hessian: <E_a, sym(X^-1 E_b Z)>, symmetric in (a, b); the
    # Kronecker product X^-1 (x) Z (row-major vec) spelled out, np.kron is slow here
    K = (X_inv[:, None, :, None] * Z[None, :, None, :]).reshape(n * n, n * n)
    barrier = E.T @ K @ E
    ratio = w / x
    D = ratio.sum(axis=0)
    along = ratio[1] / D  # dt = (...) + along * A dp
    M = H + (A.T * (ratio[1] * ratio[0] / D)) @ A + 0.5 * (barrier + barrier.T)

    def solve(target, corr, corr_Z):
        rhs = target - x * w - corr
        Y0 = target * X_inv - Z - 0.5 * (X_inv @ corr_Z + corr_Z.T @ X_inv)
        scaled = rhs / x
        dt0 = (scaled.sum(axis=0) - r_t) / D
        b = scaled[1] - ratio[1] * dt0
        dp = np.linalg.solve(M, -r_p - A.T @ b + E.T @ Y0.ravel())
        Adp = A @ dp
        dx = np.empty_like(x)
        dx[0] = dt0 + along * Adp
        dx[1] = dx[0] - Adp
        dw = scaled - ratio * dx
        dX = (E @ dp).reshape(n, n)
        dZ = Y0 - 0.5 * (X_inv @ dX @ Z + Z @ dX @ X_inv)
        return dp, dx, dw, dX, dZ

    def length(dx, dw, dX, dZ):
        return min(_ratio(x, dx), _ratio(w, dw),
                   _matrix_ratio(np.stack([X, Z]), np.stack([dX, dZ])))

    dp, dx, dw, dX, dZ = solve(0.0, 0.0, np.zeros((n, n)))
    a = min(1.0, length(dx, dw, dX, dZ))
    mu_aff = (np.sum((x + a * dx) * (w + a * dw)) + np.sum((X + a * dX) * (Z + a * dZ))) / (
        x.size + n)
    sigma = min(1.0, mu_aff / max(mu, 1e-300)) ** 3
    dp, dx, dw, dX, dZ = solve(sigma * mu, dx * dw, dX @ dZ)
    a = min(1.0, _STEP * length(dx, dw, dX, dZ))
    return dp, dx, dw, dZ, a


def _matrix_ratio(X, dX):
    """Largest ``a`` with ``X_k + a dX_k >= 0`` for every ``X_k > 0`` of a stack."""
    L_inv = np.linalg.inv(np.linalg.cholesky(X))
    low = np.linalg.eigvalsh(L_inv @ dX @ np.swapaxes(L_inv, 1, 2))[:, 0].min()
    return -1.0 / low if low < 0 else np.inf


def _ratio(x, dx):
    """Largest ``a`` with ``x + a dx >= 0`` elementwise for ``x > 0`` (inf if every ``a`` is)."""
    low = float(np.min(dx / x))
    return -1.0 / low if low < 0 else np.inf
