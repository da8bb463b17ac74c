"""The QP backends behind the stability-constrained least squares.

Which qpsolvers backends a constrained M-step's QP is handed to, in what
order, with what settings, and when an answer counts: :data:`FALLBACK_ORDER`
(fixed, so that a fit does not depend on what else is installed),
:func:`check_solver` (the estimators' ``solver`` parameter), and
``_solve_qp``, one QP solve with its retries and fallbacks that raises
:class:`QPSolverError` when no backend answers. Importing the module also
resolves osqp's linear-algebra backend once for the process.

Kept apart from the cutting-plane loop (:mod:`~lpv_estimators._core.cutting_planes`)
and the stages of :func:`~lpv_estimators._core.stable_qp.solve_stable_lsq`: this
is the only module that talks to qpsolvers, and nothing here changes
process-wide state, so concurrent solves in threads are safe.
"""

import numpy as np
import qpsolvers
import scipy.sparse as sp

__all__ = ["FALLBACK_ORDER", "OPTIMALITY_TOL", "QPSolverError", "check_solver"]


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


class QPSolverError(RuntimeError):
    """Raised when no QP solver returns a usable solution."""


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
