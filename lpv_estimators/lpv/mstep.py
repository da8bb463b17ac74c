"""One full LPV-EM M-step: the order of its blocks and what it carries to the next.

:func:`m_step` runs the blocks of :mod:`~lpv_estimators.lpv.mstep_blocks`
and of :mod:`~lpv_estimators.lpv.lyapunov_step` in turn on the samples'
moments (:class:`~lpv_estimators.lpv.features.QuadraticFeatures`): the
Gaussians of the scheduling parameters, the Lyapunov matrix's descent step,
the attractor with the inverse dynamics (:func:`_inverse_step`), the
likelihood refinement of ``P`` and the forward dynamics with their noise
(:func:`_forward_step`). :class:`MStepMemory` is what one M-step of a run
hands to the next (warm starts, the attractor's last shift, the solver
diagnostics). LPV-EM (:class:`~lpv_estimators.lpv.em.LPVRun`) and
Baum-Welch (per subtask, with the HMM's responsibilities) both call it.
"""

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from .features import QuadraticFeatures
from .lyapunov_step import (
    LyapunovSearch, forward_objective, lyapunov_gradient, m_step_lyapunov, refine_lyapunov,
)
from .mstep_blocks import (
    centred_moments, free_systems, gaussians_from_moments, m_step_attractor, m_step_forward,
    m_step_inverse, prior_moments, residual_covariances,
)
from ..policy.lyapunov import LyapunovConstraint
from .._core.lsq_results import SolverDiagnostics
from .._core.units import STATIONARY_SPEED

__all__ = ["MStepMemory", "m_step"]

_RESET_SHIFT = 10.0  # an attractor step this many attractor_tol re-opens a settled P search


@dataclass
class MStepMemory:
    """What an M-step of one EM run hands to the next.

    The cutting planes of each constrained least squares (per component,
    their warm start: :func:`~lpv_estimators._core.stable_qp.solve_stable_lsq`),
    how far the last inverse step moved the attractor (once below
    ``EMSettings.attractor_tol`` the attractor and ``P`` are kept), whether the
    last M-step ran it, and the run's solver diagnostics.
    """

    diagnostics: SolverDiagnostics
    forward_cuts: list | None = None
    inverse_cuts: list | None = None
    lyapunov_cuts: list | None = None
    attractor_shift: float = np.inf
    lyapunov_search: LyapunovSearch | None = None
    # the last M-step moved the attractor by the inverse problem (eq. 12), which is not a
    # step on the likelihood: the bound may fall across it
    attractor_moved: bool = False


class _StepInputs(NamedTuple):
    """What every block of one M-step reads."""

    state: np.ndarray
    velocity: np.ndarray
    resp: np.ndarray
    features: QuadraticFeatures
    M: np.ndarray  # the moments features.moments(resp)
    params: object  # the LPVParams the step starts from
    settings: object  # the run's EMSettings
    memory: MStepMemory
    first: bool  # the run's first M-step (from initial responsibilities)


class _Forward(NamedTuple):
    """The forward block's result: the dynamics, the final ``P``, the noise."""

    A: np.ndarray
    lyapunov_matrix: np.ndarray | None
    noise_covariances: np.ndarray


def m_step(alpha, state, velocity, resp, params, settings, memory=None, first=False,
           attractor_penalty=None, features=None, lyapunov_rows=None):
    """One full M-step; returns new parameters and the updated :class:`MStepMemory`.

    ``memory``: the previous M-step's of the same run (None: a new one).
    ``attractor_penalty`` ``(H, g)`` adds ``xi*^T H xi* / 2 + g^T xi*`` to the
    attractor step (see :func:`~lpv_estimators.lpv.mstep_blocks.m_step_inverse`).
    ``features``: the samples'
    :class:`~lpv_estimators.lpv.features.QuadraticFeatures` (built when not
    given), from which every sum over samples is one matrix product;
    ``lyapunov_rows``: their :func:`~lpv_estimators.lpv.lyapunov_step.lyapunov_subset`
    (found when not given).
    Both depend on the samples only, so a fit passes them to every M-step.

    Order: Gaussians; the Lyapunov matrix (``lyapunov="learned"``, at the
    current attractor: the descent of the demonstrations; ``"likelihood"``:
    that ``P`` at the first M-step only); the attractor with the inverse
    dynamics under that ``P``; with ``"likelihood"``, one step on ``P`` for
    the forward fit at the new attractor (whose forward M-step it solves);
    the forward dynamics under the final ``P``; the noise covariances.
    """
    features = features if features is not None else QuadraticFeatures(alpha, state, velocity)
    M = features.moments(resp)
    weights, means, covariances = gaussians_from_moments(M, features.alpha, settings.reg_covar)
    memory = memory if memory is not None else MStepMemory(SolverDiagnostics(settings.solver))
    step = _StepInputs(state, velocity, resp, features, M, params, settings, memory, first)
    settled = memory.attractor_shift < settings.attractor_tol
    lyapunov_matrix = _descent_lyapunov(step, settled, lyapunov_rows)
    constraint = replace(params, lyapunov_matrix=lyapunov_matrix).constraint
    attractor, inverse_cov = params.attractor, params.inverse_covariances
    mode, moving = settings.attractor_estimator, settings.fixed_attractor is None
    memory.attractor_moved = moving and (first or mode != "likelihood") and not settled
    if memory.attractor_moved:
        attractor, inverse_cov = _inverse_step(step, constraint, attractor_penalty)
    noise_prec = np.linalg.inv(params.noise_covariances)
    if moving and mode == "likelihood" and not first:
        attractor = m_step_attractor(state, velocity, resp, params.A, noise_prec)
    forward = _forward_step(step, attractor, noise_prec, lyapunov_matrix, constraint)
    new = replace(params, weights=weights, means=means, covariances=covariances,
                  attractor=attractor, A=forward.A, noise_covariances=forward.noise_covariances,
                  inverse_covariances=inverse_cov, lyapunov_matrix=forward.lyapunov_matrix)
    return new, memory


def _descent_lyapunov(step, settled, lyapunov_rows):
    """``P`` from the descent of the demonstrations at the current attractor, where due.

    With ``lyapunov="learned"`` at every M-step while the attractor moves
    (the descent ``P`` depends on the data and the attractor only); with
    ``"likelihood"`` at the first M-step (the refinement starts from it).
    Otherwise the previous ``P``.
    """
    settings, memory, first = step.settings, step.memory, step.first
    lyapunov_matrix = step.params.lyapunov_matrix
    if settings.lyapunov == "learned" or (settings.lyapunov == "likelihood" and first):
        if first or not settled:
            lyapunov_matrix, memory.lyapunov_cuts = m_step_lyapunov(
                step.state, step.velocity, step.params.attractor, settings.lyapunov_ridge,
                settings.solver, lyapunov_matrix, memory.lyapunov_cuts,
                margin=settings.lyapunov_margin, diagnostics=memory.diagnostics,
                subset=lyapunov_rows)
    return lyapunov_matrix


def _inverse_step(step, constraint, attractor_penalty):
    """The attractor with the inverse dynamics under ``constraint``, and their residuals'
    covariances; records in the memory how far the attractor moved."""
    settings, memory, params = step.settings, step.memory, step.params
    x, v = step.features.state, step.features.velocity
    if settings.attractor_estimator == "inverse":
        W = (step.resp.sum(axis=0) / step.resp.shape[0])[:, None, None] \
            * np.eye(step.state.shape[1])
    else:
        W = np.linalg.inv(params.inverse_covariances)
    resp_inv = _inverse_responsibilities(step)
    M_inv = step.features.moments(resp_inv)
    attractor, B, memory.inverse_cuts = m_step_inverse(
        step.state, step.velocity, resp_inv, W, settings.eps_inv, settings.solver,
        memory.inverse_cuts, constraint=constraint, diagnostics=memory.diagnostics,
        attractor_penalty=attractor_penalty,
        moments=(M_inv[:, 0, 0], M_inv[:, 0, v], M_inv[:, 0, x], M_inv[:, v, v],
                 M_inv[:, x, v]),
    )
    if not step.first:
        memory.attractor_shift = float(np.linalg.norm(attractor - params.attractor))
    # maximum-likelihood Sigma_c under the (scaled) residual model
    zero = np.zeros_like(attractor)
    inverse_cov = residual_covariances(
        centred_moments(M_inv, x, x, attractor, attractor),
        centred_moments(M_inv, x, v, attractor, zero),
        M_inv[:, v, v], B, step.M[:, 0, 0], settings.reg_covar)
    return attractor, inverse_cov


def _inverse_responsibilities(step):
    """The responsibilities the inverse step weighs the samples by.

    With ``"inverse-hetero"`` divided by :func:`_inverse_noise_scale`; zero
    for a sample at rest, which says only "this is an equilibrium": away
    from the attractor (a pause, or an HMM subtask's boundary sample that
    belongs to the previous subtask) it would drag the attractor to itself.
    """
    settings, velocity = step.settings, step.velocity
    resp_inv = step.resp
    if settings.attractor_estimator == "inverse-hetero":
        resp_inv = step.resp / _inverse_noise_scale(
            step.state, velocity, step.params.attractor, settings,
            use_distance=not step.first or settings.attractor_init == "sink",
        )[:, None]
    resting = np.sum(velocity ** 2, axis=1) <= STATIONARY_SPEED ** 2
    if np.any(resting):
        resp_inv = np.where(resting[:, None], 0.0, resp_inv)
    return resp_inv


def _inverse_noise_scale(state, velocity, attractor, settings, use_distance):
    """Per-sample variance factor ``s_i^2`` of the inverse residuals.

    ``Cov(e_i | c) = s_i^2 Sigma_c`` with ``s_i^2 = (|xi_dot_i|^2 + delta_v)
    (|xi_i - xi*_old|^2 + delta_d)``: a linear inverse model is trusted most
    for slow samples near the current attractor estimate. The factor is frozen
    at the previous attractor (iteratively reweighted least squares), so the
    M-step stays the convex problem of eq. 12.
    """
    scale = np.sum(velocity ** 2, axis=1) + settings.speed_offset
    if use_distance:
        scale = scale * (np.sum((state - attractor) ** 2, axis=1) + settings.dist_offset)
    return scale


def _forward_step(step, attractor, noise_prec, lyapunov_matrix, constraint):
    """The forward dynamics at ``attractor`` under the final ``P``, and their noise.

    With ``lyapunov="likelihood"``, while its search is open
    (:func:`_lyapunov_search_open`), one refinement step on ``P`` first
    (:class:`_LyapunovRefinement`): it solves this very forward M-step (same
    moments, ``P`` and noise) under the new ``P``, whose solution is kept.
    """
    settings, memory, M = step.settings, step.memory, step.M
    x, v = step.features.state, step.features.velocity
    sdd = centred_moments(M, x, x, attractor, attractor)
    svd = centred_moments(M, v, x, np.zeros_like(attractor), attractor)
    # the systems' MAP estimate: the data's moments with the prior's pseudo-samples;
    # the noise below is the residuals' of the data alone
    sdd_map, svd_map, svv_map = prior_moments(sdd, svd, M[:, v, v], M[:, 0, 0],
                                              settings.dynamics_prior)
    if settings.lyapunov == "likelihood" and _lyapunov_search_open(settings, memory):
        refinement = _LyapunovRefinement((sdd_map, svd_map, svv_map), M, v, noise_prec,
                                         step.params, settings, memory)
        lyapunov_matrix, (A, memory.forward_cuts) = refinement.refine(lyapunov_matrix)
    else:
        A, memory.forward_cuts = m_step_forward(
            None, None, None, None, noise_prec, settings.eps,
            settings.solver, memory.forward_cuts, constraint=constraint,
            diagnostics=memory.diagnostics, moments=(sdd_map, svd_map),
            previous=step.params.A,
        )
    noise = residual_covariances(M[:, v, v], svd, sdd, A, M[:, 0, 0], settings.reg_covar)
    return _Forward(A, lyapunov_matrix, noise)


def _lyapunov_search_open(settings, memory):
    """The likelihood refinement of ``P`` runs at this M-step (the run's search is
    not settled); an attractor step of ``_RESET_SHIFT`` ``attractor_tol`` re-opens it."""
    search = memory.lyapunov_search
    if search is None:
        search = memory.lyapunov_search = LyapunovSearch()
    if settings.fixed_attractor is None and (
            memory.attractor_shift > _RESET_SHIFT * settings.attractor_tol):
        search.settled = False  # the objective has moved with the attractor
    return not search.settled


class _LyapunovRefinement:
    """The likelihood refinement of ``P``
    (:func:`~lpv_estimators.lpv.lyapunov_step.refine_lyapunov`).

    One line-searched step from ``P`` on the constrained forward M-step's
    fit at the current attractor (``moments``: ``(S_dd, S_vd, S_vv)``;
    ``noise_prec``: the noise precisions that M-step weighs by; ``M``: the
    samples' moments, ``v`` their velocity columns). :meth:`evaluate`,
    :meth:`gradient` and :meth:`done` are the search's callbacks.
    """

    def __init__(self, moments, M, v, noise_prec, params, settings, memory):
        self.moments, self.noise_prec, self.previous = moments, noise_prec, params.A
        self.settings, self.memory = settings, memory
        self.n_samples = M[:, 0, 0].sum()
        # what the constraints cost in the data's own terms: the unwhitened residual over
        # the unconstrained optimum's, against the velocities' variance
        self.eye = np.broadcast_to(np.eye(noise_prec.shape[1]), noise_prec.shape)
        self.free = forward_objective(free_systems(*moments[:2]), moments, self.eye)
        mean_v = M[:, 0, v].sum(axis=0) / self.n_samples
        self.spread = np.trace(M[:, v, v].sum(axis=0)) - self.n_samples * mean_v @ mean_v

    def evaluate(self, P):
        """``(J*(P), (A, cuts))``: the forward M-step under ``P`` and its objective."""
        memory, settings = self.memory, self.settings
        cuts = None if memory.forward_cuts is None else list(memory.forward_cuts)
        A, cuts = m_step_forward(
            None, None, None, None, self.noise_prec, settings.eps, settings.solver, cuts,
            constraint=LyapunovConstraint(P), diagnostics=memory.diagnostics,
            moments=self.moments[:2], previous=self.previous)
        return forward_objective(A, self.moments, self.noise_prec), (A, cuts)

    def gradient(self, P, solution):
        return lyapunov_gradient(solution[0], P, self.moments, self.noise_prec,
                                 self.settings.eps)

    def done(self, value, solution):
        """The constraints cost less than ``lyapunov_cost_tol`` of the spread."""
        return forward_objective(solution[0], self.moments, self.eye) - self.free <= (
            self.settings.lyapunov_cost_tol * self.spread)

    def refine(self, P):
        """The new ``P`` and ``(A, cuts)``, the forward M-step solved under it."""
        search, diagnostics = self.memory.lyapunov_search, self.memory.diagnostics
        steps, refused = search.n_steps, search.n_refused
        P, _, solution = refine_lyapunov(
            P, *self.evaluate(P), self.evaluate, self.gradient, search,
            tol=2.0 * self.n_samples * self.settings.lyapunov_tol, done=self.done)
        diagnostics.n_lyapunov_steps += search.n_steps - steps
        diagnostics.n_lyapunov_refused += search.n_refused - refused
        return P, solution
