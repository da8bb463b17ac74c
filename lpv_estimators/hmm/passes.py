"""Forward, backward and Viterbi passes of the HMM-LPV model (paper section 3)
in log space, as pure functions.

The hidden state is the subtask ``s_i``; a termination variable ``b_i``
decides whether subtask ``j`` ends after sample ``i`` (paper eq. 13-14).
With a left-to-right or periodic topology (``a_jk = 1`` for the successor
``k`` of ``j``) the transition matrix from sample ``i`` to ``i + 1`` is
bidiagonal and state-dependent::

    P(s_{i+1} = j    | s_i = j) = 1 - P(b=1 | j, xi_i)      ("stay")
    P(s_{i+1} = k(j) | s_i = j) =     P(b=1 | j, xi_i)      ("move")

The last subtask of a left-to-right model has no successor and stays.
Every pass therefore costs ``O(T S)`` per sequence instead of ``O(T S^2)``.

Sequences of different lengths are handled together: every per-sample
array is padded to ``(n_sequences, T_max, S)``; padded samples have a zero
log-emission and "stay" with probability one, which leaves every quantity of
the real samples unchanged.
"""

import numpy as np
from scipy.special import logsumexp

__all__ = [
    "backward", "filtered_weights", "forward", "neutral_where_unexplained", "pad", "posteriors",
    "sequence_logs",
    "smoothed_weights", "transition_logs", "viterbi", "viterbi_labels",
]


def pad(values, starts, fill=0.0):
    """Stack per-sample rows into ``(n_sequences, T_max, ...)`` arrays.

    Parameters
    ----------
    values : ndarray of shape (n_samples, ...)
    starts : ndarray of shape (n_sequences + 1,)
        Sequence boundaries (see ``check_sequence_ids``).

    Returns
    -------
    padded : ndarray of shape (n_sequences, T_max, ...)
    mask : ndarray of shape (n_sequences, T_max), True on real samples.
    """
    lengths = np.diff(starts)
    n_seq, t_max = len(lengths), int(lengths.max())
    padded = np.full((n_seq, t_max) + values.shape[1:], fill, dtype=float)
    mask = np.arange(t_max)[None, :] < lengths[:, None]
    padded[mask] = values
    return padded, mask


def transition_logs(log_end, log_stay, topology, mask):
    """Log-probabilities of "stay" and "move to the successor" per sample.

    Parameters
    ----------
    log_end, log_stay : ndarrays of shape (n_sequences, T_max, S)
        Padded termination log-probabilities.
    topology : {"left-to-right", "periodic"}
    mask : ndarray of shape (n_sequences, T_max)

    Returns
    -------
    log_a_stay, log_a_move : ndarrays of shape (n_sequences, T_max, S)
        Transition from sample ``t`` to ``t + 1``. The last real sample of a
        sequence (and padding) stays with probability one.
    """
    a_stay, a_move = _chain_transitions(log_end, log_stay, topology)
    last = ~np.concatenate([mask[:, 1:], np.zeros((mask.shape[0], 1), bool)], axis=1)
    a_stay[last] = 0.0
    a_move[last] = -np.inf
    return a_stay, a_move


def _chain_transitions(log_end, log_stay, topology):
    """Copies of ``(log_stay, log_end)``, the last subtask of a left-to-right chain
    absorbing (it stays with probability one)."""
    a_stay, a_move = log_stay.copy(), log_end.copy()
    if topology == "left-to-right":
        a_stay[..., -1] = 0.0
        a_move[..., -1] = -np.inf
    return a_stay, a_move


def _propagate(log_w, log_a_stay, log_a_move, topology):
    """One transition of the chain: ``log sum_s' w(s') a(s' -> s)`` for every ``s``
    (stay in ``s``, or move from its predecessor), over the last axis."""
    return np.logaddexp(log_w + log_a_stay, _shift_down(log_w + log_a_move, topology))


def _shift_down(x, topology):
    """``out[..., k] = x[..., predecessor(k)]`` (``-inf`` without one)."""
    out = np.empty_like(x)
    out[..., 1:] = x[..., :-1]
    out[..., 0] = -np.inf if topology == "left-to-right" else x[..., -1]
    return out


def _shift_up(x, topology):
    """``out[..., j] = x[..., successor(j)]`` (``-inf`` without one)."""
    out = np.empty_like(x)
    out[..., :-1] = x[..., 1:]
    out[..., -1] = -np.inf if topology == "left-to-right" else x[..., 0]
    return out


def forward(log_start, log_b, log_a_stay, log_a_move, topology):
    """Forward pass: ``log alpha_t(s) = log P(o_1..o_t, s_t = s)``.

    Parameters
    ----------
    log_start : ndarray of shape (S,)
    log_b : ndarray of shape (n_sequences, T_max, S)
        Log-emissions (0 on padding).
    log_a_stay, log_a_move : see :func:`transition_logs`.

    Returns
    -------
    log_alpha : ndarray of shape (n_sequences, T_max, S)
    log_likelihood : ndarray of shape (n_sequences,)
    """
    n_seq, t_max, _ = log_b.shape
    log_alpha = np.empty_like(log_b)
    log_alpha[:, 0] = log_start + log_b[:, 0]
    with np.errstate(invalid="ignore"):
        for t in range(t_max - 1):
            log_alpha[:, t + 1] = _propagate(log_alpha[:, t], log_a_stay[:, t],
                                             log_a_move[:, t], topology) + log_b[:, t + 1]
    return log_alpha, logsumexp(log_alpha[:, -1], axis=1)


def backward(log_b, log_a_stay, log_a_move, topology):
    """Backward pass: ``log beta_t(s) = log P(o_{t+1}..o_T | s_t = s)``."""
    n_seq, t_max, _ = log_b.shape
    log_beta = np.zeros_like(log_b)
    with np.errstate(invalid="ignore"):
        for t in range(t_max - 2, -1, -1):
            nxt = log_b[:, t + 1] + log_beta[:, t + 1]
            log_beta[:, t] = np.logaddexp(
                log_a_stay[:, t] + nxt, log_a_move[:, t] + _shift_up(nxt, topology)
            )
    return log_beta


def posteriors(log_alpha, log_beta, log_b, log_a_stay, log_a_move, log_likelihood,
               topology):
    """Expected counts of the E-step.

    Returns
    -------
    gamma : ndarray of shape (n_sequences, T_max, S)
        ``P(s_t = s | O)``.
    stay, move : ndarrays of shape (n_sequences, T_max, S)
        ``P(s_t = j, s_{t+1} = j | O)`` and ``P(s_t = j, s_{t+1} = k(j) | O)``,
        i.e. the posterior weights of ``b_t = 0`` and ``b_t = 1`` in subtask
        ``j`` (zero on the last sample of each sequence).
    """
    ll = log_likelihood[:, None, None]
    with np.errstate(invalid="ignore", over="ignore"):
        gamma = np.exp(log_alpha + log_beta - ll)
        nxt = np.full_like(log_b, -np.inf)
        nxt[:, :-1] = log_b[:, 1:] + log_beta[:, 1:]
        stay = np.exp(log_alpha + log_a_stay + nxt - ll)
        move = np.exp(log_alpha + log_a_move + _shift_up(nxt, topology) - ll)
    return np.nan_to_num(gamma), np.nan_to_num(stay), np.nan_to_num(move)


def viterbi(log_start, log_b, log_a_stay, log_a_move, topology):
    """Most likely subtask sequence of every sequence.

    Returns
    -------
    paths : ndarray of shape (n_sequences, T_max) of int
        (entries past a sequence's length are meaningless).
    log_prob : ndarray of shape (n_sequences,)
        Log-probability of each best path.
    """
    n_seq, t_max, n_states = log_b.shape
    delta = log_start + log_b[:, 0]
    came_moving = np.zeros((n_seq, t_max, n_states), dtype=bool)
    for t in range(t_max - 1):
        stay = delta + log_a_stay[:, t]
        move = _shift_down(delta + log_a_move[:, t], topology)
        came_moving[:, t + 1] = move > stay
        delta = np.maximum(stay, move) + log_b[:, t + 1]
    paths = np.zeros((n_seq, t_max), dtype=int)
    rows = np.arange(n_seq)
    paths[rows, t_max - 1] = np.argmax(delta, axis=1)
    for t in range(t_max - 1, 0, -1):
        cur = paths[:, t]
        moved = came_moving[rows, t, cur]
        paths[:, t - 1] = np.where(moved, (cur - 1) % n_states, cur)
    # padding "stays", so the state at T_max - 1 is the state at each end
    return paths, delta.max(axis=1)


def predictive(log_alpha, log_end, log_stay, topology):
    """Forward filtering for control (eq. 16).

    ``log h_{t+1}(s) = log P(s_{t+1} = s | o_1..o_t)``: the normalized
    forward variable pushed through the transition of sample ``t``.

    Parameters
    ----------
    log_alpha : ndarray of shape (..., S)
        Forward variables (any normalization).
    log_end, log_stay : ndarrays of shape (..., S)
        Termination log-probabilities at the same samples.

    Returns
    -------
    ndarray of shape (..., S), normalized over the last axis.
    """
    a_stay, a_move = _chain_transitions(log_end, log_stay, topology)
    with np.errstate(invalid="ignore"):
        out = _propagate(log_alpha, a_stay, a_move, topology)
        out = out - logsumexp(out, axis=-1, keepdims=True)
    return out


# ----------------------------------------------------------------------------
# whole-sequence inference from per-sample logs (what the estimators' predict_* run)
# ----------------------------------------------------------------------------

def neutral_where_unexplained(log_b):
    """``log_b`` with rows that no subtask explains (every density underflows, far from
    the data) set to 0: such a sample tells the filter nothing, so it keeps its weights,
    as the controller's pair filter does."""
    return np.where(np.isneginf(log_b).all(axis=1, keepdims=True), 0.0, log_b)


def sequence_logs(log_b, log_end, log_stay, starts, topology):
    """Pad per-sample emission and termination logs and build the transitions.

    Parameters
    ----------
    log_b, log_end, log_stay : ndarrays of shape (n_samples, S)
        Log-emissions and the termination's ``log P(b=1)`` / ``log P(b=0)``.
    starts : ndarray of int
        First sample of each sequence, then ``n_samples``.

    Returns
    -------
    log_b, log_end, log_stay, log_a_stay, log_a_move : ndarrays of shape (n_seq, T_max, S)
    mask : ndarray of shape (n_seq, T_max) of bool
        The real samples.
    """
    Lb, mask = pad(log_b, starts)
    Le, _ = pad(log_end, starts)
    Ls, _ = pad(log_stay, starts)
    a_stay, a_move = transition_logs(Le, Ls, topology, mask)
    return Lb, Le, Ls, a_stay, a_move, mask


def filtered_weights(log_start, logs, topology):
    """``P(s_{i+1} | o_1..o_i)`` of every real sample (eq. 16), shape (n_samples, S).

    ``logs`` is :func:`sequence_logs`'s output.
    """
    Lb, Le, Ls, a_stay, a_move, mask = logs
    log_alpha, _ = forward(log_start, Lb, a_stay, a_move, topology)
    return np.exp(predictive(log_alpha, Le, Ls, topology)[mask])


def smoothed_weights(log_start, logs, topology):
    """``P(s_i | o_1..o_T)`` of every real sample, shape (n_samples, S)."""
    Lb, _, _, a_stay, a_move, mask = logs
    log_alpha, _ = forward(log_start, Lb, a_stay, a_move, topology)
    log_gamma = log_alpha + backward(Lb, a_stay, a_move, topology)
    log_gamma -= logsumexp(log_gamma, axis=2, keepdims=True)
    return np.exp(log_gamma[mask])


def viterbi_labels(log_start, logs, topology):
    """The most likely subtask of every real sample, shape (n_samples,)."""
    Lb, _, _, a_stay, a_move, mask = logs
    return viterbi(log_start, Lb, a_stay, a_move, topology)[0][mask]
