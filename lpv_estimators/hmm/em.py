"""Baum-Welch for HMM-LPV (standardized units): its settings, E-step and run.

Emission log-likelihoods per subtask (reusing the LPV-EM joint density), the
E-step with the termination variable over :mod:`lpv_estimators.hmm.passes`,
the first model of a run on its initial segmentation (:func:`_initial_model`),
and one Baum-Welch run (:class:`BaumWelchRun`, :func:`fit_baum_welch`) on the
EM skeleton of :mod:`lpv_estimators._core.em`. The initial segmentations are
:mod:`~lpv_estimators.hmm.initial_segmentation`, the termination M-step
:mod:`~lpv_estimators.hmm.termination`; each subtask's M-step is LPV-EM's
(:func:`~lpv_estimators.lpv.mstep.m_step`) with the HMM's responsibilities.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import passes
from .._core.em import EMRun, kmeans_labels
from ..policy.gaussian import logsumexp_rows
from ..lpv.em import EMSettings, initial_params
from ..lpv.joint_density import log_joint
from ..lpv.mstep import m_step
from ..policy.fitted import log_termination
from .._core.lsq_results import SolverDiagnostics
from .initial_segmentation import attractor_prior, initial_labels
from .termination import (
    TERMINATION_FRACTION, arrival_step, clip_eigenvalues, fit_termination_precision,
    step_lengths, termination_cap,
)

__all__ = [
    "BaumWelchRun", "BaumWelchSettings", "InitialModel", "SequenceModel", "add_penalties",
    "emission_logs", "fit_baum_welch", "floor_probabilities", "hmm_e_step", "log_start",
]

_MIN_WEIGHT = 1e-8  # samples below this subtask weight are left out of its M-step


@dataclass
class BaumWelchSettings:
    """Constants of one HMM-LPV fit (standardized units)."""

    n_subtasks: int
    n_components: int
    topology: str
    init_params: str  # "uniform", "speed" or "kmeans" (resolved from "auto")
    emission: EMSettings
    termination_prior: float
    max_iter: int
    tol: float
    verbose: int = 0


def emission_logs(alpha, state, velocity, params):
    """Per-subtask log-emissions (N, S) and component posteriors [(N, C)]."""
    log_b, comp = [], []
    for p in params:
        lj = log_joint(alpha, state, velocity, p)
        lb = logsumexp_rows(lj)
        log_b.append(lb)
        comp.append(np.exp(lj - lb[:, None]))
    return np.column_stack(log_b), comp


def hmm_e_step(log_b, state, term_means, term_precisions, log_start, starts, topology):
    """E-step of Baum-Welch with the termination variable.

    Returns
    -------
    log_likelihood : ndarray of shape (n_sequences,)
    gamma, stay, move : ndarrays of shape (n_samples, S)
    """
    log_end, log_stay = log_termination(state, term_means, term_precisions)
    Lb, mask = passes.pad(log_b, starts)
    Le, _ = passes.pad(log_end, starts)
    Ls, _ = passes.pad(log_stay, starts)
    a_stay, a_move = passes.transition_logs(Le, Ls, topology, mask)
    log_alpha, ll = passes.forward(log_start, Lb, a_stay, a_move, topology)
    log_beta = passes.backward(Lb, a_stay, a_move, topology)
    gamma, stay, move = passes.posteriors(log_alpha, log_beta, Lb, a_stay, a_move, ll,
                                          topology)
    return ll, gamma[mask], stay[mask], move[mask]


def log_start(startprob):
    with np.errstate(divide="ignore"):
        return np.log(startprob)


def floor_probabilities(p, floor=1e-10):
    p = np.maximum(p, floor)
    return p / p.sum()


def add_penalties(*penalties):
    """Sum of attractor penalties ``(H, g)`` (None: no penalty)."""
    given = [p for p in penalties if p is not None]
    if not given:
        return None
    return sum(p[0] for p in given), sum(p[1] for p in given)


class InitialModel(NamedTuple):
    """The first model of a Baum-Welch run, and what its M-steps keep of it."""

    subtasks: list  # every subtask's LPVParams after its first M-step
    memories: list  # every subtask's MStepMemory
    termination_precisions: np.ndarray  # (S, n, n), capped
    prior_covariances: list  # centres of the termination precisions' priors
    startprob: np.ndarray  # (S,)
    attractor_priors: list  # (H, g) per subtask, or None
    termination_caps: list  # the largest eigenvalue of each termination precision


def _initial_model(alpha, state, velocity, starts, labels, settings, rng, ends=None):
    """Per-subtask first M-steps from the labels; termination from their spread.

    With ``ends`` (samples where a subtask is known to end: a hand-over
    initialization), the first attractor step includes the termination's
    end-event term as Baum-Welch's M-step does (:func:`fit_baum_welch`),
    each end an event of weight 1 under the initial termination precision
    (also for the last subtask of a left-to-right model, whose pieces end
    where the demonstrations do, at its attractor), and the attractor's
    prior there (:func:`~lpv_estimators.hmm.initial_segmentation.attractor_prior`,
    kept for every M-step).

    Every subtask's termination precision is capped at ``n_state / r'^2``,
    ``r'`` the RMS last moving step into its pieces' ends
    (:func:`~lpv_estimators.hmm.termination.moving_arrival_step`; without
    ``ends``, over all its samples).

    Returns
    -------
    InitialModel
        The first model (``memories``: each subtask's
        :class:`~lpv_estimators.lpv.mstep.MStepMemory`), the attractor priors
        and the termination precision caps.
    """
    S, C = settings.n_subtasks, settings.n_components
    N = alpha.shape[0]
    params, memories, term_prec, prior_cov, priors, caps = [], [], [], [], [], []
    step = step_lengths(state, starts)
    for s in range(S):
        idx = np.flatnonzero(labels == s)
        if len(idx) < max(C, 2):
            centre = state[idx].mean(axis=0) if len(idx) else state[rng.randint(N)]
            idx = np.argsort(np.sum((state - centre) ** 2, axis=1))[:max(C, 2, N // S)]
        # the termination starts (and its prior is centred) on a small region
        # around the attractor: a subtask ends when its motion arrives there
        cov = TERMINATION_FRACTION ** 2 * np.atleast_2d(np.cov(state[idx].T)) \
            + 1e-6 * np.eye(state.shape[1])
        prior_cov.append(cov)
        # a termination region no sharper than the samples resolve where the
        # motion arrives (a sharper one only makes a rollout wait at the
        # attractor for the filter weight of eq. 17 to reach one)
        at_end = labels == s if ends is None else ends & (labels == s)
        caps.append(termination_cap(step, at_end, labels == s, state.shape[1]))
        term_prec.append(clip_eigenvalues(np.linalg.inv(cov), caps[s]))
        comp = kmeans_labels(alpha[idx], C, rng)
        resp = np.zeros((len(idx), C))
        resp[np.arange(len(idx)), comp] = 1.0
        p0 = initial_params(state[idx], resp, settings.emission, velocity=velocity[idx])
        penalty = prior = None
        if ends is not None and np.any(at_end):
            H = 2.0 * at_end.sum() * term_prec[s]
            penalty = (H, -H @ state[at_end].mean(axis=0))
            prior = attractor_prior(state, at_end, arrival_step(step, at_end))
        p, memory = m_step(alpha[idx], state[idx], velocity[idx], resp, p0, settings.emission,
                           first=True, attractor_penalty=add_penalties(penalty, prior))
        params.append(p)
        memories.append(memory)
        priors.append(prior)
    counts = np.bincount(labels[starts[:-1]], minlength=S).astype(float)
    startprob = floor_probabilities(counts / counts.sum())
    return InitialModel(params, memories, np.array(term_prec), prior_cov, startprob, priors,
                        caps)


@dataclass
class SequenceModel:
    """An HMM-LPV model in standardized units: what one Baum-Welch run fits.

    Attributes
    ----------
    subtasks : list of LPVParams
        The subtasks' LPV systems.
    termination_precisions : ndarray of shape (S, n, n)
        ``Sigma_b,s^{-1}`` of each subtask's termination policy (eq. 14).
    startprob : ndarray of shape (S,)
        Initial subtask probabilities.
    """

    subtasks: list
    termination_precisions: np.ndarray
    startprob: np.ndarray


class BaumWelchRun(EMRun):
    """One Baum-Welch run: the :class:`~lpv_estimators._core.em.EMRun` of HMM-LPV.

    Built from the ``run``-th initial segmentation and the first model on it
    (:func:`_initial_model`); then :meth:`expectation` and
    :meth:`maximization` are the skeleton's two steps. Besides the model
    it holds what the M-steps reuse: each subtask's
    :class:`~lpv_estimators.lpv.mstep.MStepMemory`, the termination priors and
    caps, the attractor priors, and the last E-step's end events.
    """

    def __init__(self, alpha, state, velocity, starts, settings, rng, run):
        init = initial_labels(alpha, state, velocity, starts, settings, rng, run)
        first = _initial_model(alpha, state, velocity, starts, init.labels, settings, rng,
                               init.ends)
        self.subtasks, self.memories = first.subtasks, first.memories
        self.term_prec, self.prior_cov = first.termination_precisions, first.prior_covariances
        self.startprob, self.priors = first.startprob, first.attractor_priors
        self.caps = first.termination_caps
        self.alpha, self.state, self.velocity = alpha, state, velocity
        self.starts, self.settings = starts, settings
        self.end_weights = None  # (N, S) end events of the last E-step

    def _is_last_of_chain(self, s):
        return self.settings.topology == "left-to-right" and s == self.settings.n_subtasks - 1

    def expectation(self):
        """``(mean log-likelihood, (gamma, stay, move, component responsibilities))``."""
        log_b, comp_resp = emission_logs(self.alpha, self.state, self.velocity, self.subtasks)
        means = np.array([p.attractor for p in self.subtasks])
        ll, gamma, stay, move = hmm_e_step(log_b, self.state, means, self.term_prec,
                                           log_start(self.startprob), self.starts,
                                           self.settings.topology)
        return float(ll.sum() / self.alpha.shape[0]), (gamma, stay, move, comp_resp)

    def _end_penalty(self, s):
        # eq. 21 couples the attractor to the termination mean: the end
        # events' term sum_i w_end_i (xi_i - xi*)^T P_b (xi_i - xi*)
        if self._is_last_of_chain(s):
            return None
        w = self.end_weights[:, s]
        total = w.sum()
        if total <= _MIN_WEIGHT:
            return None
        H = 2.0 * total * self.term_prec[s]
        return H, -H @ (w @ self.state / total)

    def maximization(self, statistics):
        """Update the model from an E-step's ``statistics``."""
        gamma, stay, move, comp_resp = statistics
        settings = self.settings
        self.end_weights = move
        self.startprob = floor_probabilities(gamma[self.starts[:-1]].mean(axis=0))
        for s in range(settings.n_subtasks):
            rows = np.flatnonzero(gamma[:, s] > _MIN_WEIGHT)
            if gamma[rows, s].sum() < max(settings.n_components, 2):
                continue  # fewer samples than its first M-step had: it keeps its system
            resp = gamma[rows, s, None] * comp_resp[s][rows]
            self.subtasks[s], self.memories[s] = m_step(
                self.alpha[rows], self.state[rows], self.velocity[rows], resp,
                self.subtasks[s], settings.emission, self.memories[s],
                attractor_penalty=add_penalties(self._end_penalty(s), self.priors[s]))
        for s in range(settings.n_subtasks):
            if self._is_last_of_chain(s):
                continue  # the last subtask never ends
            rows = np.flatnonzero(stay[:, s] + move[:, s] > _MIN_WEIGHT)
            if len(rows) == 0:
                continue
            self.term_prec[s] = fit_termination_precision(
                self.state[rows] - self.subtasks[s].attractor, move[rows, s], stay[rows, s],
                self.term_prec[s], self.prior_cov[s], settings.termination_prior,
                max_eig=self.caps[s],
            )

    def result_params(self):
        """The current :class:`SequenceModel`."""
        return SequenceModel(self.subtasks, self.term_prec, self.startprob)

    def diagnostics(self):
        """The solver diagnostics of every subtask's M-steps, merged."""
        merged = SolverDiagnostics(self.settings.emission.solver)
        for memory in self.memories:
            merged.merge(memory.diagnostics)
        return merged


def fit_baum_welch(alpha, state, velocity, starts, settings, rng, run):
    """One Baum-Welch run from the ``run``-th initial segmentation (:meth:`BaumWelchRun.fit`).

    Returns
    -------
    EMResult
        ``params`` is the fitted :class:`SequenceModel`.
    """
    return BaumWelchRun(alpha, state, velocity, starts, settings, rng, run).fit(
        settings.max_iter, settings.tol, settings.verbose)
