"""Least squares under a Lyapunov LMI through a QP solver.

The stability constraints of every constrained M-step in this package are
linear matrix inequalities (LMIs) on square blocks of the decision vector::

    minimize    0.5 z^T H z + q^T z
    subject to  M_k(z)^T P + P M_k(z) >= eps P     for every block k,

where ``M_k(z)`` is a row-major ``n x n`` slice of ``z`` and ``P`` the
Lyapunov matrix of a :class:`~lpv_estimators.policy.lyapunov.LyapunovConstraint`
(``P = I``: ``M + M^T >= eps I``, the paper's form). An LMI is not a QP
constraint, so it is imposed through a cutting-plane loop: solve the QP, find
the most violated (whitened) eigenvector of each block, add the linear cut the
constraint object gives for it, solve again. The loop ends when every block
is feasible within a tolerance; a final exact eigenvalue certificate then
repairs any residual violation (the constraint object's repair), so the
returned blocks satisfy the constraint exactly.

That loop serves small blocks (3-D, and 2-D blocks coupled through other
variables such as the attractor of the inverse M-step: about one QP per
M-step). Independent 2 x 2 blocks (the 2-D forward and Lyapunov M-steps)
have their exact optimum in closed form (:mod:`~lpv_estimators._core.lmi_2x2`),
which needs no solver at all. From 4-D on the loop needs tens of rounds on
the badly conditioned Hessians of local demonstrations, and the LMI problem
is solved directly by the primal-dual interior-point method of
:mod:`~lpv_estimators._core.lmi_barrier` (numpy only); the QP solver then answers
only if that method stops short.

When the unconstrained minimizer is already feasible it is the constrained
optimum too, and it is returned without calling the solver.

This module holds those stages; the QP backends (their order, settings and
fallbacks) are in :mod:`~lpv_estimators._core.qp_backend`, the cuts and the
certificate in :mod:`~lpv_estimators._core.cutting_planes`, and the results and
a fit's diagnostics in :mod:`~lpv_estimators._core.lsq_results`.
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .cutting_planes import (
    _CutQP, _active_directions, _add_cut, _block_eigh, _certified, _cut_fan, _violations,
)
from .lmi_2x2 import solve_2x2_blocks
from .lmi_barrier import barrier_stable_lsq
from .lsq_results import BlockWarmStart, StableLSQResult, _as_block_warm_start
from .qp_backend import QPSolverError
from ..policy.lyapunov import LyapunovConstraint, make_symmetric_part_definite, symmetric_margin

__all__ = [
    "make_symmetric_part_definite",
    "solve_stable_lsq",
    "symmetric_margin",
]


_MAX_CUT_ROUNDS = 4  # cutting-plane QP rounds before the barrier method takes over
_STOPPED_SHORT_ROUNDS = 3  # QP rounds after an interior point that stopped short
_CUT_FIRST_MAX_DIM = 3  # block size up to which those rounds run (see solve_stable_lsq)
#: eigenvalue floor (relative to the largest) of a least-squares Hessian that rounds to
#: singular, see _hessian_factor
HESSIAN_FLOOR = 1e-10
#: ridge of the scaled least-squares Hessian (relative to its mean diagonal), and the one
#: of the retry after every QP backend failed (see solve_stable_lsq)
RIDGE, RETRY_RIDGE = 1e-10, 1e-6


def _hessian_factor(H):
    """Cholesky factor of the (scaled, ridged) least-squares Hessian ``H``.

    ``H`` is positive semidefinite by construction; where the data leave
    directions undetermined (moments of samples that never move along
    them, weights spread over a dynamic range wider than the ridge), its
    smallest eigenvalues can round to zero or below. Those are then raised
    to ``HESSIAN_FLOOR`` times the largest one, a ridge on the undetermined
    directions only: there the solution nearest the origin, as the ridge
    gives everywhere else.
    """
    try:
        return np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(H)
        floor = HESSIAN_FLOOR * max(w.max(), 1e-300)
        H = (V * np.maximum(w, floor)) @ V.T
        return np.linalg.cholesky(0.5 * (H + H.T))


def solve_stable_lsq(
    hessian, q, blocks, *, eps, solver="osqp", cuts=None, tol=1e-3, max_rounds=50,
    constraint=None,
):
    """Minimize ``0.5 z^T H z + q^T z`` (``H``: ``hessian``) subject to block Lyapunov LMIs.

    Stages. (0) Independent 2 x 2 blocks (the 2-D forward and Lyapunov
    M-steps): the exact optimum in closed form
    (:func:`~lpv_estimators._core.lmi_2x2.solve_2x2_blocks`), no solver; should a
    block's candidate fail its check, the stages below answer.
    (1) The unconstrained minimizer is returned as it is when every
    block already satisfies its LMI. (2) Up to 3-D, a few rounds of cutting
    planes: the QP solver solves the problem cut along the previous call's
    active directions and the most violated eigenvectors, adding a cut per
    still-violated block each round. (3) Otherwise a primal-dual
    interior-point method started from the exact projection onto the LMI set,
    or from the previous call's interior point carried in ``cuts``
    (:func:`~lpv_estimators._core.lmi_barrier.barrier_stable_lsq`); its point,
    strictly feasible and within the duality gap of the optimum, is the
    answer. (4) If it stops short of its tolerances, the QP cut along its
    active directions answers (retries, fallbacks, rounds), unless the
    interior point has the lower objective. Every answer passes the exact
    eigenvalue certificate.

    Parameters
    ----------
    hessian : ndarray of shape (n_variables, n_variables)
        Symmetric positive semi-definite Hessian.
    q : ndarray of shape (n_variables,)
        Linear term.
    blocks : list of (int, int)
        ``(start, n)``: ``z[start:start + n * n]`` is a row-major ``n x n``
        matrix ``M`` constrained by ``M^T P_L + P_L M >= eps P_L`` (all blocks
        share ``n`` and the constraint).
    eps : float
        Margin of the LMI, > 0.
    solver : str, default="osqp"
        qpsolvers backend; the installed backends of
        :data:`~lpv_estimators._core.qp_backend.FALLBACK_ORDER` are
        the fallbacks, in that order.
    cuts : list of BlockWarmStart (or of lists of ndarray), optional
        Per block, the warm start from an earlier call (its ``cuts``): cut
        directions and, from the interior-point stage, a point of its path.
    tol : float
        Relative feasibility tolerance of the cutting-plane loop; any remaining
        violation is removed by the exact eigenvalue repair.
    max_rounds : int
        Maximum number of QP solves.
    constraint : LyapunovConstraint, optional
        The LMI's form (its Lyapunov matrix ``P_L``); default the identity form
        ``M + M^T >= eps I``.

    Returns
    -------
    StableLSQResult

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators._core.stable_qp import solve_stable_lsq, symmetric_margin
    >>> target = np.array([[1.0, 3.0], [-1.0, -0.5]])  # unstable symmetric part
    >>> res = solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)
    >>> bool(symmetric_margin(res.x.reshape(2, 2)) >= 0.1)
    True
    """
    try:
        return _solve_stable_lsq(hessian, q, blocks, eps, solver, cuts, tol, max_rounds,
                                 constraint, RIDGE)
    except QPSolverError as first:
        # no backend solved it: data that determine (next to) nothing along some
        # directions (a subtask or component of a few collinear samples) make it too
        # ill-conditioned; once more with a ridge that fixes those directions at the
        # solution nearest the origin, each uncoupled block on its own
        try:
            return _retry_with_ridge(hessian, q, blocks, eps, solver, cuts, tol, max_rounds,
                                     constraint)
        except QPSolverError as second:
            raise second from first


def _retry_with_ridge(hessian, q, blocks, eps, solver, cuts, tol, max_rounds, constraint):
    """:func:`_solve_stable_lsq` with ``RETRY_RIDGE``; uncoupled blocks one at a time."""
    hessian = 0.5 * (np.asarray(hessian, dtype=float) + np.asarray(hessian, dtype=float).T)
    q = np.asarray(q, dtype=float)
    sizes = {n for _, n in blocks}
    n = sizes.pop() if len(sizes) == 1 else 0
    starts = [start for start, _ in blocks]
    if len(blocks) < 2 or not (n and _independent_blocks(hessian, starts, n)):
        return _solve_stable_lsq(hessian, q, blocks, eps, solver, cuts, tol, max_rounds,
                                 constraint, RETRY_RIDGE)
    size = n * n
    warm = list(cuts) if cuts is not None and len(cuts) == len(blocks) else [None] * len(blocks)
    parts = [_solve_stable_lsq(hessian[a:a + size, a:a + size], q[a:a + size], [(0, n)], eps,
                               solver, None if w is None else [w], tol, max_rounds, constraint,
                               RETRY_RIDGE)
             for a, w in zip(starts, warm)]
    by_solver = {}
    for part in parts:
        for name, count in part.by_solver.items():
            by_solver[name] = by_solver.get(name, 0) + count
    x = np.zeros_like(q)
    for a, part in zip(starts, parts):
        x[a:a + size] = part.x
    return StableLSQResult(
        x, [part.cuts[0] for part in parts], sum(p.n_solves for p in parts),
        next((p.solver for p in reversed(parts) if p.solver), None),
        max(p.max_repair for p in parts), sum(p.n_fallbacks for p in parts), by_solver,
        sum(p.n_newton for p in parts), any(p.barrier_chosen for p in parts),
        sum(p.n_failed for p in parts))


@dataclass
class _ScaledLSQ:
    """One problem of :func:`_solve_stable_lsq`, as given and as the solvers see it.

    ``H`` is ``hessian`` over ``scale`` (its largest entry in magnitude) plus the ridge, and
    ``q / scale`` its linear term. ``cuts`` holds, per block, the cut directions
    so far: the warm start's, then those every stage adds (in place).
    """

    hessian: np.ndarray  # symmetrized, in the caller's units: the objective compared
    q: np.ndarray
    H: np.ndarray
    scale: float
    starts: list
    constraint: LyapunovConstraint
    eps: float
    warm: list  # BlockWarmStart per block
    cuts: list


def _scaled_problem(hessian, q, blocks, eps, cuts, constraint, relative_ridge):
    """The :class:`_ScaledLSQ` of a call: its constraint, warm starts and ridged Hessian."""
    hessian = 0.5 * (np.asarray(hessian, dtype=float) + np.asarray(hessian, dtype=float).T)
    q = np.asarray(q, dtype=float)
    n_var = q.shape[0]
    sizes = {n for _, n in blocks}
    if len(sizes) > 1:
        raise ValueError(f"All constrained blocks must have one size, got {sorted(sizes)}.")
    constraint = constraint if constraint is not None else LyapunovConstraint(
        sizes.pop() if sizes else 1)
    starts = [start for start, _ in blocks]
    warm = [_as_block_warm_start(c) for c in cuts] if cuts is not None else []
    if len(warm) != len(blocks):
        warm = [BlockWarmStart([]) for _ in blocks]
    cuts = [list(w.directions) for w in warm]
    # Whiten: with H = L L^T and y = L^T z the QP solver sees an identity
    # Hessian, which first-order solvers such as OSQP converge on quickly.
    scale = max(np.abs(hessian).max(), 1e-300)
    ridge = relative_ridge * max(np.trace(hessian) / (scale * n_var), 1e-3)
    H = hessian / scale + ridge * np.eye(n_var)
    return _ScaledLSQ(hessian, q, H, scale, starts, constraint, eps, warm, cuts)


def _solve_stable_lsq(hessian, q, blocks, eps, solver, cuts, tol, max_rounds, constraint,
                      relative_ridge):
    """:func:`solve_stable_lsq` with the ridge ``relative_ridge`` (relative to the
    mean diagonal of the scaled Hessian, at least ``1e-3``)."""
    lsq = _scaled_problem(hessian, q, blocks, eps, cuts, constraint, relative_ridge)
    n, starts = lsq.constraint.n, lsq.starts
    if n == 2 and starts and _independent_blocks(lsq.H, starts, n):
        exact = _closed_form(lsq)
        if exact is not None:
            return exact
    qp, x = _unconstrained(lsq, solver)
    if not starts or np.all(_block_eigh(x, starts, lsq.constraint)[0][:, 0] >= eps):
        return StableLSQResult(x, lsq.warm)  # the unconstrained optimum is feasible
    qp.interiors = [w.interior for w in lsq.warm]
    # Cutting planes first, up to 3-D (measured: a median of one QP round per
    # problem): the previous call's active cuts and, at the unconstrained
    # point, the most violated direction of every block with its fan of
    # tilts, for a few rounds at the loop's tolerance. From 4-D on the loop
    # needs 16 rounds and more, and the previous call's cuts alone were kept
    # in 1 of 38 forward M-steps of a 7-D fit: the interior-point method runs
    # at once.
    if n <= _CUT_FIRST_MAX_DIM:
        answer = _cut_first(lsq, qp, x, tol, max_rounds)
        if answer is not None:
            return answer
    point = _interior_point(lsq, qp, x)
    x_barrier, repair_barrier = _certified(point.x, starts, lsq.constraint, eps)
    if point.converged:
        # within the duality gap of the optimum and strictly feasible: a QP
        # cut along its active directions could only gain the gap (measured
        # in 7-D: the QP's repaired answer never beat it, at 3-4 solves of
        # 10-25 ms per problem)
        return qp.result(x_barrier, _active_directions(point), repair_barrier, point,
                         barrier_chosen=True)
    return _after_stopping_short(lsq, qp, x, point, x_barrier, repair_barrier, tol,
                                 max_rounds)


def _closed_form(lsq):
    """Independent 2 x 2 blocks: the exact optimum, certified; None if a candidate fails."""
    # on the boundary the optimum's margin is eps up to rounding: aim a relative
    # 1e-9 inside (the repair's cushion), so the margin survives a change of units
    x_exact = solve_2x2_blocks(lsq.H, lsq.q / lsq.scale, lsq.starts,
                               lsq.eps * (1 + 1e-9) + 1e-15, lsq.constraint)
    if x_exact is None:
        return None
    x_exact, repair = _certified(x_exact, lsq.starts, lsq.constraint, lsq.eps)
    return StableLSQResult(x_exact, [BlockWarmStart(c) for c in lsq.cuts], max_repair=repair)


def _unconstrained(lsq, solver):
    """``(the whitened cut QP, the unconstrained minimizer)`` of ``lsq``."""
    n, n_var = lsq.constraint.n, lsq.q.shape[0]
    L = _hessian_factor(lsq.H)
    if n <= _CUT_FIRST_MAX_DIM:  # the QP runs first: it needs the whitening now
        qp = _CutQP(L, lsq.q / lsq.scale, lsq.starts, lsq.constraint, n_var, lsq.eps, solver)
        x = -qp.L_inv.T @ qp.q_white
    else:  # the interior point runs first: the whitening only if the QP is needed
        x = scipy.linalg.cho_solve((L, True), -lsq.q / lsq.scale)
        qp = _CutQP(L, lsq.q / lsq.scale, lsq.starts, lsq.constraint, n_var, lsq.eps, solver)
    return qp, x


def _cut_first(lsq, qp, x, tol, max_rounds):
    """A few cutting-plane rounds from the unconstrained minimizer ``x``: the
    certified answer once no block is violated beyond ``tol``, else None."""
    starts, constraint, eps, cuts = lsq.starts, lsq.constraint, lsq.eps, lsq.cuts
    for k, v in _violations(x, starts, constraint, eps, 0.0):
        for u in _cut_fan(_block_eigh(x, [starts[k]], constraint)[1][0], first=True):
            _add_cut(cuts[k], u)
    for _ in range(min(max_rounds, _MAX_CUT_ROUNDS)):
        x_cut = qp.solve(cuts, strict=False)
        if x_cut is None:
            break
        violated = _violations(x_cut, starts, constraint, eps, tol)
        if not violated:
            x_qp, repair = _certified(x_cut, starts, constraint, eps)
            return qp.result(x_qp, qp.active_cuts(cuts, x_cut), repair)
        for k, v in violated:
            _add_cut(cuts[k], v)
    return None


def _interior_point(lsq, qp, x):
    """The interior-point method's :class:`~lpv_estimators._core.lmi_barrier.BarrierPoint`
    from the unconstrained minimizer ``x``; its restart points go to ``qp``."""
    # the previous call's restart points (nearby problems: the next EM iteration)
    warm_points = [None if w.interior is None else (w.interior[0], w.interior[1] / lsq.scale)
                   for w in lsq.warm]
    point = barrier_stable_lsq(lsq.H, lsq.q / lsq.scale, lsq.starts, lsq.constraint.n,
                               lsq.eps, lsq.constraint, x0=x, warm=warm_points)
    qp.interiors = [(z_k, Z_k * lsq.scale) for z_k, Z_k in point.restarts]
    return point


def _after_stopping_short(lsq, qp, x, point, x_barrier, repair_barrier, tol, max_rounds):
    """The interior-point method stopped short: the QP cut along its active
    directions is the answer, with retries, fallbacks and rounds, unless the
    interior point (``x_barrier``, certified) has the lower objective."""
    _cut_along_active_directions(lsq, point, x)
    x_best = _stopped_short_rounds(lsq, qp, tol, max_rounds)
    x_qp, repair_qp = _certified(x_best, lsq.starts, lsq.constraint, lsq.eps)
    if _objective(lsq, x_barrier) < _objective(lsq, x_qp):
        return qp.result(x_barrier, qp.active_cuts(lsq.cuts, x_best), repair_barrier, point,
                         barrier_chosen=True)
    return qp.result(x_qp, qp.active_cuts(lsq.cuts, x_best), repair_qp, point)


def _cut_along_active_directions(lsq, point, x):
    """Add the interior point's active directions to the cuts; if it found none, the
    fan of the most violated direction of every block violated at ``x``."""
    cuts = lsq.cuts
    for k, directions in enumerate(point.directions):
        for v in directions:
            _add_cut(cuts[k], v)
    if not any(cuts):  # no active direction found: cut where x violates most
        w_all, V_all = _block_eigh(x, lsq.starts, lsq.constraint)
        for k, (w, V) in enumerate(zip(w_all, V_all)):
            if w[0] < lsq.eps:
                cuts[k].extend(_cut_fan(V, first=True))


def _stopped_short_rounds(lsq, qp, tol, max_rounds):
    """The last of a few strict QP rounds, each adding the cuts its answer violates."""
    x_best = None
    # the interior point's answer is strictly feasible and certified: the QP may
    # only improve on it, in a few rounds (measured: 50 rounds of failing solves
    # and fallbacks took a minute per M-step on scikit-learn's 11-sample checks)
    for _ in range(max(1, min(max_rounds, _STOPPED_SHORT_ROUNDS))):
        x_qp = qp.solve(lsq.cuts, strict=True)
        x_best = x_qp
        new_cut = False
        for k, v in _violations(x_qp, lsq.starts, lsq.constraint, lsq.eps, tol):
            new_cut |= _add_cut(lsq.cuts[k], v)
        if not new_cut:
            break
    return x_best


def _objective(lsq, z):
    """``0.5 z^T H z + q^T z`` in the caller's units."""
    return 0.5 * z @ lsq.hessian @ z + lsq.q @ z


def _independent_blocks(H, starts, n):
    """True when the blocks cover every variable and ``H`` couples none of them."""
    size = n * n
    if len(starts) * size != H.shape[0]:
        return False
    mask = np.ones(H.shape, dtype=bool)
    for start in starts:
        mask[start:start + size, start:start + size] = False
    return not np.any(H[mask])
