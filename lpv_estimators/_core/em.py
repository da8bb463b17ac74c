"""The EM driver shared by LPV-EM and HMM-LPV (Baum-Welch).

* :func:`em_loop` -- the convergence monitor: alternate E- and M-steps until
  the mean per-sample log-likelihood changes by less than ``tol`` (as
  :class:`sklearn.mixture.GaussianMixture`), at most ``max_iter`` times.
* :func:`best_of_restarts` -- run restarts (in parallel through joblib when
  ``n_jobs`` asks for it), keep the best lower bound, warn with a
  :class:`~sklearn.exceptions.ConvergenceWarning` when that run did not
  converge, and report at ``verbose``.
"""

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.parallel import Parallel, delayed

__all__ = ["EMResult", "best_of_restarts", "em_loop"]


@dataclass
class EMResult:
    """One EM run: its parameters and how it ended."""

    params: Any
    lower_bound: float  # mean per-sample log-likelihood at ``params``
    n_iter: int
    converged: bool
    diagnostics: Any = None  # SolverDiagnostics of the run's constrained M-steps


def em_loop(e_step, m_step, max_iter, tol, verbose=0):
    """Alternate ``e_step`` and ``m_step`` until the lower bound settles.

    Parameters
    ----------
    e_step : callable
        ``() -> (lower_bound, statistics)`` at the current parameters.
    m_step : callable
        ``statistics -> None``: updates the parameters the closures share.
    max_iter : int
    tol : float
        Convergence threshold on the change of the lower bound.
    verbose : int, default=0
        ``> 1`` prints the lower bound of every iteration.

    Returns
    -------
    lower_bound : float
        At the final parameters.
    n_iter : int
    converged : bool
    """
    lower_bound = -np.inf
    n_iter = 0
    for n_iter in range(1, max_iter + 1):
        new_bound, statistics = e_step()
        if verbose > 1:
            print(f"  iteration {n_iter}: {new_bound:.5f}")
        if abs(new_bound - lower_bound) < tol:
            return new_bound, n_iter, True
        lower_bound = new_bound
        m_step(statistics)
    return e_step()[0], n_iter, False


def best_of_restarts(run, restarts, *, name, n_jobs=None, verbose=0):
    """The best lower bound among ``run(*args)`` for every ``args`` of ``restarts``.

    Ties go to the first run. Each run returns an :class:`EMResult`. With
    ``n_jobs`` None or 1, or a single run, the runs are called in this
    thread, in order, whatever joblib backend is active: inside a search that
    joblib already runs in parallel (on dask, say) the restarts would
    otherwise become nested tasks (measured: a search on a separately started
    dask cluster then deadlocked, every worker waiting for its nested tasks),
    and scikit-learn's ``Parallel`` swaps the process-wide warnings filters
    around each task (see :mod:`~lpv_estimators._core.threads`).
    """
    restarts = list(restarts)
    if n_jobs in (None, 1) or len(restarts) < 2:
        results = [run(*args) for args in restarts]
    else:
        results = Parallel(n_jobs=n_jobs)(delayed(run)(*args) for args in restarts)
    best = results[int(np.argmax([r.lower_bound for r in results]))]
    if not best.converged:
        warnings.warn(
            f"Best {name} run did not converge; try a larger max_iter, a larger tol or "
            "other initializations.", ConvergenceWarning,
        )
    if verbose:
        print(f"{name}: best of {len(results)} runs, lower bound {best.lower_bound:.4f}, "
              f"{best.n_iter} iterations, converged={best.converged}")
        d = best.diagnostics
        if d is not None:
            used = ", ".join(f"{k}: {v}" for k, v in sorted(d.solvers_used.items())) or "none"
            print(f"  QP solves {d.n_solves} in {d.n_calls} problems ({used}); "
                  f"{d.n_fallbacks} answered by a fallback backend instead of "
                  f"{d.requested!r}; largest certificate repair {d.max_repair:.3g}")
    return best
