"""Least squares under a Lyapunov LMI through a QP solver.

The stability constraints of every constrained M-step in this package are
linear matrix inequalities (LMIs) on square blocks of the decision vector::

    minimize    0.5 z^T H z + q^T z
    subject to  M_k(z)^T P + P M_k(z) >= eps P     for every block k,

where ``M_k(z)`` is a row-major ``n x n`` slice of ``z`` and ``P`` the
Lyapunov matrix of a :class:`~lpv_estimators._lyapunov.LyapunovConstraint`
(``P = I``: ``M + M^T >= eps I``, the paper's form). An LMI is not a QP
constraint, so it is imposed through a cutting-plane loop: solve the QP, find
the most violated (whitened) eigenvector of each block, add the linear cut the
constraint object gives for it, solve again. The loop ends when every block
is feasible within a tolerance; a final exact eigenvalue certificate then
repairs any residual violation (the constraint object's repair), so the
returned blocks satisfy the constraint exactly.

When the unconstrained minimizer is already feasible it is the constrained
optimum too, and it is returned without calling the solver.
"""

import contextlib
import io
import warnings
from dataclasses import dataclass, field

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ._lyapunov import LyapunovConstraint, make_symmetric_part_definite, symmetric_margin

__all__ = [
    "QPSolverError",
    "SolverDiagnostics",
    "StableLSQResult",
    "check_solver",
    "make_symmetric_part_definite",
    "solve_stable_lsq",
    "symmetric_margin",
]


def _resolve_osqp_algebra_once():
    """Make osqp>=1 pick its linear-algebra backend once, not on every solve.

    Each ``osqp.OSQP()`` tries to import the optional CUDA and MKL backends;
    failed imports are not cached, which costs about 0.5 ms per QP here (more
    than the solve itself). Resolving the default once chooses exactly the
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


class QPSolverError(RuntimeError):
    """Raised when no QP solver returns a usable solution."""


@dataclass
class StableLSQResult:
    """Solution of :func:`solve_stable_lsq`.

    Attributes
    ----------
    x : ndarray of shape (n_variables,)
        Minimizer; every constrained block satisfies its LMI exactly.
    cuts : list of list of ndarray
        Cut directions per block, reusable as a warm start.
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


@dataclass
class SolverDiagnostics:
    """What the QP solver did over a fit: reaches the estimator as ``solver_info_``."""

    requested: str
    n_calls: int = 0  # constrained least-squares problems
    n_solves: int = 0  # QP solves (cutting-plane rounds)
    n_fallbacks: int = 0
    max_repair: float = 0.0
    solvers_used: dict = field(default_factory=dict)

    def add(self, result):
        """Account for one :class:`StableLSQResult`."""
        self.n_calls += 1
        self.n_solves += result.n_solves
        self.n_fallbacks += result.n_fallbacks
        self.max_repair = max(self.max_repair, result.max_repair)
        for name, count in result.by_solver.items():
            self.solvers_used[name] = self.solvers_used.get(name, 0) + count

    def merge(self, other):
        """Accumulate another fit stage's diagnostics (e.g. an HMM subtask's)."""
        self.n_calls += other.n_calls
        self.n_solves += other.n_solves
        self.n_fallbacks += other.n_fallbacks
        self.max_repair = max(self.max_repair, other.max_repair)
        for name, count in other.solvers_used.items():
            self.solvers_used[name] = self.solvers_used.get(name, 0) + count
        return self

    def as_dict(self):
        return dict(solver=self.requested, n_calls=self.n_calls, n_solves=self.n_solves,
                    n_fallbacks=self.n_fallbacks, solvers_used=dict(self.solvers_used),
                    max_repair=float(self.max_repair))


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
    if solver == "osqp":
        base = dict(
            eps_abs=1e-7, eps_rel=1e-7, max_iter=4000, polishing=True,
            raise_error=False, verbose=False,
        )
        if attempt > 0:
            base.update(max_iter=200000, rho=1.0, adaptive_rho=True, scaling=20)
        return base
    return {}


def _silenced():
    """Capture what a backend prints on ``sys.stdout`` during a solve.

    osqp 1.x prints "Polishing not needed - no active set detected at optimal
    point" (through Python's ``sys.stdout``) whatever its ``verbose`` setting,
    in the middle of the user's output.
    """
    return contextlib.redirect_stdout(io.StringIO())


def _solve_qp(P, q, G, h, solver, initvals):
    """One QP solve with retries and fallbacks; never returns ``None``."""
    candidates = [solver] + [s for s in qpsolvers.available_solvers if s != solver]
    P = P if sp.issparse(P) else sp.csc_matrix(P)
    problem = qpsolvers.Problem(P, q, sp.csc_matrix(G), h)
    failures = []
    for name in candidates:
        for attempt in range(2 if name == "osqp" else 1):
            try:
                quiet = _silenced() if name == "osqp" else contextlib.nullcontext()
                with warnings.catch_warnings(), quiet:
                    # a failed status is handled here (retry, fall back, raise)
                    warnings.filterwarnings("ignore", module="qpsolvers")
                    solution = qpsolvers.solve_problem(
                        problem, solver=name, initvals=initvals,
                        **_solver_settings(name, attempt),
                    )
            except Exception as exc:  # solver-specific errors
                failures.append(f"{name}: {exc}")
                continue
            x = getattr(solution, "x", None)  # a backend may return no solution object
            if getattr(solution, "found", False) and x is not None and np.all(np.isfinite(x)):
                return x, name
            failures.append(f"{name}: no solution (attempt {attempt + 1})")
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


def solve_stable_lsq(
    P, q, blocks, *, eps, solver="osqp", cuts=None, tol=1e-3, max_rounds=50,
    constraint=None,
):
    """Minimize ``0.5 z^T P z + q^T z`` subject to block Lyapunov LMIs.

    Parameters
    ----------
    P : ndarray of shape (n_variables, n_variables)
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
        qpsolvers backend; the other installed backends are fallbacks.
    cuts : list of list of ndarray, optional
        Whitened cut directions per block from an earlier call (warm start).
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
    >>> from lpv_estimators._stable_qp import solve_stable_lsq, symmetric_margin
    >>> target = np.array([[1.0, 3.0], [-1.0, -0.5]])  # unstable symmetric part
    >>> res = solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)
    >>> bool(symmetric_margin(res.x.reshape(2, 2)) >= 0.1)
    True
    """
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    q = np.asarray(q, dtype=float)
    n_var = q.shape[0]
    sizes = {n for _, n in blocks}
    if len(sizes) > 1:
        raise ValueError(f"All constrained blocks must have one size, got {sorted(sizes)}.")
    constraint = constraint if constraint is not None else LyapunovConstraint(
        sizes.pop() if sizes else 1)
    starts = [start for start, _ in blocks]
    cuts = [list(c) for c in cuts] if cuts is not None else [[] for _ in blocks]
    if len(cuts) != len(blocks):
        cuts = [[] for _ in blocks]
    # Whiten: with P = L L^T and y = L^T z the solver sees an identity
    # Hessian, which first-order solvers such as OSQP converge on quickly.
    scale = max(np.abs(P).max(), 1e-300)
    ridge = 1e-10 * max(np.trace(P) / (scale * n_var), 1e-3)
    L = np.linalg.cholesky(P / scale + ridge * np.eye(n_var))
    L_inv = np.linalg.inv(L)  # tiny and dense: matmuls beat triangular solves
    q_white = L_inv @ (q / scale)
    x = -L_inv.T @ q_white
    n_solves, used, by_solver = 0, None, {}
    G_white = h = None
    for _ in range(max_rounds + 1):
        new_cut = False
        if starts:
            w_all, V_all = _block_eigh(x, starts, constraint)
        else:
            w_all = V_all = []
        for k, (w, V) in enumerate(zip(w_all, V_all)):
            if w[0] < eps - tol * max(eps, np.abs(w).max()):
                old = np.array(cuts[k]) if cuts[k] else np.zeros((0, len(w)))
                for v in _cut_fan(V, first=n_solves == 0):
                    # A direction already cut is violated only by solver accuracy.
                    if not np.any(np.abs(old @ v) >= 1.0 - 1e-10):
                        cuts[k].append(v)
                        new_cut = True
        if not new_cut or n_solves >= max_rounds:
            break
        G, h = _cut_rows(cuts, starts, constraint, n_var, eps)
        G_white = G @ L_inv.T
        norms = np.linalg.norm(G_white, axis=1)
        G_white, h = G_white / norms[:, None], h / norms
        y, used = _solve_qp(sp.identity(n_var, format="csc"), q_white, G_white, h,
                            solver, None)
        by_solver[used] = by_solver.get(used, 0) + 1
        x = L_inv.T @ y
        n_solves += 1
    if G_white is not None:
        # Keep only the (nearly) active cuts as the warm start of the next call.
        active = G_white @ (L.T @ x) - h > -1e-6
        flat = [(k, v) for k, block_cuts in enumerate(cuts) for v in block_cuts]
        cuts = [[] for _ in blocks]
        for (k, v), keep in zip(flat, active):
            if keep:
                cuts[k].append(v)
        # near-parallel active cuts make the QP degenerate: keep the newest few
        cuts = [block_cuts[-_MAX_WARM_CUTS:] for block_cuts in cuts]
    max_repair = 0.0
    x = x.copy()
    n = constraint.n
    if starts:
        w_all, _ = _block_eigh(x, starts, constraint)
        for start, w in zip(starts, w_all):
            if w[0] >= eps:
                continue  # certified as it is
            M, shift = constraint.repair(_block(x, start, n), eps)
            x[start:start + n * n] = M.ravel()
            max_repair = max(max_repair, shift)
    return StableLSQResult(x, cuts, n_solves, used, max_repair,
                           n_fallbacks=sum(c for k, c in by_solver.items() if k != solver),
                           by_solver=by_solver)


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
