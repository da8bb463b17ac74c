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
"""

import functools
from dataclasses import dataclass, field

import numpy as np
import qpsolvers
import scipy.linalg
import scipy.sparse as sp

from .lmi_2x2 import solve_2x2_blocks
from .lmi_barrier import barrier_stable_lsq
from ..policy.lyapunov import LyapunovConstraint, make_symmetric_part_definite, symmetric_margin

__all__ = [
    "FALLBACK_ORDER",
    "OPTIMALITY_TOL",
    "BlockWarmStart",
    "QPSolverError",
    "SolverDiagnostics",
    "StableLSQResult",
    "check_solver",
    "make_symmetric_part_definite",
    "solve_stable_lsq",
    "symmetric_margin",
]


#: The backends tried, in this order, after the requested one fails (those installed):
#: OSQP (the solver of record), then interior-point methods (Clarabel, PIQP), an
#: augmented Lagrangian (ProxQP), HiGHS, CVXOPT, and SCS (first order, least accurate)
#: last. Fixed, so that a fit does not depend on what else happens to be installed;
#: another backend is used only when asked for by name.
FALLBACK_ORDER = ("osqp", "clarabel", "piqp", "proxqp", "highs", "cvxopt", "scs")
#: A solution is accepted when its primal residual, dual residual and duality gap
#: are all at most this (``qpsolvers.Solution.is_optimal``; the QPs are scaled to
#: a unit Hessian, where OSQP's answers measured up to 3e-7).
OPTIMALITY_TOL = 1e-5


def _is_optimal(solution):
    """A finite solution that ``Solution.is_optimal(OPTIMALITY_TOL)`` accepts."""
    x = getattr(solution, "x", None)  # a backend may return no solution object
    if not getattr(solution, "found", False) or x is None or not np.all(np.isfinite(x)):
        return False
    try:
        return bool(solution.is_optimal(OPTIMALITY_TOL))
    except Exception:  # a backend without dual multipliers: unverifiable
        return False


def _resolve_osqp_algebra_once():
    """Make osqp>=1 pick its linear-algebra backend once, not on every solve.

    Each ``osqp.OSQP()`` tries to import the optional CUDA and MKL backends;
    failed imports are not cached, and retrying them on every QP can cost
    more than the solve itself. Resolving the default once chooses exactly the
    backend osqp would choose, so behaviour is unchanged.
    """
    try:
        import osqp.interface as interface
    except ImportError:  # pragma: no cover - osqp is a dependency
        return
    if getattr(interface, "OSQP_ALGEBRA_BACKEND", "unset") is None and hasattr(
            interface, "default_algebra"):
        interface.OSQP_ALGEBRA_BACKEND = interface.default_algebra()


_resolve_osqp_algebra_once()


_MAX_WARM_CUTS = 8  # cuts per block carried over to the next call
_MAX_CUT_ROUNDS = 4  # cutting-plane QP rounds before the barrier method takes over
_STOPPED_SHORT_ROUNDS = 3  # QP rounds after an interior point that stopped short
_CUT_FIRST_MAX_DIM = 3  # block size up to which those rounds run (see solve_stable_lsq)
#: eigenvalue floor (relative to the largest) of a least-squares Hessian that rounds to
#: singular, see _hessian_factor
HESSIAN_FLOOR = 1e-10
#: ridge of the scaled least-squares Hessian (relative to its mean diagonal), and the one
#: of the retry after every QP backend failed (see solve_stable_lsq)
RIDGE, RETRY_RIDGE = 1e-10, 1e-6


class QPSolverError(RuntimeError):
    """Raised when no QP solver returns a usable solution."""


@dataclass
class StableLSQResult:
    """Solution of :func:`solve_stable_lsq`.

    Attributes
    ----------
    x : ndarray of shape (n_variables,)
        Minimizer; every constrained block satisfies its LMI exactly.
    cuts : list of BlockWarmStart
        Per block: the active cut directions, reusable as a warm start.
    n_solves : int
        Number of QP solves (0 when the unconstrained optimum was feasible).
    solver : str or None
        Backend that produced the last solve.
    max_repair : float
        Largest eigenvalue shift applied by the final certificate.
    """

    x: np.ndarray
    cuts: list = field(default_factory=list)
    n_solves: int = 0
    solver: str | None = None
    max_repair: float = 0.0
    n_fallbacks: int = 0  # solves answered by another backend than the requested one
    by_solver: dict = field(default_factory=dict)  # backend -> number of solves
    n_newton: int = 0  # Newton steps of the barrier method (0: not needed)
    barrier_chosen: bool = False  # the barrier point beat the QP's (repaired) answer
    n_failed: int = 0  # QP solves that refined a certified answer and failed (ignored)


@dataclass
class BlockWarmStart:
    """Per-block warm start of :func:`solve_stable_lsq`.

    ``interior``: the interior-point method's restart point of the block (its
    variables and its dual matrix in the unscaled problem's units), or None.
    """

    directions: list  # unit whitened cut directions that were active
    interior: tuple | None = None


@dataclass
class SolverDiagnostics:
    """What the QP solver did over a fit: reaches the estimator as ``solver_info_``."""

    requested: str
    n_calls: int = 0  # constrained least-squares problems
    n_solves: int = 0  # QP solves (cutting-plane rounds)
    n_fallbacks: int = 0
    max_repair: float = 0.0
    solvers_used: dict = field(default_factory=dict)
    n_newton: int = 0  # Newton steps of the barrier method
    n_barrier_chosen: int = 0  # problems answered by the barrier point
    n_failed: int = 0  # polishing QP solves that failed (the barrier point answered)
    n_kept: int = 0  # local systems kept from the last iteration: no backend solved them
    n_lyapunov_steps: int = 0  # accepted likelihood steps on P
    n_lyapunov_refused: int = 0  # trial steps on P that did not fit better

    def add(self, result):
        """Account for one :class:`StableLSQResult`."""
        self.n_calls += 1
        self.n_newton += result.n_newton
        self.n_barrier_chosen += int(result.barrier_chosen)
        self.n_failed += result.n_failed
        self.n_solves += result.n_solves
        self.n_fallbacks += result.n_fallbacks
        self.max_repair = max(self.max_repair, result.max_repair)
        for name, count in result.by_solver.items():
            self.solvers_used[name] = self.solvers_used.get(name, 0) + count

    def add_newton(self, n_newton):
        """Account for one problem solved by an interior-point method alone."""
        self.n_calls += 1
        self.n_newton += n_newton

    def merge(self, other):
        """Accumulate another fit stage's diagnostics (e.g. an HMM subtask's)."""
        self.n_calls += other.n_calls
        self.n_newton += other.n_newton
        self.n_barrier_chosen += other.n_barrier_chosen
        self.n_failed += other.n_failed
        self.n_kept += other.n_kept
        self.n_lyapunov_steps += other.n_lyapunov_steps
        self.n_lyapunov_refused += other.n_lyapunov_refused
        self.n_solves += other.n_solves
        self.n_fallbacks += other.n_fallbacks
        self.max_repair = max(self.max_repair, other.max_repair)
        for name, count in other.solvers_used.items():
            self.solvers_used[name] = self.solvers_used.get(name, 0) + count
        return self

    def as_dict(self):
        return dict(solver=self.requested, n_calls=self.n_calls, n_solves=self.n_solves,
                    n_fallbacks=self.n_fallbacks, solvers_used=dict(self.solvers_used),
                    max_repair=float(self.max_repair), n_newton=self.n_newton,
                    n_barrier_chosen=self.n_barrier_chosen, n_failed=self.n_failed,
                    n_kept=self.n_kept, n_lyapunov_steps=self.n_lyapunov_steps,
                    n_lyapunov_refused=self.n_lyapunov_refused)


def check_solver(solver):
    """Validate a qpsolvers backend name and return it."""
    if not isinstance(solver, str):
        raise TypeError(f"solver must be a str, got {type(solver).__name__}.")
    if solver not in qpsolvers.available_solvers:
        raise ValueError(
            f"Unknown or unavailable QP solver {solver!r}; installed qpsolvers "
            f"backends are {sorted(qpsolvers.available_solvers)}."
        )
    return solver


def _solver_settings(solver, attempt):
    """Backend settings of one attempt: quiet, and no status error raised.

    OSQP's first attempt may take up to 40000 iterations, ten times OSQP's
    default: a few ill-conditioned M-step problems need more than the
    default's 4000. A solve that returns
    without success makes qpsolvers warn ("OSQP exited with status ...");
    the caller handles it (retry, fallback, or a certified answer it already
    has), and the warning is not filtered: filtering would change the
    process-wide warnings filters, which is not safe in threads.
    """
    if solver == "osqp":
        base = dict(
            eps_abs=1e-7, eps_rel=1e-7, max_iter=40000, polishing=True,
            raise_error=False, verbose=False,
        )
        if attempt > 0:
            base.update(max_iter=200000, rho=1.0, adaptive_rho=True, scaling=20)
        return base
    return {}


def _with_active_row(H, q, G, h):
    """The QP with one more variable ``t``: ``0.5 t^2 - t`` subject to ``t <= 0``.

    The added constraint is active at every optimum (``t = 0``, multiplier
    1) and leaves the other variables' solution unchanged. osqp 1.x prints
    "Polishing not needed - no active set detected at optimal point" on
    ``sys.stdout`` whatever its ``verbose`` setting when no constraint is
    active (osqp/osqp issue 785); with this row one always is, so nothing is
    printed and, when no cut is active, polishing solves the unconstrained
    problem exactly. Silencing the message at its source keeps ``sys.stdout``
    untouched, which redirecting it would not (a process-wide change that
    breaks concurrent fits in threads).
    """
    # built from the CSC arrays and a dense G: scipy.sparse.block_diag took
    # 0.7 ms per solve here, more than OSQP's set-up and solve together
    H, n = sp.csc_matrix(H), len(q)
    H_aug = sp.csc_matrix((np.append(H.data, 1.0), np.append(H.indices, n),
                           np.append(H.indptr, H.indptr[-1] + 1)), shape=(n + 1, n + 1))
    G_aug = np.zeros((G.shape[0] + 1, n + 1))
    G_aug[:-1, :-1] = G.toarray() if sp.issparse(G) else G
    G_aug[-1, -1] = 1.0
    return H_aug, np.append(q, -1.0), sp.csc_matrix(G_aug), np.append(h, 0.0)


def _solve_qp(H, q, G, h, solver, strict=True):
    """One QP solve with retries and fallbacks; never returns ``None``.

    ``strict=False`` (the QP only refines an answer the caller already has):
    one attempt of ``solver``, ``(None, None)`` when it fails. Nothing here
    changes process-wide state (``sys.stdout``, the warnings filters), so
    concurrent solves in threads are safe.
    """
    candidates = [solver] + [s for s in FALLBACK_ORDER
                             if s != solver and s in qpsolvers.available_solvers]
    if not strict:
        candidates = [solver]
    H = H if sp.issparse(H) else sp.csc_matrix(H)
    n_var = q.shape[0]
    failures = []
    for name in candidates:
        # a failed status is handled here (retry, fall back, raise)
        problem = qpsolvers.Problem(*(_with_active_row(H, q, G, h) if name == "osqp"
                                      else (H, q, sp.csc_matrix(G), h)))
        for attempt in range(2 if name == "osqp" and strict else 1):
            try:
                solution = qpsolvers.solve_problem(
                    problem, solver=name, **_solver_settings(name, attempt))
            except Exception as exc:  # solver-specific errors
                failures.append(f"{name}: {exc}")
                continue
            if _is_optimal(solution):
                return solution.x[:n_var], name
            failures.append(f"{name}: no optimal solution (attempt {attempt + 1})")
    if not strict:
        return None, None
    raise QPSolverError(
        "No QP solver returned a solution for the stability-constrained "
        "least-squares problem: " + "; ".join(failures)
    )


def _block_eigh(x, blocks, constraint):
    """Whitened eigen-decompositions of every block (eigenvalues ascending)."""
    n = constraint.n
    M = np.stack([x[start:start + n * n].reshape(n, n) for start in blocks])
    return constraint.eigh(M)


def _block(x, start, n):
    return x[start:start + n * n].reshape(n, n)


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
        qpsolvers backend; the installed backends of :data:`FALLBACK_ORDER` are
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


def _solve_stable_lsq(hessian, q, blocks, eps, solver, cuts, tol, max_rounds, constraint,
                      relative_ridge):
    """:func:`solve_stable_lsq` with the ridge ``relative_ridge`` (relative to the
    mean diagonal of the scaled Hessian, at least ``1e-3``)."""
    hessian = 0.5 * (np.asarray(hessian, dtype=float) + np.asarray(hessian, dtype=float).T)
    q = np.asarray(q, dtype=float)
    n_var = q.shape[0]
    sizes = {n for _, n in blocks}
    if len(sizes) > 1:
        raise ValueError(f"All constrained blocks must have one size, got {sorted(sizes)}.")
    constraint = constraint if constraint is not None else LyapunovConstraint(
        sizes.pop() if sizes else 1)
    n = constraint.n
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
    if n == 2 and starts and _independent_blocks(H, starts, n):
        # on the boundary the optimum's margin is eps up to rounding: aim a relative
        # 1e-9 inside (the repair's cushion), so the margin survives a change of units
        x_exact = solve_2x2_blocks(H, q / scale, starts, eps * (1 + 1e-9) + 1e-15, constraint)
        if x_exact is not None:
            x_exact, repair = _certified(x_exact, starts, constraint, eps)
            return StableLSQResult(x_exact, [BlockWarmStart(c) for c in cuts],
                                   max_repair=repair)
    L = _hessian_factor(H)
    if n <= _CUT_FIRST_MAX_DIM:  # the QP runs first: it needs the whitening now
        qp = _CutQP(L, q / scale, starts, constraint, n_var, eps, solver)
        x = -qp.L_inv.T @ qp.q_white
    else:  # the interior point runs first: the whitening only if the QP is needed
        x = scipy.linalg.cho_solve((L, True), -q / scale)
        qp = _CutQP(L, q / scale, starts, constraint, n_var, eps, solver)
    if not starts or np.all(_block_eigh(x, starts, constraint)[0][:, 0] >= eps):
        return StableLSQResult(x, warm)  # the unconstrained optimum is feasible
    qp.interiors = [w.interior for w in warm]
    # Cutting planes first, up to 3-D (measured: a median of one QP round per
    # problem): the previous call's active cuts and, at the unconstrained
    # point, the most violated direction of every block with its fan of
    # tilts, for a few rounds at the loop's tolerance. From 4-D on the loop
    # needs 16 rounds and more, and the previous call's cuts alone were kept
    # in 1 of 38 forward M-steps of a 7-D fit: the interior-point method runs
    # at once.
    if n <= _CUT_FIRST_MAX_DIM:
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
    # the previous call's restart points (nearby problems: the next EM iteration)
    warm_points = [None if w.interior is None else (w.interior[0], w.interior[1] / scale)
                   for w in warm]
    point = barrier_stable_lsq(H, q / scale, starts, n, eps, constraint, x0=x,
                               warm=warm_points)
    qp.interiors = [(z_k, Z_k * scale) for z_k, Z_k in point.restarts]
    x_barrier, repair_barrier = _certified(point.x, starts, constraint, eps)
    if point.converged:
        # within the duality gap of the optimum and strictly feasible: a QP
        # cut along its active directions could only gain the gap (measured
        # in 7-D: the QP's repaired answer never beat it, at 3-4 solves of
        # 10-25 ms per problem)
        return qp.result(x_barrier, _active_directions(point), repair_barrier, point,
                         barrier_chosen=True)
    # The interior-point method stopped short: the QP cut along its active
    # directions is the answer, with retries, fallbacks and rounds.
    for k, directions in enumerate(point.directions):
        for v in directions:
            _add_cut(cuts[k], v)
    if not any(cuts):  # no active direction found: cut where x violates most
        w_all, V_all = _block_eigh(x, starts, constraint)
        for k, (w, V) in enumerate(zip(w_all, V_all)):
            if w[0] < eps:
                cuts[k].extend(_cut_fan(V, first=True))
    x_best = None
    # the interior point's answer is strictly feasible and certified: the QP may
    # only improve on it, in a few rounds (measured: 50 rounds of failing solves
    # and fallbacks took a minute per M-step on scikit-learn's 11-sample checks)
    for _ in range(max(1, min(max_rounds, _STOPPED_SHORT_ROUNDS))):
        x_qp = qp.solve(cuts, strict=True)
        x_best = x_qp
        new_cut = False
        for k, v in _violations(x_qp, starts, constraint, eps, tol):
            new_cut |= _add_cut(cuts[k], v)
        if not new_cut:
            break
    x_qp, repair_qp = _certified(x_best, starts, constraint, eps)

    def objective(z):
        return 0.5 * z @ hessian @ z + q @ z

    if objective(x_barrier) < objective(x_qp):
        return qp.result(x_barrier, qp.active_cuts(cuts, x_best), repair_barrier, point,
                         barrier_chosen=True)
    return qp.result(x_qp, qp.active_cuts(cuts, x_best), repair_qp, point)


def _independent_blocks(H, starts, n):
    """True when the blocks cover every variable and ``H`` couples none of them."""
    size = n * n
    if len(starts) * size != H.shape[0]:
        return False
    mask = np.ones(H.shape, dtype=bool)
    for start in starts:
        mask[start:start + size, start:start + size] = False
    return not np.any(H[mask])


def _active_directions(point):
    return [list(d)[-_MAX_WARM_CUTS:] for d in point.directions]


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


def _as_block_warm_start(item):
    return item if isinstance(item, BlockWarmStart) else BlockWarmStart(list(item))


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
