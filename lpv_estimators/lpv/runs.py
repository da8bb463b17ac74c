"""The LPV-EM runs of a :class:`~lpv_estimators.StableLPVRegressor` fit.

A fit works on one :class:`FitData` (the checked data in dimensionless
units and LPV-EM's settings) and runs LPV-EM through one :class:`LPVEMRuns`:
the estimator's restarts (k-means or random initializations, or a warm
start from the previous model), the best of them kept
(:func:`~lpv_estimators._core.em.best_of_restarts`), under any warp a
candidate of ``warp`` asks for. ``warp="auto"``'s search
(:mod:`~lpv_estimators.lpv.warp_select`) compares several such runs; it asks
this object for each of them, so the estimator's hyperparameters reach the
search in one place.
"""

import copy
import warnings
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import logsumexp
from sklearn.utils import check_random_state

from .._core.em import best_of_restarts, call_all, in_parallel, kmeans_labels
from .._core.units import Standardizer
from .em import EMSettings, LPVParams, fit_lpv_em
from .joint_density import log_joint

__all__ = ["FitData", "FromParams", "LPVEMRuns", "posterior"]


@dataclass(frozen=True, eq=False)
class FitData:
    """What a fit of :class:`~lpv_estimators.StableLPVRegressor` works on, dimensionless."""

    n_features: int        # columns of X
    y_1d: bool             # fitted on a 1-D target
    scaler: Standardizer   # the units: data <-> dimensionless
    z: np.ndarray          # states
    u: np.ndarray          # velocities
    a: np.ndarray          # scheduling parameters (``z`` itself when quasi-LPV)
    settings: EMSettings
    bounds: list           # ``(start, stop)`` rows of every demonstration of 2+ samples

    @property
    def quasi(self):
        """The scheduling parameters are the state (quasi-LPV)."""
        return self.scaler.quasi


def posterior(alpha, state, velocity, params):
    """The responsibilities of LPV parameters ``params`` for the samples (dimensionless)."""
    log_p = log_joint(alpha, state, velocity, params)
    return np.exp(log_p - logsumexp(log_p, axis=1, keepdims=True))


class FromParams:
    """One restart from the responsibilities of ``params``: ``(a, z, u) -> [resp]``.

    The initialization of a run refitted from a system it already has (its
    own local optimum under a new warp, in a few iterations).
    """

    def __init__(self, params):
        self.params = params

    def __call__(self, alpha, state, velocity):
        return [posterior(alpha, state, velocity, self.params)]


class LPVEMRuns:
    """How an estimator runs LPV-EM: its restarts and their EM settings.

    Parameters
    ----------
    estimator : StableLPVRegressor
        Its ``n_components``, ``init_params``, ``n_init``, ``random_state``,
        ``max_iter``, ``tol``, ``n_jobs``, ``verbose`` and ``warm_start``
        are read once, here, and whether its fit issues ConvergenceWarnings
        (``warns``: False for a pose policy's intermediate fit).
    data : FitData
    previous : MixturePolicy, WarpedPolicy or None
        The previous fit's policy, for ``warm_start``.

    The restarts (:meth:`restarts`) are the same for every candidate warp
    (the same seeds for an int ``random_state``): each warp's EM is the plain
    EM on its latent data. With ``warm_start`` and a previous model of the
    same sizes, there is one restart, from the previous model's
    responsibilities.
    """

    def __init__(self, estimator, data, previous):
        e = estimator
        self.n_components, self.init_params, self.n_init = e.n_components, e.init_params, e.n_init
        self.random_state, self.max_iter, self.tol = e.random_state, e.max_iter, e.tol
        self.n_jobs, self.verbose = e.n_jobs, e.verbose
        self.warns = e._warn_convergence  # False: an intermediate fit, reported elsewhere
        warm = e.warm_start and previous is not None
        if warm and (previous.n_components != e.n_components
                     or previous.n_state != data.z.shape[1]
                     or previous.means.shape[1] != data.a.shape[1]):
            warnings.warn(
                "warm_start=True but n_components or the data's dimensions changed since "
                "the last fit: fitting from a new initialization.", UserWarning)
            warm = False
        self.scaler = data.scaler
        self.previous = previous if warm else None

    def initial_responsibilities(self, alpha, rng):
        """One restart's responsibilities: k-means labels or random, per ``init_params``."""
        n, C = alpha.shape[0], self.n_components
        if self.init_params == "kmeans":
            labels = kmeans_labels(alpha, C, rng)
            resp = np.zeros((n, C))
            resp[np.arange(n), labels] = 1.0
        else:
            resp = rng.uniform(size=(n, C))
            resp /= resp.sum(axis=1, keepdims=True)
        return resp

    def restarts(self, alpha, state, velocity):
        """The initial responsibilities of every restart (dimensionless data)."""
        if self.previous is not None:
            latent = getattr(self.previous, "latent", self.previous)
            params = self.scaler.from_data_units(LPVParams.from_policy(latent))
            return [posterior(alpha, state, velocity, params)]
        rng = check_random_state(self.random_state)
        return [self.initial_responsibilities(alpha, rng) for _ in range(self.n_init)]

    def one_start(self, alpha, state, velocity):
        """A single restart from a fresh ``random_state`` (the held-out folds' fits)."""
        return [self.initial_responsibilities(alpha, check_random_state(self.random_state))]

    def serial(self):
        """These runs with their restarts one after the other (``n_jobs=None``): what a
        task that already runs in parallel with others calls, so that the
        parallelism stays at one level."""
        inner = copy.copy(self)
        inner.n_jobs = None
        return inner

    def call_all(self, function, arguments):
        """``[function(*args) for args in arguments]``, in parallel through joblib where
        ``n_jobs`` asks (:func:`~lpv_estimators._core.em.call_all`); a ``function``
        that runs LPV-EM should run it through :meth:`serial` runs."""
        return call_all(function, arguments, self.n_jobs)

    def run_all(self, calls):
        """``[self.run(*args) for args in calls]``: in parallel where ``n_jobs`` asks and
        there are several, each with its restarts one after the other; else as
        :meth:`run`, in order. For an int ``random_state`` the results do not
        depend on ``n_jobs`` (every run seeds its own restarts)."""
        if not in_parallel(self.n_jobs, len(calls)):
            return [self.run(*args) for args in calls]
        return self.call_all(self.serial().run, calls)

    def run(self, z, u, a, warp, settings, initial=None, warn=True):
        """LPV-EM on the data, warped by ``warp`` (None: as they are); ``(best, warp)``.

        ``initial(a, z, u)`` gives the restarts' initial responsibilities
        (None: :meth:`restarts`); ``warn``:
        :func:`~lpv_estimators._core.em.warn_about_run`'s ConvergenceWarnings
        about the best run.
        """
        if warp is not None:
            quasi = a is z
            z, u = warp.push_forward(z, u)
            a = z if quasi else a
            if settings.fixed_attractor is not None:
                settings = replace(settings, fixed_attractor=warp.transform(
                    settings.fixed_attractor[None])[0])
        inits = (initial or self.restarts)(a, z, u)
        best = best_of_restarts(
            fit_lpv_em, [(a, z, u, resp, settings, self.max_iter, self.tol) for resp in inits],
            name="LPV-EM", n_jobs=self.n_jobs, verbose=self.verbose, warn=warn and self.warns,
        )
        return best, warp
