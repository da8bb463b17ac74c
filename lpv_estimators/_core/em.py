"""The EM skeleton shared by LPV-EM and HMM-LPV (Baum-Welch).

* :class:`ConvergenceMonitor` -- the history of the lower bound of one run,
  its stopping rule (the mean per-sample log-likelihood changes by less than
  ``tol``, as :class:`sklearn.mixture.GaussianMixture`) and the decreases it saw;
* :class:`EMRun` -- one EM run as a template with hooks, after
  :class:`sklearn.mixture._base.BaseMixture`: a subclass initializes the run
  in its constructor and supplies the E-step (:meth:`EMRun.expectation`), the
  M-step (:meth:`EMRun.maximization`) and what the run publishes
  (:meth:`EMRun.result_params`, :meth:`EMRun.diagnostics`); the concrete
  :meth:`EMRun.fit` alternates them under a monitor, at most ``max_iter``
  times, and returns an :class:`EMResult`;
* :func:`best_of_restarts` -- run restarts (in parallel through joblib when
  ``n_jobs`` asks for it), keep the best lower bound, warn with a
  :class:`~sklearn.exceptions.ConvergenceWarning` when that run did not
  converge or its bound decreased by more than ``tol`` (:func:`warn_about_run`),
  and report at ``verbose``.

How the two EM algorithms plug in:

* LPV-EM (:class:`lpv_estimators.lpv.em.LPVRun`): the constructor runs the
  first M-step from the initial responsibilities; the E-step returns the mean
  log-likelihood and the responsibilities (eq. 9); the M-step updates the
  :class:`~lpv_estimators.lpv.em.LPVParams` and the M-step memory (cutting
  planes, attractor shift); the run publishes those parameters and its
  solver diagnostics.
* Baum-Welch (:class:`lpv_estimators.hmm.em.BaumWelchRun`): the constructor
  segments the demonstrations and fits the first model on the segments; the
  E-step returns the mean log-likelihood and the subtask, termination and
  component posteriors; the M-step refits every subtask's LPV system and
  termination; the run publishes the
  :class:`~lpv_estimators.hmm.em.SequenceModel` and the subtasks' merged
  solver diagnostics.

SEDS does not plug in: its EM is the initial Gaussian mixture, which is
scikit-learn's own :class:`~sklearn.mixture.GaussianMixture` (a
``BaseMixture``); re-implementing it on this skeleton would change SEDS fits.
Restarts stay outside a run, in :func:`best_of_restarts`.
"""

import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.parallel import Parallel, delayed

__all__ = ["ConvergenceMonitor", "EMResult", "EMRun", "best_of_restarts", "call_all",
           "in_parallel", "kmeans_labels", "warn_about_run"]


class ConvergenceMonitor:
    """The lower bound of one EM run, E-step by E-step.

    Parameters
    ----------
    tol : float
        The run has converged when the bound changes by less than ``tol``; a
        fall by more than ``tol`` after an M-step that climbs the bound (see
        :meth:`EMRun.climbs`) is a decrease (such a step should never lower it).
    verbose : int, default=0
        ``> 1`` prints every bound reported.

    Attributes
    ----------
    history : list of float
        Every bound reported, in order (the last one at the final parameters).
    n_iter : int
        Iterations (E-steps followed by an M-step, or the converged one).
    largest_decrease : float
        The largest fall of the bound from one E-step to the next across an
        M-step that climbs it (0: none).
    """

    def __init__(self, tol, verbose=0):
        self.tol = tol
        self.verbose = verbose
        self.history = []
        self.n_iter = 0
        self.largest_decrease = 0.0

    def report(self, lower_bound, *, iteration=True, climbs=True):
        """Record the bound of an E-step (``iteration=False``: the final one);
        ``climbs``: whether the M-step before it is one that cannot lower the bound
        (where it is not, a fall is not a decrease)."""
        if iteration:
            self.n_iter += 1
            if self.verbose > 1:
                print(f"  iteration {self.n_iter}: {lower_bound:.5f}")
        if self.history and climbs:
            self.largest_decrease = max(self.largest_decrease, self.history[-1] - lower_bound)
        self.history.append(lower_bound)

    @property
    def converged(self):
        """The last two bounds differ by less than ``tol``."""
        return len(self.history) > 1 and abs(self.history[-1] - self.history[-2]) < self.tol

    @property
    def decreased(self):
        """The bound fell by more than ``tol`` somewhere in the run."""
        return self.largest_decrease > self.tol

    @property
    def lower_bound(self):
        return self.history[-1] if self.history else -np.inf


@dataclass
class EMResult:
    """One EM run: its parameters and how it ended."""

    params: Any
    monitor: ConvergenceMonitor  # the run's lower bounds
    diagnostics: Any = None  # SolverDiagnostics of the run's constrained M-steps

    @property
    def lower_bound(self):
        """Mean per-sample log-likelihood at ``params``."""
        return self.monitor.lower_bound

    @property
    def n_iter(self):
        return self.monitor.n_iter

    @property
    def converged(self):
        return self.monitor.converged


class EMRun(ABC):
    """One EM run: the loop as a template method, the steps as hooks.

    A subclass initializes the run in its constructor (built, it is ready for
    its first E-step) and implements the hooks:

    * :meth:`expectation` ``() -> (lower_bound, statistics)`` at the current
      parameters;
    * :meth:`maximization` ``(statistics) -> None``: updates the parameters
      the run holds;
    * :meth:`result_params`: the parameters the run publishes;
    * :meth:`diagnostics` (optional): the solver diagnostics of its M-steps;
    * :meth:`climbs` (optional): whether its last M-step cannot lower the bound.

    :meth:`fit` runs them; restarts are :func:`best_of_restarts`'s.
    """

    @abstractmethod
    def expectation(self):
        """``(lower_bound, statistics)`` at the current parameters."""

    @abstractmethod
    def maximization(self, statistics):
        """Update the parameters from an E-step's ``statistics``."""

    @abstractmethod
    def result_params(self):
        """The parameters an :class:`EMResult` of the run holds."""

    def diagnostics(self):
        """The solver diagnostics of the run's M-steps (None: none kept)."""
        return None

    def climbs(self):
        """Whether the last M-step is one that cannot lower the bound (a fall across
        it is a decrease, warned about); True unless a subclass says otherwise."""
        return True

    def fit(self, max_iter, tol, verbose=0):
        """Alternate E- and M-steps until the lower bound settles.

        Every iteration is an E-step, its bound reported to a
        :class:`ConvergenceMonitor`, the convergence check, then (not
        converged) an M-step. After ``max_iter`` iterations without
        convergence one more E-step computes the bound at the final
        parameters (reported with ``iteration=False``).

        Parameters
        ----------
        max_iter : int
        tol : float
            Convergence threshold on the change of the lower bound.
        verbose : int, default=0
            ``> 1`` prints the lower bound of every iteration.

        Returns
        -------
        EMResult
            :meth:`result_params`, the monitor (its last bound at those
            parameters) and :meth:`diagnostics`.
        """
        monitor = ConvergenceMonitor(tol, verbose)
        climbs = True
        for _ in range(max_iter):
            lower_bound, statistics = self.expectation()
            monitor.report(lower_bound, climbs=climbs)
            if monitor.converged:
                break
            self.maximization(statistics)
            climbs = self.climbs()
        else:
            monitor.report(self.expectation()[0], iteration=False, climbs=climbs)
        return EMResult(self.result_params(), monitor, self.diagnostics())


def best_of_restarts(run, restarts, *, name, n_jobs=None, verbose=0, warn=True):
    """The best lower bound among ``run(*args)`` for every ``args`` of ``restarts``.

    Ties go to the first run. A run that raises ``ValueError`` (a degenerate start,
    such as a component whose covariance turns singular) is dropped where another
    succeeds, with a warning when ``warn``; where every run raises, the first
    error is raised. Each run returns an :class:`EMResult`; with
    ``warn``, :func:`warn_about_run` warns about the best one (a caller that
    compares several such runs and keeps one passes False and warns about the
    one it keeps). With
    ``n_jobs`` None or 1, or a single run, the runs are called in this
    thread, in order, whatever joblib backend is active: inside a search that
    joblib already runs in parallel (on dask, say) the restarts would
    otherwise become nested tasks (on a separately started dask cluster
    every worker can then wait for its nested tasks: a deadlock),
    and scikit-learn's ``Parallel`` swaps the process-wide warnings filters
    around each task (see :mod:`~lpv_estimators._core.threads`).
    """
    attempts = call_all(_Attempt(run), restarts, n_jobs)
    results = [r for r in attempts if not isinstance(r, ValueError)]
    if not results:
        raise attempts[0]
    if warn and len(results) < len(attempts):
        failed = next(r for r in attempts if isinstance(r, ValueError))
        warnings.warn(
            f"{len(attempts) - len(results)} of {len(attempts)} {name} runs failed ({failed}); "
            "the best of the others is kept.", UserWarning)
    best = results[int(np.argmax([r.lower_bound for r in results]))]
    if warn:
        warn_about_run(best, name)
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


class _Attempt:
    """``run(*args)``, or the ``ValueError`` it raised: a restart from a degenerate start
    (e.g. a component whose covariance is singular) is dropped if another one succeeds.
    A class, not a closure, so that joblib's process backends can pickle it."""

    def __init__(self, run):
        self.run = run

    def __call__(self, *args):
        try:
            return self.run(*args)
        except ValueError as exc:
            return exc


def call_all(function, arguments, n_jobs=None):
    """``[function(*args) for args in arguments]``, through joblib where ``n_jobs`` asks.

    With ``n_jobs`` None or 1, or a single call, the calls run in this
    thread, in order, whatever joblib backend is active (see
    :func:`best_of_restarts` for why); otherwise through scikit-learn's
    ``Parallel``, the results in the order of ``arguments``.
    """
    arguments = list(arguments)
    if not in_parallel(n_jobs, len(arguments)):
        return [function(*args) for args in arguments]
    return Parallel(n_jobs=n_jobs)(delayed(function)(*args) for args in arguments)


def in_parallel(n_jobs, n_calls):
    """Whether :func:`call_all` runs ``n_calls`` calls through joblib for ``n_jobs``."""
    return n_jobs not in (None, 1) and n_calls > 1


def warn_about_run(best, name):
    """A :class:`~sklearn.exceptions.ConvergenceWarning` where the run ``best`` (an
    :class:`EMResult`) did not converge, or its lower bound decreased by more than
    ``tol``."""
    if not best.converged:
        warnings.warn(
            f"Best {name} run did not converge; try a larger max_iter, a larger tol or "
            "other initializations.", ConvergenceWarning,
        )
    if best.monitor.decreased:
        warnings.warn(
            f"The lower bound of the best {name} run decreased by up to "
            f"{best.monitor.largest_decrease:.3g} (> tol = {best.monitor.tol:g}) between "
            "iterations: its constrained M-steps did not increase the likelihood there "
            "(the run's bounds are in lower_bounds_).", ConvergenceWarning,
        )


def kmeans_labels(X, k, rng):
    """k-means labels of the rows of ``X`` (one start, seeded from ``rng``): an initialization.

    One thread (the problems are tiny: threads only add overhead) and under
    the package's scikit-learn lock.
    """
    from sklearn.cluster import KMeans

    from .threads import one_thread, sklearn_lock

    km = KMeans(k, n_init=1, random_state=rng.randint(2**31 - 1))
    with one_thread(), sklearn_lock():
        return km.fit(X).labels_
