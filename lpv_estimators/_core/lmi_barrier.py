"""A strictly feasible near-optimum and the active directions of a block-LMI least squares.

:func:`~lpv_estimators._core.stable_qp.solve_stable_lsq` minimizes
``f(z) = 0.5 z^T H z + q^T z`` subject to ``M_k^T P + P M_k >= eps P`` on
square blocks ``M_k`` of ``z``. With ``P = R^T R`` and ``N_k = R M_k R^{-1}``
the constraint is ``S_k(z) = (N_k + N_k^T) / 2 - eps / 2 I >= 0``, affine in
``z``: a semidefinite least squares. This module solves it by a primal-dual
interior-point method -- Newton steps on the central path of the barrier
problem ``t f(z) - sum_k log det S_k(z)`` taken jointly in ``z`` and the
dual matrices ``Z_k`` (the HKM direction with Mehrotra's predictor-corrector;
Todd, Toh & Tutuncu 1998, Vandenberghe & Boyd 1996). Newton's method is
affine invariant, so the number of steps does not depend on how badly the
data condition ``H`` (local demonstrations are nearly one-dimensional:
condition numbers of 1e8-1e10 are common, where first-order methods need
thousands of iterations). It starts from
the closed-form projection of the unconstrained minimizer onto the LMI set
(:func:`project_onto_lmi`, pushed slightly inside) -- or, on the next EM
iteration's nearly unchanged problem, from a point of the previous call's
path (:class:`_StartLadder`: far fewer Newton steps than from the projection) -- and stops when the
duality gap ``sum_k <S_k, Z_k>`` is below a tolerance relative to what the
constraints cost. Two things come out (:class:`BarrierPoint`):

* a point that satisfies every LMI strictly, within the gap of the optimum:
  a certified answer without the QP solver;
* the *active directions*: eigenvectors of ``S_k`` whose eigenvalue has
  fallen to the gap's scale. The multiplier ``Z_k`` is a sum of their outer
  products, so the QP cut along them has the LMI problem's optimum as its own
  (same KKT conditions): the warm start of the next cutting-plane loop.

Each Newton system is solved by its structure: independent blocks (the
forward and Lyapunov M-steps) as a batch of small problems; blocks coupled
only through free variables (the attractor of the inverse M-step) by
eliminating the blocks first.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["BarrierPoint", "barrier_stable_lsq", "project_onto_lmi"]

_STEP = 0.98  # fraction of the step to the boundary of the cones
_T0_FACTOR = 100.0  # the start is far from the central path's start: begin further along
# The gap is measured against what the constraints cost, f(z) - f_free, but
# never against less than this fraction of |f_free|: with Hessians of
# condition 1e10 a constraint can cost 1e-12 of the objective, a gap no
# double-precision Newton step resolves (measured in 7-D: 36 of 40 forward
# M-steps ran out of Newton steps at t ~ 1e21; with the floor all converge).
_GAP_FLOOR = 1e-4
_DUAL_TOL = 1e-9  # dual residual |H z + q - F^T Z| relative to 1 + |q| + |H z| + |F^T Z|
# On nearly singular Hessians (far fewer samples than unknowns: condition
# numbers of 1e11) rounding stops the gap a little above gap_tol and the
# iterates then wander for the rest of the budget (measured on scikit-learn's
# 11-sample 5-D check: 15 of 202 problems ran all 100 Newton steps, ending no
# better than after 15-20). A problem whose best point is within
# _STALL_FACTOR of both tolerances and has not halved its distance to them for
# _STALL_STEPS steps stops at that point, and counts as converged.
_STALL_STEPS = 8
_STALL_FACTOR = 100.0
# The restart point handed to the next call on a nearby problem (the next EM
# iteration's): the last iterate still this factor from the tolerances --
# centred and well inside the cones, which the final iterate is not (its
# slacks have fallen to the gap's scale, where Newton steps are short).
_RESTART_DISTANCE = 1e3
# The rungs of the ladder of starts (see _StartLadder): the warm point moved
# this fraction of the way to the cold start; a first step shorter than
# _SHORT_STEP from a warm rung moves down to the next.
_WARM_SHIFT = 0.5
_SHORT_STEP = 0.3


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
        Newton steps taken (the largest over independent problems).
    converged : bool
        Every problem met the tolerances, or stalled within ``_STALL_FACTOR``
        of them.
    n_stalled : int
        Problems that stopped on a stall (at their best point).
    restarts : list of (ndarray, ndarray)
        Per block, its variables and dual matrix at the last iterate still
        ``_RESTART_DISTANCE`` or more from the tolerances (or at the start):
        the ``warm`` start of a call on a nearby problem.
    n_warm : int
        Problems started from their ``warm`` point.
    """

    x: np.ndarray
    directions: list
    n_newton: int
    converged: bool
    n_stalled: int = 0
    restarts: list = None
    n_warm: int = 0


def project_onto_lmi(N, eps):
    """Frobenius projection of a stack of matrices onto ``N + N^T >= eps I``.

    Keeps the antisymmetric part and raises the eigenvalues of the symmetric
    part to ``eps / 2``.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators._core.lmi_barrier import project_onto_lmi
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
        """``r -> M^{-1} r`` for ``M = H + sum_k E_k^T F^T W_k F E_k``, ``W_k X = sym(S_k^{-1} X Z_k)``.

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


def barrier_stable_lsq(H, q, starts, n, eps, constraint, *, x0, gap_tol=1e-7,
                       max_newton=100, warm=None):
    """Primal-dual interior-point method for ``min f`` under the block LMIs of ``constraint``.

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
        unconstrained minimum), at which the method stops.
    max_newton : int
        Budget of Newton steps (each one factorization and two solves: the
        predictor and the corrector).
    warm : list of (ndarray, ndarray) or None, optional
        Per block, a primal-dual point of an earlier call on a nearby problem
        (its :attr:`BarrierPoint.restarts`, the dual in this problem's scale).
        Used only where it is strictly inside both cones and nearer the
        tolerances than the projected start (see :class:`_StartLadder`).

    Returns
    -------
    BarrierPoint
    """
    n_var, size = len(q), n * n
    starts = list(starts)
    idx = (np.asarray(starts)[:, None] + np.arange(size)).ravel()
    between = H[np.ix_(idx, idx)].copy()
    for k in range(len(starts)):
        between[k * size:(k + 1) * size, k * size:(k + 1) * size] = 0.0
    coupled = bool(np.any(between))
    independent = len(idx) == n_var and not coupled
    if independent:  # a batch of one-block problems
        H_b = np.stack([H[s:s + size, s:s + size] for s in starts])
        q_b = np.stack([q[s:s + size] for s in starts])
        z = np.stack([x0[s:s + size] for s in starts])
        local = [0]
    else:
        H_b, q_b, z, local = H[None], q[None], np.array(x0, dtype=float)[None], starts
    problem = _Problem(H_b, q_b, local, n, eps, constraint, coupled)
    f_free = problem.objective(z)  # at the unconstrained minimizer: a lower bound
    z = _feasible_start(z, problem, constraint)
    cone_order = len(local) * n
    f_scale = np.maximum(1.0, np.abs(f_free))
    q_scale = 1.0 + np.linalg.norm(q_b, axis=1)
    S = problem.slack(z)
    # the dual start on the central path of a gap well inside the start's
    # suboptimality, which bounds the true gap
    mu0 = np.maximum(problem.objective(z) - f_free, 1e-12 * f_scale) / (_T0_FACTOR * cone_order)
    Z = mu0[:, None, None, None] * np.linalg.inv(S)
    tolerances = (f_free, f_scale, q_scale, gap_tol)
    ladder = _StartLadder(problem, z, Z, S, warm, tolerances)
    z, Z, S = ladder.start()
    n_warm = ladder.n_warm
    finished = np.zeros(len(z), dtype=bool)
    best = _BestPoint(z, Z, S)
    restarts = [(z[g].copy(), Z[g].copy()) for g in range(len(z))]  # the start, or:
    n_newton = 0
    while n_newton < max_newton:
        distance, residual, gap, excess = _distance(problem, z, Z, S, tolerances)
        for g in np.flatnonzero(distance >= _RESTART_DISTANCE):  # the last one this far
            restarts[g] = (z[g].copy(), Z[g].copy())
        finished |= distance <= 1.0
        best.update(z, Z, S, distance, finished)
        stalled = ~finished & best.stalled()
        if np.any(stalled):
            z, Z, S = best.restore(z, Z, S, stalled)
            finished |= stalled
        if np.all(finished):
            break
        floor = 0.1 * gap_tol * excess / cone_order
        try:
            dz, dZ, a = _mehrotra_step(problem, S, Z, residual, gap / cone_order, floor)
        except np.linalg.LinAlgError:  # rounding reached the cones' boundary
            break
        if not (np.all(np.isfinite(dz)) and np.all(np.isfinite(dZ))):
            break
        a = np.where(finished, 0.0, a)
        z = z + a[:, None] * dz
        Z = _sym(Z + a[:, None, None, None] * dZ)
        S = problem.slack(z)
        (z, Z, S), moved = ladder.after_step(a, finished, (z, Z, S))
        best.forget(moved)
        n_newton += 1
    if not np.all(finished):  # out of steps or stopped by rounding: the best point if near
        z, Z, S = best.restore(z, Z, S, ~finished & best.near())
    converged = bool(np.all(best.near()))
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
    if independent:
        restarts = [(z_g, Z_g[0]) for z_g, Z_g in restarts]
    else:
        restarts = [(restarts[0][0][cols], restarts[0][1][k])
                    for k, cols in enumerate(problem.idx)]
    return BarrierPoint(x, directions, n_newton, converged, best.n_stalled, restarts, n_warm)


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


def _warm_starts(problem, z, Z, warm):
    """The ``warm`` points as full primal-dual points, and which problems have one.

    ``warm`` holds a ``(block variables, dual)`` pair (or None) per block. A
    problem with free variables has a warm point only when every block has;
    its free variables are then the best ones given the blocks.
    """
    z_w, Z_w = z.copy(), Z.copy()
    K = problem.idx.shape[0]
    offered = np.zeros(len(z), dtype=bool)
    for g in range(len(z)):
        items = warm[g * K:(g + 1) * K]
        if len(items) != K or any(item is None or item[0].shape != (problem.n ** 2,)
                                  or item[1].shape != (problem.n, problem.n)
                                  for item in items):
            continue
        for k, item in enumerate(items):
            z_w[g, problem.idx[k]], Z_w[g, k] = item
        offered[g] = True
    if len(problem.free) and np.any(offered):
        blocks = problem.idx.ravel()
        rhs = problem.q[:, problem.free] + (
            problem.H[:, problem.free[:, None], blocks] @ z_w[:, blocks, None])[..., 0]
        z_w[:, problem.free] = -np.linalg.solve(problem.H_free, rhs[..., None])[..., 0]
    return z_w, Z_w, offered


class _StartLadder:
    """Per problem, the starting points still to try, best first.

    The rungs: the warm point (the previous call's restart point), the warm
    point moved halfway to the cold start, and the cold start (the projection
    of the unconstrained minimizer, its dual on the central path). A problem
    starts on the first rung that is strictly inside both cones and nearer the
    tolerances than the cold start. It steps down a rung when its first
    Newton step from a rung is short: a warm point's slacks are small along
    the directions that were active, and when the problem has changed more
    than a little, the steps hit the cones' boundary and have length 0.
    Between two EM iterations the problem barely changes and the first rung
    holds, which saves most of a cold start's Newton steps.
    """

    def __init__(self, problem, z, Z, S, warm, tolerances):
        G = len(z)
        self.rungs = [(z, Z, S)]  # the cold start, last
        self.usable = np.ones((1, G), dtype=bool)  # per rung and problem
        self.level = np.zeros(G, dtype=int)
        self.fresh = np.zeros(G, dtype=bool)  # on a warm rung, before its first step
        if warm is None:
            return
        z_w, Z_w, offered = _warm_starts(problem, z, Z, warm)
        if not np.any(offered):
            return
        cold_distance = _distance(problem, z, Z, S, tolerances)[0]
        rungs = []
        for shift in (0.0, _WARM_SHIFT):
            z_r, Z_r = z_w + shift * (z - z_w), Z_w + shift * (Z - Z_w)
            z_r[~offered], Z_r[~offered] = z[~offered], Z[~offered]
            S_r = problem.slack(z_r)
            inside = np.all(np.linalg.eigvalsh(np.stack([S_r, Z_r]))[..., 0] > 0, axis=(0, 2))
            usable = offered & inside
            if np.any(usable):
                usable &= _distance(problem, z_r, Z_r, S_r, tolerances)[0] < cold_distance
            rungs.append(((z_r, Z_r, S_r), usable))
        self.rungs = [point for point, _ in rungs] + [(z, Z, S)]
        self.usable = np.stack([u for _, u in rungs] + [np.ones(G, dtype=bool)])
        self.level = np.argmax(self.usable, axis=0)  # the first usable rung
        self.fresh = self.level < len(self.rungs) - 1

    @property
    def n_warm(self):
        return int(np.count_nonzero(self.level < len(self.rungs) - 1))

    def start(self):
        """``(z, Z, S)``: every problem at its current rung."""
        return self._at(self.rungs[-1], np.ones(len(self.level), dtype=bool))

    def _at(self, current, which):
        z, Z, S = (a.copy() for a in current)
        for r, (z_r, Z_r, S_r) in enumerate(self.rungs):
            on = which & (self.level == r)
            z[on], Z[on], S[on] = z_r[on], Z_r[on], S_r[on]
        return z, Z, S

    def after_step(self, a, finished, point):
        """Problems whose first step from a warm rung was short move down; the new point."""
        short = self.fresh & ~finished & (a < _SHORT_STEP)
        self.fresh[:] = False
        if not np.any(short):
            return point, short
        for g in np.flatnonzero(short):
            lower = np.flatnonzero(self.usable[self.level[g] + 1:, g])
            self.level[g] += 1 + lower[0]
            self.fresh[g] = self.level[g] < len(self.rungs) - 1
        return self._at(point, short), short


class _BestPoint:
    """Per problem, the iterate closest to the tolerances so far, and when it was found."""

    def __init__(self, z, Z, S):
        self.z, self.Z, self.S = z.copy(), Z.copy(), S.copy()
        self.distance = np.full(len(z), np.inf)
        self.age = np.zeros(len(z), dtype=int)  # Newton steps since it halved its distance
        self.n_stalled = 0

    def update(self, z, Z, S, distance, finished):
        better = distance < self.distance
        self.z[better], self.Z[better], self.S[better] = z[better], Z[better], S[better]
        halved = distance <= 0.5 * self.distance
        self.distance = np.minimum(self.distance, distance)
        self.age = np.where(halved | finished, 0, self.age + 1)

    def forget(self, which):
        """Problems ``which`` start again (from another point)."""
        self.distance[which] = np.inf
        self.age[which] = 0

    def stalled(self):
        """Near the tolerances and no longer approaching them (far away, Newton goes on)."""
        return (self.age >= _STALL_STEPS) & self.near()

    def near(self):
        return self.distance <= _STALL_FACTOR

    def restore(self, z, Z, S, which):
        """``(z, Z, S)`` with the problems ``which`` set back to their best point."""
        self.n_stalled += int(np.count_nonzero(which & self.stalled()))
        z, Z, S = z.copy(), Z.copy(), S.copy()
        z[which], Z[which], S[which] = self.z[which], self.Z[which], self.S[which]
        return z, Z, S


def _feasible_start(z, problem, constraint):
    """The projection of ``z``'s blocks onto the LMI set with margin ``2 eps``."""
    z = z.copy()
    n = problem.n
    for k in range(problem.idx.shape[0]):
        cols = problem.idx[k]
        M = z[:, cols].reshape(-1, n, n)
        N = constraint.whiten(M)
        N = project_onto_lmi(N, 2.0 * problem.eps + 1e-12)
        z[:, cols] = constraint.unwhiten(N).reshape(-1, n * n)
    return z
