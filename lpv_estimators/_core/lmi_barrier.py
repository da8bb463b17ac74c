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
thousands of iterations). It starts from the closed-form projection of the
unconstrained minimizer onto the LMI set
(:func:`~lpv_estimators._core.barrier_starts.project_onto_lmi`, pushed slightly
inside) -- or, on the next EM iteration's nearly unchanged problem, from a
point of the previous call's path
(:class:`~lpv_estimators._core.barrier_starts._StartLadder`: far fewer Newton
steps than from the projection) -- and stops when the duality gap
``sum_k <S_k, Z_k>`` is below a tolerance relative to what the constraints
cost. Two things come out (:class:`BarrierPoint`):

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

This module holds the iteration and what it returns; the Newton step and the
stopping distance are in :mod:`~lpv_estimators._core.barrier_newton`, the starts,
the best point and the stall rule in :mod:`~lpv_estimators._core.barrier_starts`.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .barrier_newton import _Problem, _distance, _mehrotra_step, _sym
from .barrier_starts import _BestPoint, _cold_start, _StartLadder

__all__ = ["BarrierPoint", "barrier_stable_lsq"]

# The restart point handed to the next call on a nearby problem (the next EM
# iteration's): the last iterate still this factor from the tolerances --
# centred and well inside the cones, which the final iterate is not (its
# slacks have fallen to the gap's scale, where Newton steps are short).
_RESTART_DISTANCE = 1e3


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
        Every problem met the tolerances, or stalled within ``barrier_starts._STALL_FACTOR``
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
        tolerances than the projected start (see
        :class:`~lpv_estimators._core.barrier_starts._StartLadder`).

    Returns
    -------
    BarrierPoint
    """
    n_var, size = len(q), n * n
    starts = list(starts)
    batch = _batch(H, q, x0, starts, n)
    problem = _Problem(batch.H, batch.q, batch.local, n, eps, constraint, batch.coupled)
    cold = _cold_start(problem, batch.z, constraint, gap_tol)
    ladder = _StartLadder(problem, cold.z, cold.Z, cold.S, warm, cold.tolerances)
    n_warm = ladder.n_warm
    run = _newton_iterations(problem, ladder, cold.tolerances, cold.cone_order, max_newton)
    converged = bool(np.all(run.best.near()))
    directions = _active_eigvecs(run.S, eps)
    x = _unbatched(batch, run.z, starts, n_var, size)
    restarts = _block_restarts(batch, problem, run.restarts)
    return BarrierPoint(x, directions, run.n_newton, converged, run.best.n_stalled, restarts,
                        n_warm)


class _Batch(NamedTuple):
    """How :func:`barrier_stable_lsq` poses its blocks: one problem per block, or one."""

    H: np.ndarray  # (G, m, m)
    q: np.ndarray  # (G, m)
    z: np.ndarray  # the unconstrained minimizer of every problem, (G, m)
    local: list  # the blocks' starts within a problem
    independent: bool  # a batch of one-block problems
    coupled: bool  # H couples blocks with each other, not only through free variables


def _batch(H, q, x0, starts, n):
    """The :class:`_Batch` of the problem: independent blocks become separate problems."""
    n_var, size = len(q), n * n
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
        return _Batch(H_b, q_b, z, [0], independent, coupled)
    return _Batch(H[None], q[None], np.array(x0, dtype=float)[None], starts, independent,
                  coupled)


class _Iterates(NamedTuple):
    """Where :func:`_newton_iterations` ended."""

    z: np.ndarray
    S: np.ndarray
    n_newton: int
    best: _BestPoint
    restarts: list  # per problem, (z, Z) of its last iterate far from the tolerances


def _newton_iterations(problem, ladder, tolerances, cone_order, max_newton):
    """Newton steps from the ladder's starts until every problem has finished."""
    z, Z, S = ladder.start()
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
        floor = 0.1 * tolerances.gap_tol * excess / cone_order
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
    return _Iterates(z, S, n_newton, best, restarts)


def _active_eigvecs(S, eps):
    """Per problem and block, the unit eigenvectors of ``S`` where the LMI is active."""
    w, V = np.linalg.eigh(S)  # (G, K, n) ascending
    directions = []
    for g in range(S.shape[0]):
        for k in range(S.shape[1]):
            scale = max(w[g, k, -1], 0.5 * eps)
            active = w[g, k] <= 1e-3 * scale
            directions.append(np.ascontiguousarray(V[g, k][:, active].T))
    return directions


def _unbatched(batch, z, starts, n_var, size):
    """The variables of the whole problem from the batch's ``z``."""
    x = np.empty(n_var)
    if batch.independent:
        for k, s in enumerate(starts):
            x[s:s + size] = z[k]
    else:
        x = z[0]
    return x


def _block_restarts(batch, problem, restarts):
    """Per block, its variables and dual matrix of the batch's ``restarts``."""
    if batch.independent:
        return [(z_g, Z_g[0]) for z_g, Z_g in restarts]
    return [(restarts[0][0][cols], restarts[0][1][k]) for k, cols in enumerate(problem.idx)]
