"""A strictly feasible near-optimum and the active directions of a block-LMI least squares.

:func:`~lpv_estimators._stable_qp.solve_stable_lsq` minimizes
``f(z) = 0.5 z^T H z + q^T z`` subject to ``M_k^T P + P M_k >= eps P`` on
square blocks ``M_k`` of ``z``. With ``P = R^T R`` and ``N_k = R M_k R^{-1}``
the constraint is ``S_k(z) = (N_k + N_k^T) / 2 - eps / 2 I >= 0``, affine in
``z``. This module follows the central path of the log-barrier problem

    minimize  t f(z) - sum_k log det S_k(z),      t -> infinity,

by damped Newton steps (Boyd & Vandenberghe, *Convex Optimization*, 11.3):
affine invariant, so the result does not depend on how badly the data
condition ``H`` (local demonstrations are nearly one-dimensional: condition
numbers of 1e8-1e10 are common, where first-order methods need thousands of
iterations). It starts from the closed-form projection of the unconstrained
minimizer onto the LMI set (:func:`project_onto_lmi`, pushed slightly
inside) and stops when the duality gap ``K n / t`` is below a relative
tolerance. Two things come out (:class:`BarrierPoint`):

* a point that satisfies every LMI strictly, within the gap of the optimum:
  a certified answer whatever the QP solver does;
* the *active directions*: eigenvectors of ``S_k`` whose eigenvalue has
  fallen to the barrier scale. The multiplier of a block is
  ``S_k^{-1} / t``, a sum of the outer products of these vectors, so the QP
  cut along them has the LMI problem's optimum as its own (same KKT
  conditions), and the QP solver's cutting-plane loop needs about one round.

Independent blocks (a block-diagonal ``H`` and no free variables: the
forward and Lyapunov M-steps) are solved as a batch of small problems.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["BarrierPoint", "barrier_stable_lsq", "project_onto_lmi"]

_BACKTRACK = 0.5
_ARMIJO = 0.25
_CENTRED = 1e-2  # half the squared Newton decrement at which a point counts as centred
_T0_FACTOR = 100.0  # the start is far from the central path's start: begin further along


@dataclass
class BarrierPoint:
    """Result of :func:`barrier_stable_lsq`.

    Attributes
    ----------
    x : ndarray of shape (n_variables,)
        Strictly feasible point within the duality gap of the optimum.
    directions : list of ndarray of shape (n_active, n)
        Unit whitened directions per block where the LMI is active.
    n_newton : int
        Newton steps taken (the largest over independent blocks).
    converged : bool
    """

    x: np.ndarray
    directions: list
    n_newton: int
    converged: bool


def project_onto_lmi(N, eps):
    """Frobenius projection of a stack of matrices onto ``N + N^T >= eps I``.

    Keeps the antisymmetric part and raises the eigenvalues of the symmetric
    part to ``eps / 2``.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators._lmi_barrier import project_onto_lmi
    >>> N = np.array([[[-1.0, 2.0], [0.0, 1.0]]])
    >>> proj = project_onto_lmi(N, 0.2)
    >>> bool(np.linalg.eigvalsh(proj[0] + proj[0].T)[0] >= 0.2 - 1e-12)
    True
    >>> np.allclose(proj[0] - proj[0].T, N[0] - N[0].T)   # skew part kept
    True
    """
    N = np.asarray(N, dtype=float)
    sym = 0.5 * (N + np.swapaxes(N, -1, -2))
    w, V = np.linalg.eigh(sym)
    raised = np.maximum(w, 0.5 * eps)
    return N - sym + (V * raised[..., None, :]) @ np.swapaxes(V, -1, -2)


def _whitening_matrices(constraint):
    """``F`` (vec(M) -> vec(sym(R M R^{-1}))) and the identity, row-major."""
    n = constraint.n
    perm = np.eye(n * n).reshape(n, n, n, n).transpose(1, 0, 2, 3).reshape(n * n, n * n)
    sym = 0.5 * (np.eye(n * n) + perm)
    if constraint.is_identity:
        return sym, None
    R, R_inv = constraint._R, constraint._R_inv
    return sym @ np.kron(R, R_inv.T), (R, R_inv)


class _Batch:
    """``G`` problems of the same shape: Hessians ``(G, m, m)``, blocks at ``starts``."""

    def __init__(self, H, q, starts, n, eps, constraint):
        self.H, self.q, self.n, self.eps = H, q, n, eps
        self.idx = (np.asarray(starts)[:, None] + np.arange(n * n))  # (K, n^2)
        self.F, self.whiten = _whitening_matrices(constraint)
        self.shift = 0.5 * eps * np.eye(n)

    def slack(self, z):
        """``S_k(z)``, shape (G, K, n, n)."""
        M = z[:, self.idx].reshape(z.shape[0], -1, self.n, self.n)
        if self.whiten is not None:
            R, R_inv = self.whiten
            M = R @ M @ R_inv
        return 0.5 * (M + np.swapaxes(M, -1, -2)) - self.shift

    def objective(self, z):
        Hz = (self.H @ z[..., None])[..., 0]
        return np.sum(z * (0.5 * Hz + self.q), axis=1)

    def log_barrier(self, z):
        """``-sum_k log det S_k`` per problem (inf where infeasible)."""
        w = np.linalg.eigvalsh(self.slack(z))  # (G, K, n)
        feasible = np.all(w > 0, axis=(1, 2))
        logdet = np.sum(np.log(np.where(w > 0, w, 1.0)), axis=(1, 2))
        return np.where(feasible, -logdet, np.inf)

    def newton_step(self, z, t):
        """Newton direction and decrement of ``t f - sum log det S``."""
        G, m = z.shape
        S_inv = np.linalg.inv(self.slack(z))  # (G, K, n, n), symmetric
        K = S_inv.shape[1]
        nn = self.n * self.n
        grad = t[:, None] * ((self.H @ z[..., None])[..., 0] + self.q)
        hess = t[:, None, None] * self.H
        vec_inv = S_inv.reshape(G, K, nn)
        grad_b = -vec_inv @ self.F  # (G, K, n^2): -F^T vec(S^{-1})
        kron = (S_inv[..., :, None, :, None] * S_inv[..., None, :, None, :]).reshape(G, K, nn, nn)
        hess_b = self.F.T @ kron @ self.F
        if K == 1 and m == nn:  # one block that is the whole problem
            grad += grad_b[:, 0]
            hess = hess + hess_b[:, 0]
        else:
            hess = hess.copy()
            for k in range(K):
                cols = self.idx[k]
                grad[:, cols] += grad_b[:, k]
                hess[:, cols[:, None], cols[None, :]] += hess_b[:, k]
        try:
            step = -np.linalg.solve(hess, grad[..., None])[..., 0]
        except np.linalg.LinAlgError:  # a numerically singular Hessian (e.g. samples at rest)
            step = -(np.linalg.pinv(hess, hermitian=True) @ grad[..., None])[..., 0]
        return step, -np.sum(grad * step, axis=1)


def barrier_stable_lsq(H, q, starts, n, eps, constraint, *, x0, gap_tol=1e-7,
                       max_newton=400, growth=30.0):
    """Log-barrier path following for ``min f`` under the block LMIs of ``constraint``.

    Parameters
    ----------
    H : ndarray of shape (n_variables, n_variables)
        Symmetric positive definite (the caller adds a ridge); scaled to a
        unit largest entry by the caller.
    q : ndarray of shape (n_variables,)
    starts : list of int
        First index of every constrained ``n x n`` block.
    n : int
        Block size.
    eps : float
        LMI margin.
    constraint : LyapunovConstraint
    x0 : ndarray of shape (n_variables,)
        The unconstrained minimizer; its projection onto the LMI set, pushed
        inside, is the starting point.
    gap_tol : float
        Duality gap, relative to what the constraints cost (``f`` minus its
        unconstrained minimum), at which the path ends.
    max_newton : int
        Budget of Newton steps.
    growth : float
        Factor by which ``t`` grows between centring steps.

    Returns
    -------
    BarrierPoint
    """
    n_var, size = len(q), n * n
    starts = list(starts)
    idx = (np.asarray(starts)[:, None] + np.arange(size)).ravel()
    off_blocks = H.copy()
    for start in starts:
        off_blocks[start:start + size, start:start + size] = 0.0
    independent = len(idx) == n_var and not np.any(off_blocks)
    if independent:  # a batch of one-block problems
        H_b = np.stack([H[s:s + size, s:s + size] for s in starts])
        q_b = np.stack([q[s:s + size] for s in starts])
        z = np.stack([x0[s:s + size] for s in starts])
        local = [0]
    else:
        H_b, q_b, z, local = H[None], q[None], np.array(x0, dtype=float)[None], starts
    batch = _Batch(H_b, q_b, local, n, eps, constraint)
    f_free = batch.objective(z)  # at the unconstrained minimizer: a lower bound
    z = _feasible_start(z, batch, constraint)
    barrier_dim = len(local) * n
    # the start's suboptimality bounds the first gap: t0 = K n / (f(z0) - f_free)
    f_scale = np.maximum(1.0, np.abs(f_free))
    t = _T0_FACTOR * barrier_dim / np.maximum(batch.objective(z) - f_free, 1e-12 * f_scale)
    finished = np.zeros(len(z), dtype=bool)
    n_newton = 0
    while n_newton < max_newton:
        step, decrement = batch.newton_step(z, t)
        centred = decrement / 2 <= _CENTRED
        # the gap measured against what the constraints cost: f(z) - f_free
        excess = np.maximum(batch.objective(z) - f_free, 1e-12 * f_scale)
        finished |= centred & (barrier_dim / t <= gap_tol * excess)
        t = np.where(centred & ~finished, t * growth, t)
        if np.all(finished):
            break
        moving = ~centred & ~finished
        if np.any(moving):
            z = _line_search(batch, z, step, decrement, t, ~moving)
            n_newton += 1
    converged = bool(np.all(finished))
    S = batch.slack(z)
    w, V = np.linalg.eigh(S)  # (G, K, n) ascending
    directions = []
    for g in range(len(z)):
        for k in range(len(local)):
            scale = max(w[g, k, -1], 0.5 * eps)
            active = w[g, k] <= 1e-3 * scale
            directions.append(np.ascontiguousarray(V[g, k][:, active].T))
    x = np.empty(n_var)
    if independent:
        for k, s in enumerate(starts):
            x[s:s + size] = z[k]
    else:
        x = z[0]
    return BarrierPoint(x, directions, n_newton, converged)


def _feasible_start(z, batch, constraint):
    """The projection of ``z``'s blocks onto the LMI set with margin ``2 eps``."""
    z = z.copy()
    n = batch.n
    for k in range(batch.idx.shape[0]):
        cols = batch.idx[k]
        M = z[:, cols].reshape(-1, n, n)
        N = constraint.whiten(M)
        N = project_onto_lmi(N, 2.0 * batch.eps + 1e-12)
        z[:, cols] = constraint.unwhiten(N).reshape(-1, n * n)
    return z


def _line_search(batch, z, step, decrement, t, done):
    """Backtracking on ``t f - sum log det S`` per problem, staying strictly feasible."""
    tt = t.reshape(-1)
    value = tt * batch.objective(z) + batch.log_barrier(z)
    alpha = np.where(done, 0.0, 1.0)
    for _ in range(60):
        trial = z + alpha[:, None] * step
        new = tt * batch.objective(trial) + batch.log_barrier(trial)
        ok = np.isfinite(new) & (new <= value - _ARMIJO * alpha * decrement + 1e-12 * np.abs(value))
        ok |= alpha == 0.0
        if np.all(ok):
            break
        alpha = np.where(ok, alpha, alpha * _BACKTRACK)
    else:
        alpha = np.where(ok, alpha, 0.0)
    return z + alpha[:, None] * step
