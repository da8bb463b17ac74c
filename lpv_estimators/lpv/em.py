"""LPV-EM (paper section 2.3) on standardized data: its parameters, settings and run.

:class:`LPVParams` are a Gaussian-mixture LPV system, :class:`EMSettings`
the constants of a run, :func:`initial_params` where a run starts, and
:class:`LPVRun` one run on the EM skeleton of :mod:`lpv_estimators._core.em`
(:func:`fit_lpv_em` builds and fits one, a restart of
:func:`~lpv_estimators._core.em.best_of_restarts`). The steps are their own
modules: the joint density and E-step
(:mod:`~lpv_estimators.lpv.joint_density`), the M-step
(:mod:`~lpv_estimators.lpv.mstep`, its blocks
:mod:`~lpv_estimators.lpv.mstep_blocks`, the Lyapunov matrix's
:mod:`~lpv_estimators.lpv.lyapunov_step`) and the starting attractor
(:mod:`~lpv_estimators.lpv.sink`). Notation: ``state`` is xi, ``velocity``
is xi_dot, ``alpha`` the scheduling parameters (the state itself for a
quasi-LPV model), ``resp`` the responsibilities ``P(C_i = c)`` of eq. 9. In
a fit, every sum over samples (the E-step's log-densities, the M-step's
moments) is a matrix product with the samples' quadratic features
(:class:`~lpv_estimators.lpv.features.QuadraticFeatures`).
"""

from dataclasses import dataclass

import numpy as np

from .._core.em import EMRun
from .features import QuadraticFeatures
from .joint_density import e_step
from .lyapunov_step import lyapunov_subset
from .mstep import m_step
from ..policy.lyapunov import LyapunovConstraint
from .sink import initial_attractor

__all__ = ["ATTRACTOR_ESTIMATORS", "ATTRACTOR_INITS", "EMSettings", "LPVParams", "LPVRun",
           "LYAPUNOV_FORMS", "fit_lpv_em", "initial_params"]

ATTRACTOR_ESTIMATORS = ("inverse-hetero", "inverse", "inverse-weighted", "likelihood")
ATTRACTOR_INITS = ("sink", "mean")
LYAPUNOV_FORMS = ("learned", "likelihood", "identity")


@dataclass
class LPVParams:
    """Parameters of a Gaussian-mixture LPV system (paper eq. 3-4)."""

    weights: np.ndarray  # (C,)         pi_c
    means: np.ndarray  # (C, m)         mu_{c, alpha}
    covariances: np.ndarray  # (C, m, m) Sigma_{c, alpha}
    attractor: np.ndarray  # (n,)        xi*
    A: np.ndarray  # (C, n, n)           forward dynamics matrices
    noise_covariances: np.ndarray  # (C, n, n) Sigma_{c, eps} of the velocity
    inverse_covariances: np.ndarray  # (C, n, n) residual covariances of eq. 5
    lyapunov_matrix: np.ndarray | None = None  # (n, n) P of V = d^T P d; None: identity

    @classmethod
    def from_policy(cls, policy):
        """The parameters of a fitted (latent) mixture policy of LPV-EM, in its units."""
        return cls(policy.weights, policy.means, policy.covariances, policy.attractor, policy.A,
                   policy.optional["noise_covariances"], policy.optional["inverse_covariances"],
                   policy.lyapunov_matrix)

    @property
    def constraint(self):
        """The stability LMI these parameters satisfy."""
        if self.lyapunov_matrix is None:
            return LyapunovConstraint(self.A.shape[1])
        return LyapunovConstraint(self.lyapunov_matrix)


@dataclass
class EMSettings:
    """Constants of one LPV-EM run (standardized units)."""

    eps: float
    eps_inv: float
    reg_covar: float
    solver: str
    attractor_estimator: str = "inverse-hetero"
    fixed_attractor: np.ndarray | None = None
    attractor_init: str = "sink"
    speed_offset: float = 0.1  # delta_v of the "inverse-hetero" noise scale
    dist_offset: float = 0.01  # delta_d of the "inverse-hetero" noise scale
    # once an inverse step moves the attractor less than this, it is kept
    # (the inverse QP is skipped; the other blocks of the M-step continue)
    attractor_tol: float = 1e-3
    # "learned": the P-step (descent of the demonstrations) runs before the inverse
    # step; "likelihood": its first P refined for the fit at every forward step;
    # "identity": P = I
    lyapunov: str = "identity"
    demo_ends: np.ndarray | None = None  # last sample of each demonstration, if known
    lyapunov_ridge: float = 1e-4  # pull of P towards I, per sample (P-step)
    lyapunov_margin: float = 0.02  # relative decay rate the P-step asks of V
    # the likelihood refinement of P settles once a step gains less than this much mean
    # per-sample log-likelihood, or once the constraints cost less than this fraction
    # of the velocities' variance over the unconstrained optimum (an R^2 gap)
    lyapunov_tol: float = 1e-4
    lyapunov_cost_tol: float = 1e-3
    # weight of the forward systems' prior (pseudo-samples per sample, centred on a decay
    # at the data's time scale: mstep_blocks.prior_moments); 0: the paper's M-step
    dynamics_prior: float = 0.0


def initial_params(state, resp, settings, velocity=None):
    """Starting point: the initial attractor, identity noise.

    Without ``velocity`` the ``"sink"`` initialization falls back to the mean.
    """
    n_comp = resp.shape[1]
    n = state.shape[1]
    attractor = initial_attractor(state, velocity, settings)
    eye = np.broadcast_to(np.eye(n), (n_comp, n, n)).copy()
    return LPVParams(
        weights=np.full(n_comp, 1.0 / n_comp), means=None, covariances=None,
        attractor=np.asarray(attractor, dtype=float), A=eye.copy(),
        noise_covariances=eye.copy(), inverse_covariances=eye.copy(),
    )


class LPVRun(EMRun):
    """One LPV-EM run: the :class:`~lpv_estimators._core.em.EMRun` of a mixture LPV system.

    Built with the first M-step (from initial responsibilities ``resp``);
    then :meth:`expectation` and :meth:`maximization` are the skeleton's two
    steps. ``params`` (:class:`LPVParams`) and ``memory``
    (:class:`~lpv_estimators.lpv.mstep.MStepMemory`) are the run's current
    parameters and what the next M-step starts from; ``features`` and
    ``lyapunov_rows`` depend on the samples only and serve every step.
    """

    def __init__(self, alpha, state, velocity, resp, settings):
        self.samples = (alpha, state, velocity)
        self.settings = settings
        self.features = QuadraticFeatures(alpha, state, velocity)
        self.lyapunov_rows = lyapunov_subset(state)
        initial = initial_params(state, resp, settings, velocity=velocity)
        self.params, self.memory = self._m_step(resp, initial, None, first=True)

    def _m_step(self, resp, params, memory, first=False):
        return m_step(*self.samples, resp, params, self.settings, memory, first=first,
                      features=self.features, lyapunov_rows=self.lyapunov_rows)

    def expectation(self):
        """``(lower bound, responsibilities)`` at the current parameters."""
        resp, lower_bound = e_step(*self.samples, self.params, self.features)
        return lower_bound, resp

    def maximization(self, resp):
        """Update the parameters from the responsibilities ``resp``."""
        self.params, self.memory = self._m_step(resp, self.params, self.memory)

    def result_params(self):
        """The current :class:`LPVParams`."""
        return self.params

    def diagnostics(self):
        """The solver diagnostics of the run's M-steps."""
        return self.memory.diagnostics

    def climbs(self):
        """Whether the last M-step is a step on the likelihood: it kept the attractor (the
        inverse problem that moves it, eq. 12, and with ``lyapunov="learned"`` the descent
        ``P`` at it, are not) and fitted the systems without a prior (a MAP step, whose
        pseudo-samples follow the responsibilities, is not either). Across other steps the
        bound may fall without a solver at fault."""
        return not self.memory.attractor_moved and self.settings.dynamics_prior == 0


def fit_lpv_em(alpha, state, velocity, resp, settings, max_iter, tol):
    """Run LPV-EM from initial responsibilities (:meth:`LPVRun.fit`).

    Returns
    -------
    EMResult
        ``params`` (LPVParams) and the mean per-sample log-likelihood at them.
    """
    return LPVRun(alpha, state, velocity, resp, settings).fit(max_iter, tol)
