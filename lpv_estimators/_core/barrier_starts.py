"""Where the block-LMI interior-point method starts, and which iterate it keeps.

:func:`~lpv_estimators._core.lmi_barrier.barrier_stable_lsq` starts cold from
the closed-form projection of the unconstrained minimizer onto the LMI set
(:func:`project_onto_lmi`, pushed inside), its dual on the central path of a
gap well inside the start's suboptimality (``_cold_start``). On the next EM
iteration's nearly unchanged problem it may start instead from a point of the
previous call's path (``_warm_starts``): :class:`_StartLadder` decides, per
problem, which rung of starts to use and when to step down. :class:`_BestPoint`
keeps the iterate closest to the tolerances, and says when the iterates have
stalled near them, where the method stops.

Apart from the Newton steps themselves (:mod:`~lpv_estimators._core.barrier_newton`):
these are the iteration's policy on starts and stops, each step the same.
"""

from typing import NamedTuple

import numpy as np

from .barrier_newton import _Tolerances, _distance

__all__ = ["project_onto_lmi"]

_T0_FACTOR = 100.0  # the start is far from the central path's start: begin further along
# On nearly singular Hessians (far fewer samples than unknowns: condition
# numbers of 1e11) rounding stops the gap a little above gap_tol and the
# iterates then wander for the rest of the budget (measured on scikit-learn's
# 11-sample 5-D check: 15 of 202 problems ran all 100 Newton steps, ending no
# better than after 15-20). A problem whose best point is within
# _STALL_FACTOR of both tolerances and has not halved its distance to them for
# _STALL_STEPS steps stops at that point, and counts as converged.
_STALL_STEPS = 8
_STALL_FACTOR = 100.0
# The rungs of the ladder of starts (see _StartLadder): the warm point moved
# this fraction of the way to the cold start; a first step shorter than
# _SHORT_STEP from a warm rung moves down to the next.
_WARM_SHIFT = 0.5
_SHORT_STEP = 0.3


def project_onto_lmi(N, eps):
    """Frobenius projection of a stack of matrices onto ``N + N^T >= eps I``.

    Keeps the antisymmetric part and raises the eigenvalues of the symmetric
    part to ``eps / 2``.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators._core.barrier_starts import project_onto_lmi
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


class _ColdStart(NamedTuple):
    """The cold start of :func:`_cold_start`, and the tolerances it was measured by."""

    z: np.ndarray
    Z: np.ndarray
    S: np.ndarray
    tolerances: _Tolerances
    cone_order: int  # blocks times block size: the barrier's degree


def _cold_start(problem, z, constraint, gap_tol):
    """The cold start from the unconstrained minimizer ``z``: its projection pushed
    inside, the dual on the central path, and the tolerances measured from ``z``."""
    f_free = problem.objective(z)  # at the unconstrained minimizer: a lower bound
    z = _feasible_start(z, problem, constraint)
    cone_order = problem.idx.shape[0] * problem.n
    f_scale = np.maximum(1.0, np.abs(f_free))
    q_scale = 1.0 + np.linalg.norm(problem.q, axis=1)
    S = problem.slack(z)
    # the dual start on the central path of a gap well inside the start's
    # suboptimality, which bounds the true gap
    mu0 = np.maximum(problem.objective(z) - f_free, 1e-12 * f_scale) / (_T0_FACTOR * cone_order)
    Z = mu0[:, None, None, None] * np.linalg.inv(S)
    return _ColdStart(z, Z, S, _Tolerances(f_free, f_scale, q_scale, gap_tol), cone_order)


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
            # a warm point is finite and strictly inside both cones; its distance may
            # still overflow (a dual carried into a problem of a scale 1e-300 times
            # its own: an all-zero Hessian), and then it is no start
            finite = np.all(np.isfinite(z_r), axis=1) & np.all(np.isfinite(Z_r), axis=(1, 2, 3))
            usable = offered & finite
            if np.any(usable):
                usable[usable] = np.all(np.linalg.eigvalsh(
                    np.stack([S_r[usable], Z_r[usable]]))[..., 0] > 0, axis=(0, 2))
            if np.any(usable):
                with np.errstate(over="ignore", invalid="ignore"):
                    distance = _distance(problem, z_r, Z_r, S_r, tolerances)[0]
                usable &= np.isfinite(distance) & (distance < cold_distance)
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
