"""Baum-Welch for HMM-LPV as pure functions (standardized units).

Emission log-likelihoods per subtask (reusing the LPV-EM E-step), the E-step
with the termination variable over :mod:`lpv_estimators.hmm.passes`, the termination
M-step, the initial segmentations, and one Baum-Welch run
(:class:`BaumWelchRun`, :func:`fit_baum_welch`) on the EM skeleton of
:mod:`lpv_estimators._core.em`.
"""

from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np
import scipy.optimize

from . import passes
from .._core.em import EMRun, kmeans_labels
from ..policy.gaussian import logsumexp_rows
from ..lpv.em import EMSettings, initial_params
from ..lpv.joint_density import log_joint
from ..lpv.mstep import m_step
from ..policy.fitted import log_termination
from .._core.stable_qp import SolverDiagnostics
from .handovers import handover_cuts

__all__ = [
    "BaumWelchRun", "BaumWelchSettings", "Segmentation", "SequenceModel", "emission_logs",
    "fit_baum_welch", "fit_termination_precision", "floor_probabilities", "handover_labels",
    "termination_cap",
    "hmm_e_step", "initial_labels", "log_start", "order_clusters", "piece_ends",
]

# ----------------------------------------------------------------------------
# pure M-step / E-step helpers (standardized units)
# ----------------------------------------------------------------------------


def fit_termination_precision(diff, w_end, w_stay, P0, prior_cov, prior_weight,
                              max_iter=100, max_eig=np.inf, offset=0.0):
    """M-step of the termination policy (eq. 14) with ``mu_b,s = xi*_s``.

    Maximizes over the precision ``P = Sigma_b,s^{-1}`` (positive definite)::

        sum_i w_end_i log p_i + w_stay_i log(1 - p_i)
            + prior_weight / 2 (log det P - tr(prior_cov P)),
        p_i = exp(-d_i^T P d_i),   d_i = xi_i - xi*_s,

    where ``w_end_i`` / ``w_stay_i`` are the posterior weights of
    ``b_i = 1`` / ``b_i = 0`` in subtask ``s``. With an ``offset``
    ``o_i >= 0``, ``p_i = exp(-o_i - d_i^T P d_i)``: a termination whose
    quadratic form has a fixed part (a pose subtask's position term, its
    orientation's ``P`` fitted). With the mean fixed at the
    attractor (constraint 21, ``P(b=1 | s, xi*_s) = 1``) the objective is
    concave in ``P`` (``q -> log(1 - e^{-q})`` is concave, ``q`` linear in
    ``P``); the Wishart-type prior keeps it strictly concave and bounded
    when the data alone would send ``P`` to 0 or infinity. It is solved by
    BFGS over a Cholesky factor with a log-diagonal (always positive
    definite, no constraint), then restricted to ``P <= max_eig I`` (its
    eigenvalues clipped): a termination region no sharper than the data
    resolve. The result is never worse than ``P0`` (which must satisfy the
    bound): a generalized M-step.

    Returns
    -------
    P : ndarray of shape (n, n)
    """
    n = diff.shape[1]
    tril = np.tril_indices(n)
    diag = np.arange(n)
    outer = np.einsum("ij,ik->ijk", diff, diff)

    def unpack(theta):
        L = np.zeros((n, n))
        L[tril] = theta
        L[diag, diag] = np.exp(L[diag, diag])
        return L

    log_diag = np.flatnonzero(tril[0] == tril[1])

    def objective(theta):
        if not np.all(np.isfinite(theta)) or np.any(np.abs(theta[log_diag]) > 30.0):
            return np.inf, np.zeros_like(theta)  # outside the range P stays invertible
        L = unpack(theta)
        P = L @ L.T
        q = np.maximum(offset + np.einsum("ijk,jk->i", outer, P), 1e-300)
        log_stay = np.log(-np.expm1(-q))
        sign, logdet = np.linalg.slogdet(P)
        value = -w_end @ q + w_stay @ log_stay \
            + 0.5 * prior_weight * (logdet - np.sum(prior_cov * P))
        with np.errstate(over="ignore"):
            g = -w_end + w_stay / np.expm1(q)
        G = np.einsum("i,ijk->jk", g, outer) \
            + 0.5 * prior_weight * (np.linalg.inv(P) - prior_cov)
        dL = 2 * G @ L
        dL[diag, diag] *= L[diag, diag]
        return -value, -dL[tril]

    def pack(P):
        L = np.linalg.cholesky(P)
        L[diag, diag] = np.log(L[diag, diag])
        return L[tril]

    L0 = np.zeros((n, n))
    L0[tril] = pack(P0)
    try:
        with np.errstate(all="ignore"):
            res = scipy.optimize.minimize(objective, L0[tril], jac=True, method="BFGS",
                                          options={"maxiter": max_iter, "gtol": 1e-6})
        theta = res.x
        if np.all(np.isfinite(theta)) and np.isfinite(max_eig):
            L = unpack(theta)
            theta = pack(clip_eigenvalues(L @ L.T, max_eig))
    except np.linalg.LinAlgError:
        theta = L0[tril]
    if not (np.all(np.isfinite(theta)) and np.isfinite(objective(theta)[0])
            and objective(theta)[0] <= objective(L0[tril])[0]):
        theta = L0[tril]  # never worse than the previous precision
    L = unpack(theta)
    P = L @ L.T
    return 0.5 * (P + P.T)


def clip_eigenvalues(P, max_eig):
    """``P`` with its eigenvalues clipped at ``max_eig`` (symmetric)."""
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    P = (V * np.minimum(w, max_eig)) @ V.T
    return 0.5 * (P + P.T)


def step_lengths(state, starts):
    """Distance of every sample from the one before it (0 at a demonstration's start)."""
    step = np.zeros(len(state))
    step[1:] = np.linalg.norm(np.diff(state, axis=0), axis=1)
    step[starts[:-1]] = 0.0
    return step


def arrival_step(step, at_end):
    """RMS length of the pieces' last steps (into their end samples): how finely
    the samples resolve where the motion arrives (0 where it rests there: a
    sample at rest at the end of every piece pins the place)."""
    return float(np.sqrt(np.mean(np.square(step[at_end]))))


def moving_arrival_step(step, at_end, member):
    """RMS length of the last *moving* step of each piece of a subtask before its
    end (a pause at the end, steps of zero length, is stepped over): how finely
    the samples resolve where the motion arrives (inf without one)."""
    last = []
    for i in np.flatnonzero(at_end):
        while i > 0 and member[i] and step[i] < _STILL:
            i -= 1
        if member[i] and step[i] >= _STILL:
            last.append(step[i])
    return float(np.sqrt(np.mean(np.square(last)))) if last else np.inf


def termination_cap(step, at_end, member, n_state):
    """The largest eigenvalue a subtask's termination precision may take.

    ``n_state / r^2``, ``r`` the RMS last moving step into the subtask's
    pieces' ends (:func:`moving_arrival_step`): a termination region no
    sharper than the samples resolve where the motion arrives. Where no piece
    moves into its end (a piece of one sample, or one at rest throughout),
    ``r`` is the RMS moving step of the subtask's samples, else of all the
    samples: the resolution of the recording. Without any moving step the
    samples resolve nothing and there is no cap (``inf``); the cap is never 0,
    so the precision stays positive definite.
    """
    r = moving_arrival_step(step, at_end, member)
    for rows in (member, slice(None)):
        if np.isfinite(r):
            break
        moving = step[rows][step[rows] >= _STILL]
        r = float(np.sqrt(np.mean(np.square(moving)))) if moving.size else np.inf
    return n_state / r ** 2 if np.isfinite(r) else np.inf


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


class Segmentation(NamedTuple):
    """An initial segmentation: the labels, and where subtasks are known to end."""

    labels: np.ndarray
    ends: Optional[np.ndarray] = None


def handover_labels(state, velocity, starts, S, topology, rng, run):
    """Initial labels from the hand-overs (:func:`~lpv_estimators.hmm.handovers.handover_cuts`).

    Each demonstration is cut where it leaves a hand-over place, and each
    piece is labelled by where it goes: the place it ends at (its
    subtask's attractor), or for the last piece the last subtask
    (left-to-right) or the place nearest to its end (periodic). Labelling by
    destination keeps a missed or extra slow point local to one piece. The
    places are then numbered in the order the demonstrations visit them.
    Restarts (``run > 0``) jitter the cuts. Without enough shared slow
    places, equal-length parts.

    Returns
    -------
    Segmentation
        ``ends`` marks the pieces' last samples, where their subtasks end
        (None for the equal-parts fallback).
    """
    places, cuts = handover_cuts(state, velocity, starts, S, topology)
    if not places:
        return Segmentation(_equal_parts(starts, S, None))
    centres = np.array([p.centre for p in places])
    raw = np.empty(len(state), dtype=int)
    for (lo, hi), demo_cuts in zip(zip(starts[:-1], starts[1:]), cuts):
        T = hi - lo
        jitter = max(1, T // (16 * S))
        bounds, dest = [lo], []
        for c, k in demo_cuts:
            if run > 0:
                c = int(np.clip(c + rng.randint(-jitter, jitter + 1), lo + 1, hi - 1))
            if c > bounds[-1]:
                bounds.append(c)
                dest.append(k)
        last = np.argmin(np.sum((centres - state[hi - 1]) ** 2, axis=1))
        dest.append(len(places) if topology == "left-to-right" else last)
        bounds.append(hi)
        raw[lo:hi] = np.repeat(dest, np.diff(bounds))
    labels = order_clusters(raw, starts, S, topology)
    return Segmentation(labels, piece_ends(labels, starts))


def order_clusters(raw, starts, S, topology):
    """Relabel k-means clusters in the order the demonstrations visit them."""
    N = len(raw)
    rel = np.empty(N)
    for lo, hi in zip(starts[:-1], starts[1:]):
        rel[lo:hi] = np.linspace(0.0, 1.0, hi - lo)
    if topology == "left-to-right":
        centre = np.array([rel[raw == k].mean() if np.any(raw == k) else 2.0
                           for k in range(S)])
        order = np.argsort(centre)
    else:
        counts = np.zeros((S, S))
        for lo, hi in zip(starts[:-1], starts[1:]):
            r = raw[lo:hi]
            ch = np.flatnonzero(r[1:] != r[:-1])
            np.add.at(counts, (r[ch], r[ch + 1]), 1.0)
        first = np.bincount(raw[starts[:-1]], minlength=S).argmax()
        order = [first]
        while len(order) < S:
            row = counts[order[-1]].copy()
            row[order] = -1.0
            order.append(int(np.argmax(row)))
        order = np.array(order)
    relabel = np.empty(S, dtype=int)
    relabel[order] = np.arange(S)
    return relabel[raw]


# ----------------------------------------------------------------------------
# initial segmentations and the Baum-Welch run
# ----------------------------------------------------------------------------

_MIN_WEIGHT = 1e-8  # samples below this subtask weight are left out of its M-step
_STILL = 1e-12  # a step shorter than this (standardized units) is no motion
# initial termination covariance (and centre of its prior) as a fraction of the
# standard deviation of the subtask's initial samples (the paper: 1.0)
TERMINATION_FRACTION = 0.05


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


def _equal_parts(starts, S, rng):
    """Each demonstration in ``S`` equal-length parts (random lengths with an ``rng``)."""
    labels = np.empty(starts[-1], dtype=int)
    for lo, hi in zip(starts[:-1], starts[1:]):
        T = hi - lo
        cuts = np.arange(1, S) / S
        if rng is not None:
            cuts = np.sort(np.cumsum(rng.dirichlet(np.full(S, 5.0)))[:-1])
        bounds = np.concatenate([[0], np.round(cuts * T).astype(int), [T]])
        labels[lo:hi] = np.repeat(np.arange(S), np.diff(bounds))
    return labels


def initial_labels(alpha, state, velocity, starts, settings, rng, run):
    """Initial subtask of every sample: equal parts, hand-overs or ordered k-means.

    Restarts (``run > 0``) jitter the split points / reseed k-means.

    Returns
    -------
    Segmentation
    """
    S, topology = settings.n_subtasks, settings.topology
    if settings.init_params == "speed":
        return handover_labels(state, velocity, starts, S, topology, rng, run)
    if settings.init_params == "uniform":
        return Segmentation(_equal_parts(starts, S, rng if run > 0 else None))
    return Segmentation(order_clusters(kmeans_labels(alpha, S, rng), starts, S, topology))


def piece_ends(labels, starts):
    """Last sample of every run of equal labels in every sequence."""
    last = np.r_[labels[1:] != labels[:-1], True]
    last[starts[1:-1] - 1] = True
    return last


def attractor_prior(state, at_end, resolution):
    """Gaussian prior of a subtask's attractor where its initial pieces end.

    A subtask ends at its attractor (eq. 18), so where the hand-over
    segmentation's pieces of it end is direct evidence of where the
    attractor is, up to how the ends scatter and to the sampling
    resolution (the attractor lies within about a step of a piece's last
    sample; a recording misses the instant of arrival)::

        xi*  ~  N(m, (cov(ends) + r^2 / n_state I) / n),

    ``m`` the mean of the ``n`` ends, ``r`` the RMS step into them
    (:func:`arrival_step`; 0 where the pieces end at rest, which then pins
    the place). A fixed prior: Baum-Welch then maximizes the
    posterior (MAP-EM), whose iterations increase it monotonically as
    plain EM's do the likelihood.

    Parameters
    ----------
    state : ndarray of shape (n_samples, n_state)
    at_end : ndarray of bool, shape (n_samples,)
        The last samples of the subtask's pieces.
    resolution : float
        ``r`` (standardized units).

    Returns
    -------
    (H, g) : the penalty ``xi*^T H xi* / 2 + g^T xi*`` (minus the log prior,
        up to a constant).
    """
    ends = state[at_end]
    n, dim = ends.shape
    spread = np.cov(ends.T, bias=True).reshape(dim, dim) if n > 1 else 0.0
    cov = spread + (resolution ** 2 / dim + 1e-6) * np.eye(dim)
    H = n * np.linalg.inv(cov)
    return H, -H @ ends.mean(axis=0)


def add_penalties(*penalties):
    """Sum of attractor penalties ``(H, g)`` (None: no penalty)."""
    given = [p for p in penalties if p is not None]
    if not given:
        return None
    return sum(p[0] for p in given), sum(p[1] for p in given)


def _initial_model(alpha, state, velocity, starts, labels, settings, rng, ends=None):
    """Per-subtask first M-steps from the labels; termination from their spread.

    With ``ends`` (samples where a subtask is known to end: a hand-over
    initialization), the first attractor step includes the termination's
    end-event term as Baum-Welch's M-step does (:func:`fit_baum_welch`),
    each end an event of weight 1 under the initial termination precision
    (also for the last subtask of a left-to-right model, whose pieces end
    where the demonstrations do, at its attractor), and the attractor's
    prior there (:func:`attractor_prior`, kept for every M-step).

    Every subtask's termination precision is capped at ``n_state / r'^2``,
    ``r'`` the RMS last moving step into its pieces' ends
    (:func:`moving_arrival_step`; without ``ends``, over all its samples).

    Returns
    -------
    params, memories, term_prec, prior_cov, startprob
        The first model (``memories``: each subtask's
        :class:`~lpv_estimators.lpv.mstep.MStepMemory`).
    priors : list of (H, g) or None
        The attractor priors.
    caps : list of float
        The termination precision caps.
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
    return params, memories, np.array(term_prec), prior_cov, startprob, priors, caps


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
        (self.subtasks, self.memories, self.term_prec, self.prior_cov, self.startprob,
         self.priors, self.caps) = _initial_model(alpha, state, velocity, starts, init.labels,
                                                  settings, rng, init.ends)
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
