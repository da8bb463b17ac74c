"""The termination policy's M-step (eq. 14) and how sharp the samples let it be.

A subtask ends where its motion arrives at its attractor: the termination
probability ``exp(-d^T P d)``, ``d = xi - xi*_s``. :func:`fit_termination_precision`
is Baum-Welch's M-step for ``P`` (shared with the pose sequencer's
orientation termination); :func:`termination_cap` bounds ``P``'s
eigenvalues by the sampling resolution where the pieces arrive
(:func:`step_lengths`, :func:`arrival_step`, :func:`moving_arrival_step`),
and :data:`TERMINATION_FRACTION` sizes the first ``P`` of a run. Apart from
the Baum-Welch run (:mod:`~lpv_estimators.hmm.em`) because it is a
self-contained problem over the posterior end weights and the pose
sequencer reuses it.
"""

import numpy as np
import scipy.optimize

__all__ = [
    "TERMINATION_FRACTION", "arrival_step", "clip_eigenvalues", "fit_termination_precision",
    "moving_arrival_step", "step_lengths", "termination_cap",
]

_STILL = 1e-12  # a step shorter than this (standardized units) is no motion
# initial termination covariance (and centre of its prior) as a fraction of the
# standard deviation of the subtask's initial samples (the paper: 1.0)
TERMINATION_FRACTION = 0.05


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
