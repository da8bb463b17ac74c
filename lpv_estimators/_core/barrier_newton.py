"""The Newton steps of the block-LMI interior-point method, and when they may stop.

:func:`~lpv_estimators._core.lmi_barrier.barrier_stable_lsq` follows the
central path of ``min f(z) = 0.5 z^T H z + q^T z`` under the slacks
``S_k(z) = sym(R M_k R^{-1}) - eps / 2 I >= 0``. This module holds what one
step of it needs: :class:`_Problem` (a batch of problems of one shape: their
slacks, objective and the adjoint of the constraint map, and the Newton
systems solved by their structure), ``_mehrotra_step`` (Mehrotra's
predictor-corrector in the HKM direction, with the step length to the cones'
boundary), and ``_distance``, how far a primal-dual point is from the
tolerances on the duality gap and the dual residual.

Apart from where the iteration starts and which iterate it keeps
(:mod:`~lpv_estimators._core.barrier_starts`), which are decisions about the
iteration, not parts of a step.
"""

from typing import NamedTuple

import numpy as np

_STEP = 0.98  # fraction of the step to the boundary of the cones
# The gap is measured against what the constraints cost, f(z) - f_free, but
# never against less than this fraction of |f_free|: with Hessians of
# condition 1e10 a constraint can cost 1e-12 of the objective, a gap no
# double-precision Newton step resolves (measured in 7-D: 36 of 40 forward
# M-steps ran out of Newton steps at t ~ 1e21; with the floor all converge).
_GAP_FLOOR = 1e-4
_DUAL_TOL = 1e-9  # dual residual |H z + q - F^T Z| relative to 1 + |q| + |H z| + |F^T Z|


class _Tolerances(NamedTuple):
    """What :func:`_distance` measures a point against, per problem."""

    f_free: np.ndarray  # the objective at the unconstrained minimizer: a lower bound
    f_scale: np.ndarray  # max(1, |f_free|)
    q_scale: np.ndarray  # 1 + |q|
    gap_tol: float  # duality gap relative to what the constraints cost


def _whitening_matrices(constraint):
    """``F`` (vec(M) -> vec(sym(R M R^{-1}))) and the identity, row-major."""
    n = constraint.n
    perm = np.eye(n * n).reshape(n, n, n, n).transpose(1, 0, 2, 3).reshape(n * n, n * n)
    sym = 0.5 * (np.eye(n * n) + perm)
    if constraint.is_identity:
        return sym, None
    R, R_inv = constraint._R, constraint._R_inv
    return sym @ np.kron(R, R_inv.T), (R, R_inv)


class _Problem:
    """``G`` problems of one shape: ``K`` blocks at ``starts``, the other variables free.

    ``H`` has shape (G, m, m). ``coupled``: ``H`` couples blocks with each
    other, not only through the free variables (then the Newton systems are
    solved densely).
    """

    def __init__(self, H, q, starts, n, eps, constraint, coupled=False):
        self.H, self.q, self.n, self.eps, self.coupled = H, q, n, eps, coupled
        self.idx = (np.asarray(starts)[:, None] + np.arange(n * n))  # (K, n^2)
        self.free = np.setdiff1d(np.arange(q.shape[1]), self.idx.ravel())
        self.F, self.whiten = _whitening_matrices(constraint)
        self.shift = 0.5 * eps * np.eye(n)
        rows = self.idx[:, :, None]
        self.H_blocks = H[:, rows, self.idx[:, None, :]]  # (G, K, n^2, n^2)
        self.H_cross = H[:, rows, self.free]  # (G, K, n^2, f)
        self.H_free = H[:, self.free[:, None], self.free]  # (G, f, f)

    def linear(self, z):
        """The linear part of the slacks, ``sym(R M_k R^{-1})``, shape (G, K, n, n)."""
        M = z[:, self.idx].reshape(z.shape[0], -1, self.n, self.n)
        if self.whiten is not None:
            R, R_inv = self.whiten
            M = R @ M @ R_inv
        return _sym(M)

    def slack(self, z):
        """``S_k(z)``, shape (G, K, n, n)."""
        return self.linear(z) - self.shift

    def objective(self, z):
        Hz = (self.H @ z[..., None])[..., 0]
        return np.sum(z * (0.5 * Hz + self.q), axis=1)

    def adjoint(self, Y):
        """``sum_k E_k^T F^T vec(Y_k)`` for symmetric ``Y`` of shape (G, K, n, n)."""
        G, K = Y.shape[:2]
        out = np.zeros(self.q.shape)
        out[:, self.idx] = Y.reshape(G, K, -1) @ self.F
        return out

    def newton_solver(self, S_inv, Z):
        """``r -> M^{-1} r`` for ``M = H + sum_k E_k^T F^T W_k F E_k``,
        ``W_k X = sym(S_k^{-1} X Z_k)``.

        The blocks are eliminated first (they are coupled only through the
        free variables), then the small system of the free variables.
        """
        G, K, n = S_inv.shape[:3]
        nn = n * n
        a = S_inv[..., :, None, :, None] * Z[..., None, :, None, :]
        kron = (0.5 * (a + np.swapaxes(np.swapaxes(a, 2, 3), 4, 5))).reshape(G, K, nn, nn)
        barrier = self.F.T @ kron @ self.F  # (G, K, n^2, n^2)
        # LU solves, not inverses: the systems reach condition numbers of 1e12
        # (11 samples for 180 unknowns), where an explicit inverse loses the
        # accuracy the dual residual needs
        if self.coupled:
            M = self.H.copy()
            for k, cols in enumerate(self.idx):
                M[:, cols[:, None], cols[None, :]] += barrier[:, k]
            return lambda r: np.linalg.solve(M, r[..., None])[..., 0]
        blocks = self.H_blocks + barrier
        if not len(self.free):
            def solve(r):
                out = np.empty_like(r)
                out[:, self.idx] = np.linalg.solve(blocks, r[:, self.idx, None])[..., 0]
                return out
            return solve
        X = np.linalg.solve(blocks, self.H_cross)  # (G, K, n^2, f)
        cross_t = np.swapaxes(self.H_cross, -1, -2)
        reduced = self.H_free - np.sum(cross_t @ X, axis=1)

        def solve(r):
            y = np.linalg.solve(blocks, r[:, self.idx, None])[..., 0]  # (G, K, n^2)
            r_free = r[:, self.free] - np.sum((cross_t @ y[..., None])[..., 0], axis=1)
            d_free = np.linalg.solve(reduced, r_free[..., None])[..., 0]
            out = np.empty_like(r)
            out[:, self.free] = d_free
            out[:, self.idx] = y - (X @ d_free[:, None, :, None])[..., 0]
            return out
        return solve


def _sym(X):
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def _inverse_roots(X):
    """``V diag(w)^{-1/2}`` of each positive definite ``X = V diag(w) V^T`` of a stack."""
    w, V = np.linalg.eigh(X)
    return V * (1.0 / np.sqrt(np.maximum(w, 1e-300)))[..., None, :]


def _max_step(roots, dX):
    """Largest ``a`` with ``X + a dX >= 0`` (inf if every ``a`` is), per problem.

    ``roots`` are ``X``'s :func:`_inverse_roots`; ``dX`` has shape
    (2, G, K, n, n) (the slacks' and the duals' steps); the minimum over both
    cones and the K blocks.
    """
    low = np.linalg.eigvalsh(np.swapaxes(roots, -1, -2) @ dX @ roots)[..., 0].min(axis=(0, 2))
    return np.where(low < 0, -1.0 / np.minimum(low, -1e-300), np.inf)


def _mehrotra_step(problem, S, Z, residual, mu, floor):
    """Mehrotra's predictor-corrector step in the HKM direction: ``(dz, dZ, step length)``.

    The affine-scaling step (centring 0) predicts how far the gap can fall
    and sets the centring ``sigma = (mu_aff / mu)^3``; the corrector adds the
    second-order term. The centring target never falls below ``floor``: once
    the gap asked for is reached, the steps only remove the dual residual and
    the Newton systems stay well conditioned (aiming lower, rounding makes the
    residual grow).
    """
    S_inv = np.linalg.inv(S)
    solve = problem.newton_solver(S_inv, Z)

    def direction(target, second_order):
        # dZ = target S^-1 - Z - S^-1 (dS Z + second_order), symmetrized
        Y = target[:, None, None, None] * S_inv - Z
        if second_order is not None:
            Y = Y - _sym(S_inv @ second_order)
        dz = solve(problem.adjoint(Y) - residual)
        dS = problem.linear(dz)
        return dz, dS, Y - _sym(S_inv @ dS @ Z)

    roots = _inverse_roots(np.stack([S, Z]))  # shared by the predictor and the corrector
    dz, dS, dZ = direction(np.zeros(len(mu)), None)
    a = np.minimum(1.0, _max_step(roots, np.stack([dS, dZ])))[:, None, None, None]
    mu_aff = np.einsum("gkij,gkji->g", S + a * dS, Z + a * dZ) / (S.shape[1] * S.shape[2])
    sigma = np.clip(mu_aff / np.maximum(mu, 1e-300), 0.0, 1.0) ** 3
    dz, dS, dZ = direction(np.maximum(sigma * mu, floor), dS @ dZ)
    a = np.minimum(1.0, _STEP * _max_step(roots, np.stack([dS, dZ])))
    return dz, dZ, a


def _distance(problem, z, Z, S, tolerances):
    """Per problem, how far ``(z, Z)`` is from the tolerances (<= 1: converged).

    The gap is measured against what the constraints cost, ``f(z) - f_free``
    (floored: see ``_GAP_FLOOR``); the dual residual against the problem's
    scale. Also returns the residual, the gap and that cost.
    """
    f_free, f_scale, q_scale, gap_tol = tolerances
    Hz, dual_force = (problem.H @ z[..., None])[..., 0], problem.adjoint(Z)
    residual = Hz + problem.q - dual_force
    gap = np.einsum("gkij,gkji->g", S, Z)
    excess = np.maximum(problem.objective(z) - f_free, _GAP_FLOOR * f_scale)
    scale = q_scale + np.linalg.norm(Hz, axis=1) + np.linalg.norm(dual_force, axis=1)
    distance = np.maximum(gap / (gap_tol * excess),
                          np.linalg.norm(residual, axis=1) / (_DUAL_TOL * scale))
    return distance, residual, gap, excess
