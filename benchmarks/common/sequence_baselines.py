"""Plain-HMM baseline for segmenting demonstrated task sequences.

A Gaussian HMM (hmmlearn's ``GaussianHMM``, full covariances) on the
standardized features ``[x, x_dot]``, one hidden state per subtask, with the
transition mask of the task topology. This is what a user would reach for
before ``HMMLPVSequencer``; ``sequence_benchmark.py`` can compare against it.
Needs the optional ``hmmlearn`` package (in the ``bench`` extra); importing
this module without it raises ImportError.
"""

import logging
import time
import warnings

import numpy as np
from hmmlearn.hmm import GaussianHMM
from sklearn.utils import check_random_state
from threadpoolctl import threadpool_limits

TOPOLOGIES = ("left-to-right", "periodic")


def _lengths(sequence_ids):
    """Lengths of the contiguous runs of ``sequence_ids`` (one run per sequence)."""
    ids = np.asarray(sequence_ids).ravel()
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    if len(starts) != len(np.unique(ids)):
        raise ValueError("The samples of each sequence must be contiguous.")
    return np.diff(np.r_[starts, len(ids)])


def _initial_chain(n_states, topology, rng):
    """Random start and transition probabilities, non-zero on allowed entries only."""
    stay = rng.uniform(0.8, 0.98, size=n_states)
    transmat = np.zeros((n_states, n_states))
    for s in range(n_states):
        if topology == "left-to-right" and s == n_states - 1:
            transmat[s, s] = 1.0
        elif n_states == 1:
            transmat[s, s] = 1.0
        else:
            transmat[s, s] = stay[s]
            transmat[s, (s + 1) % n_states] = 1.0 - stay[s]
    if topology == "left-to-right":
        startprob = np.eye(n_states)[0]
    else:
        startprob = rng.dirichlet(np.full(n_states, 5.0))
    return startprob, transmat


def fit_gaussian_hmm(X, y, sequence_ids, n_states, topology, *, n_restarts=5,
                     random_state=0, n_iter=100):
    """Fit a topology-constrained Gaussian HMM on positions and velocities.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_dims)
        Positions. The samples of each sequence are contiguous and in time order.
    y : array-like of shape (n_samples, n_dims)
        Velocities.
    sequence_ids : array-like of shape (n_samples,)
        Sequence (demonstration) index of each sample.
    n_states : int
        Number of hidden states, one per subtask.
    topology : {"left-to-right", "periodic"}
        ``"left-to-right"``: state ``s`` stays or moves to ``s + 1``, the last
        state only stays, every sequence starts in state 0. ``"periodic"``:
        ``s`` stays or moves to ``(s + 1) % n_states``, any start state.
    n_restarts : int, default=5
        Number of EM runs; the one with the best log-likelihood is kept. Each
        starts from random allowed transition probabilities and the overall
        covariance; the means are hmmlearn's k-means initialisation in the
        first run and ``n_states`` distinct random samples in the others.
    random_state : int, RandomState instance or None, default=0
        Seeds the initial chains and means of every restart.
    n_iter : int, default=100
        Maximum number of EM iterations per restart.

    Returns
    -------
    labels : ndarray of shape (n_samples,)
        Viterbi state of each sample under the best model.
    fit_time : float
        Wall time in seconds of all restarts and the decoding (one BLAS/OpenMP
        thread, as the package's own HMM fits).
    model : hmmlearn.hmm.GaussianHMM
        The best model. It works on standardized features; their mean and
        scale are stored as ``model.feature_mean_`` and ``model.feature_scale_``.
    """
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {TOPOLOGIES}, got {topology!r}.")
    Z = np.hstack([np.asarray(X, dtype=float), np.asarray(y, dtype=float)])
    lengths = _lengths(sequence_ids)
    if lengths.sum() != len(Z):
        raise ValueError("sequence_ids must have one entry per sample.")
    mean, scale = Z.mean(axis=0), Z.std(axis=0)
    scale[scale == 0] = 1.0
    Z = (Z - mean) / scale
    rng = check_random_state(random_state)
    hmm_logger = logging.getLogger("hmmlearn")
    old_level = hmm_logger.level
    best, best_ll = None, -np.inf
    start = time.perf_counter()
    try:
        hmm_logger.setLevel(logging.ERROR)
        # tiny dense algebra: threads only add overhead (as in HMMLPVSequencer)
        with warnings.catch_warnings(), threadpool_limits(1):
            warnings.simplefilter("ignore")
            for restart in range(n_restarts):
                # k-means means (hmmlearn's default) first, then random samples:
                # k-means restarts mostly land in the same optimum
                model = GaussianHMM(n_components=n_states, covariance_type="full",
                                    n_iter=n_iter, init_params="mc" if restart == 0 else "c",
                                    params="stmc",
                                    random_state=rng.randint(np.iinfo(np.int32).max))
                model.startprob_, model.transmat_ = _initial_chain(n_states, topology, rng)
                if restart > 0:
                    model.means_ = Z[rng.choice(len(Z), n_states, replace=False)]
                try:
                    model.fit(Z, lengths)
                    ll = model.score(Z, lengths)
                except (ValueError, np.linalg.LinAlgError):  # e.g. a state left empty
                    continue
                if np.isfinite(ll) and ll > best_ll:
                    best, best_ll = model, ll
            if best is None:
                raise RuntimeError("Every GaussianHMM restart failed.")
            labels = best.predict(Z, lengths)
    finally:
        hmm_logger.setLevel(old_level)
    fit_time = time.perf_counter() - start
    best.feature_mean_, best.feature_scale_ = mean, scale
    return labels, fit_time, best


def label_accuracy(labels, truth, periodic):
    """Fraction of samples whose state matches the true subtask.

    Parameters
    ----------
    labels : array-like of shape (n_samples,)
        Predicted states in ``0 .. S - 1``.
    truth : array-like of shape (n_samples,)
        True subtasks in ``0 .. S - 1``.
    periodic : bool
        True: the best cyclic relabelling ``(labels + k) % S`` is used (a
        periodic chain may start in any state). False: no relabelling, since
        the left-to-right mask orders the states.

    Returns
    -------
    float
        Accuracy in [0, 1].
    """
    labels, truth = np.asarray(labels), np.asarray(truth)
    if not periodic:
        return float(np.mean(labels == truth))
    S = int(max(labels.max(), truth.max())) + 1
    return max(float(np.mean((labels + k) % S == truth)) for k in range(S))
