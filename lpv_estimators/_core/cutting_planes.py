"""The cutting planes that impose a block Lyapunov LMI on a QP.

An LMI ``M_k^T P + P M_k >= eps P`` is not a QP constraint. Along a unit
whitened direction ``v`` it is the linear inequality
``v^T (N_k + N_k^T) v >= eps`` (``N_k = R M_k R^{-1}``, ``P = R^T R``): a cut.
:class:`_CutQP` is the least squares cut along given directions, whitened so
that the QP solver sees an identity Hessian; ``_violations`` finds the most
violated direction of every block, ``_cut_fan`` adds its tilts on a first
round, ``_add_cut`` skips directions already cut, and ``_certified`` is the
exact eigenvalue certificate (the constraint object's repair) every answer
passes.

The stages that decide when to cut, and when the interior-point method
answers instead, are in :mod:`~lpv_estimators._core.stable_qp`; the solves
themselves in :mod:`~lpv_estimators._core.qp_backend`.
"""

import functools

import numpy as np
import scipy.sparse as sp

from .lsq_results import BlockWarmStart, StableLSQResult
from .qp_backend import _solve_qp

_MAX_WARM_CUTS = 8  # cuts per block carried over to the next call


class _CutQP:
    """The least squares cut along given directions, whitened for the QP solver."""

    def __init__(self, L, q, starts, constraint, n_var, eps, solver):
        self.L, self.q = L, q
        self.starts, self.constraint, self.n_var, self.eps = starts, constraint, n_var, eps
        self.solver, self.used = solver, None
        self.by_solver, self.n_failed = {}, 0  # successful solves per backend; failed ones
        self.interiors = None  # per block, the interior point to hand on (see BlockWarmStart)

    @functools.cached_property
    def L_inv(self):
        return np.linalg.inv(self.L)  # tiny and dense: matmuls beat triangular solves

    @functools.cached_property
    def q_white(self):
        return self.L_inv @ self.q

    def _rows(self, cuts):
        G, h = _cut_rows(cuts, self.starts, self.constraint, self.n_var, self.eps)
        G_white = G @ self.L_inv.T
        norms = np.linalg.norm(G_white, axis=1)
        return G_white / norms[:, None], h / norms

    def solve(self, cuts, strict=True):
        """Minimizer of the QP with every cut of ``cuts``; None if a non-strict solve fails."""
        G_white, h = self._rows(cuts)
        y, self.used = _solve_qp(sp.identity(self.n_var, format="csc"), self.q_white,
                                 G_white, h, self.solver, strict=strict)
        if y is None:
            self.n_failed += 1
            return None
        self.by_solver[self.used] = self.by_solver.get(self.used, 0) + 1
        return self.L_inv.T @ y

    def result(self, x, cuts, repair, point=None, barrier_chosen=False):
        """The :class:`StableLSQResult` of ``x`` with this QP's solver accounting."""
        interiors = self.interiors if self.interiors is not None else [None] * len(cuts)
        return StableLSQResult(
            x, [BlockWarmStart(c, i) for c, i in zip(cuts, interiors)],
            sum(self.by_solver.values()), self.used,
            repair, n_fallbacks=sum(c for k, c in self.by_solver.items() if k != self.solver),
            by_solver=dict(self.by_solver), n_newton=0 if point is None else point.n_newton,
            barrier_chosen=barrier_chosen, n_failed=self.n_failed)

    def active_cuts(self, cuts, x):
        """Per block, the cuts (nearly) active at ``x``, newest last, at most a few."""
        G_white, h = self._rows(cuts)
        active = G_white @ (self.L.T @ x) - h > -1e-6
        flat = [(k, v) for k, block_cuts in enumerate(cuts) for v in block_cuts]
        kept = [[] for _ in cuts]
        for (k, v), keep in zip(flat, active):
            if keep:
                kept[k].append(v)
        # near-parallel active cuts make the QP degenerate: keep the newest few
        return [block_cuts[-_MAX_WARM_CUTS:] for block_cuts in kept]


def _violations(x, starts, constraint, eps, tol):
    """``(block, most violated whitened direction)`` where the LMI fails beyond ``tol``."""
    w_all, V_all = _block_eigh(x, starts, constraint)
    return [(k, V[:, 0]) for k, (w, V) in enumerate(zip(w_all, V_all))
            if w[0] < eps - tol * max(eps, np.abs(w).max())]


def _add_cut(block_cuts, v):
    """Append the unit direction ``v`` unless it (or ``-v``) is already cut."""
    if block_cuts and np.any(np.abs(np.asarray(block_cuts) @ v) >= 1.0 - 1e-10):
        return False  # a direction already cut is violated only by solver accuracy
    block_cuts.append(v)
    return True


def _certified(x, starts, constraint, eps):
    """``x`` with every block repaired to margin ``>= eps``; the largest shift."""
    x = np.array(x, dtype=float)
    n = constraint.n
    max_repair = 0.0
    w_all, _ = _block_eigh(x, starts, constraint)
    for start, w in zip(starts, w_all):
        if w[0] >= eps:
            continue  # certified as it is
        M, shift = constraint.repair(_block(x, start, n), eps)
        x[start:start + n * n] = M.ravel()
        max_repair = max(max_repair, shift)
    return x, max_repair


def _cut_fan(V, first):
    """Cut directions: the most violated eigenvector, and on the first round
    also its tilts towards the other eigenvectors, which outline the curved
    LMI boundary around it and save solver rounds."""
    v0 = V[:, 0]
    fan = [v0.copy()]
    if first:
        for j in range(1, V.shape[1]):
            for t in (-0.4, 0.4):
                v = v0 + t * V[:, j]
                fan.append(v / np.linalg.norm(v))
    return fan


def _cut_rows(cuts, starts, constraint, n_var, eps):
    """Rows of ``G z <= h`` (the negated cuts) for every cut of every block."""
    n_rows = sum(len(c) for c in cuts)
    G = np.zeros((n_rows, n_var))
    n = constraint.n
    row = 0
    for start, block_cuts in zip(starts, cuts):
        if block_cuts:
            G[row:row + len(block_cuts), start:start + n * n] = -constraint.cut_rows(
                np.asarray(block_cuts))
            row += len(block_cuts)
    return G, np.full(n_rows, -eps)


def _block_eigh(x, blocks, constraint):
    """Whitened eigen-decompositions of every block (eigenvalues ascending)."""
    n = constraint.n
    M = np.stack([x[start:start + n * n].reshape(n, n) for start in blocks])
    return constraint.eigh(M)


def _block(x, start, n):
    return x[start:start + n * n].reshape(n, n)


def _active_directions(point):
    return [list(d)[-_MAX_WARM_CUTS:] for d in point.directions]
