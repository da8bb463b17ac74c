"""The sequence rules of HMM-LPV (paper section 3), one step at a time.

Pure functions, vectorized over rows (one row per rollout; a controller passes
one): the topology (the successor of each subtask, the transition matrix), the
termination of eq. 14, the filter of eq. 16 restricted to the pair
``{s_curr, s_next}``, the expected dynamics of eq. 15, the stabilizing input
of eq. 19 and the hand-over of eq. 17. ``HMMLPVSequencer.simulate``
(:mod:`.sequence_rollout`) and the reference evaluator's
:class:`~.evaluator.SequenceController` both run them.
"""

import numpy as np

__all__ = [
    "DEFAULT_SWITCH_TOL", "STALL_RATE", "expected_dynamics", "hand_over", "hands_over",
    "log_termination",
    "pair_filter", "stabilizing_input", "successors", "termination_logs", "transition_matrix",
]

STALL_RATE = 0.1  # default min_rate of a rollout, in units of eps_corr
DEFAULT_SWITCH_TOL = 1e-3  # "h_next = 1" of eq. 17 as h_next >= 1 - switch_tol


def successors(n_subtasks, topology):
    """The subtask that follows each subtask (-1: none, the end of a left-to-right task)."""
    nxt = np.arange(1, n_subtasks + 1)
    if topology == "periodic":
        return nxt % n_subtasks
    nxt[-1] = -1
    return nxt


def transition_matrix(n_subtasks, topology):
    """``a_jk``: 1 for the successor; the last left-to-right subtask is absorbing."""
    T = np.zeros((n_subtasks, n_subtasks))
    nxt = successors(n_subtasks, topology)
    rows = np.arange(n_subtasks)
    T[rows, np.where(nxt >= 0, nxt, rows)] = 1.0
    return T


def log_termination(state, means, precisions):
    """``log P(b=1 | s, xi)`` and ``log P(b=0 | s, xi)`` of eq. 14.

    Parameters
    ----------
    state : ndarray of shape (n_samples, n)
    means : ndarray of shape (S, n)
        ``mu_b,s`` (the attractors, by eq. 18/21).
    precisions : ndarray of shape (S, n, n)
        ``Sigma_b,s^{-1}``.

    Returns
    -------
    log_end, log_stay : ndarrays of shape (n_samples, S)
    """
    diff = state[:, None, :] - means[None]
    with np.errstate(over="ignore", invalid="ignore"):
        q = np.einsum("isj,sjk,isk->is", diff, precisions, diff)
    return termination_logs(q)


def termination_logs(form):
    """``(log P(b=1), log P(b=0))`` of eq. 14 from its quadratic form ``q >= 0``.

    ``P(b=1) = exp(-q)``; a NaN form (``inf - inf`` of overflowed terms far
    away, where the form is huge) counts as ``inf``, and ``q`` is floored at
    ``1e-300`` so that ``log P(b=0)`` stays finite at the attractor itself.
    """
    q = np.maximum(np.where(np.isnan(form), np.inf, form), 1e-300)
    return -q, np.log(-np.expm1(-q))


def pair_filter(log_h, log_emission_curr, log_emission_next, log_end, log_stay, has_next):
    """Eq. 16 restricted to ``{s_curr, s_next}``: the new log weights, shape (m, 2).

    ``w_curr = h_curr + log P(x | s_curr) + log P(b=0 | s_curr, x)``,
    ``w_next = logaddexp(h_curr + log P(x | s_curr) + log P(b=1 | s_curr, x),
    h_next + log P(x | s_next))``, normalized; without a successor
    ``(0, -inf)``; where both emissions underflow the weights are kept.
    """
    with np.errstate(invalid="ignore"):
        w_curr = log_h[:, 0] + log_emission_curr + log_stay
        w_next = np.logaddexp(log_h[:, 0] + log_emission_curr + log_end,
                              log_h[:, 1] + log_emission_next)
    w_curr = np.where(has_next, w_curr, 0.0)
    w_next = np.where(has_next, w_next, -np.inf)
    norm = np.logaddexp(w_curr, w_next)
    ok = np.isfinite(norm)  # both emissions underflowed: keep the weights
    return np.where(ok[:, None], np.column_stack([w_curr, w_next]) - norm[:, None], log_h)


def expected_dynamics(log_h, velocity_curr, velocity_next):
    """Eq. 15: ``e^h_curr f_curr(x) + e^h_next f_next(x)``, shape (m, n)."""
    h = np.exp(log_h)
    return h[:, 0, None] * velocity_curr + h[:, 1, None] * velocity_next


def start_pairs(first, n_subtasks, topology):
    """The controller's filter at the start of ``m`` rollouts from subtasks ``first``:
    ``(s_curr, s_next (-1: none), log weights (m, 2) all on s_curr, successor table)``."""
    curr = np.asarray(first, dtype=int).copy()
    next_of = successors(n_subtasks, topology)
    log_h = np.zeros((curr.shape[0], 2))
    log_h[:, 1] = -np.inf
    return curr, next_of[curr], log_h, next_of


def filtered_dynamics(log_h, velocities, log_emissions, log_end, log_stay, curr, nxt):
    """One control step of eq. 16 and 15 over each rollout's pair ``(s_curr, s_next)``.

    ``velocities`` (m, S, d) and ``log_emissions``, ``log_end``, ``log_stay``
    (m, S) are every subtask's at the current states. Returns the new log
    weights (:func:`pair_filter`), the expected dynamics
    (:func:`expected_dynamics`) and whether each rollout has a successor.
    """
    rows = np.arange(curr.shape[0])
    has_next = nxt >= 0
    nxt_i = np.where(has_next, nxt, curr)
    log_h = pair_filter(log_h, log_emissions[rows, curr], log_emissions[rows, nxt_i],
                        log_end[rows, curr], log_stay[rows, curr], has_next)
    v = expected_dynamics(log_h, velocities[rows, curr], velocities[rows, nxt_i])
    return log_h, v, has_next


def stabilizing_input(v, ell, P, *, eps_corr, min_rate, dt):
    """Eq. 19 in the metric of the current subtask's ``P``: ``(velocity, corrected)``.

    With ``l = x*_curr - x`` (rows of ``ell``), ``<u, w> = u^T P w``: where
    ``<l, v> <= 0`` or ``|v|_P < min_rate |l|_P`` (and ``l != 0``),
    ``v <- shrink * v_perp + eps_corr * l`` with ``v_perp = v - (<l, v> / |l|_P^2) l``
    and ``shrink = min(1, cap / |v_perp|_P)``, ``cap = sqrt(eps_corr dt |l|_P^2) / dt``
    (the Euler safeguard: ``|l|_P`` still shrinks every step).

    Parameters
    ----------
    v, ell : ndarrays of shape (m, n)
    P : ndarray of shape (m, n, n)
        The current subtask's Lyapunov matrix, per row.

    Returns
    -------
    v : ndarray of shape (m, n)
    corrected : ndarray of shape (m,) of bool
    """
    P_ell = np.einsum("ijk,ik->ij", P, ell)
    proj = np.einsum("ij,ij->i", P_ell, v)
    sq = np.einsum("ij,ij->i", ell, P_ell)
    speed_sq = np.einsum("ij,ijk,ik->i", v, P, v)
    corr = ((proj <= 0) | (speed_sq < min_rate ** 2 * sq)) & (sq > 0)
    safe = np.where(sq > 0, sq, 1.0)
    v_perp = v - (proj / safe)[:, None] * ell
    # discrete-time safeguard (Euler): cap the component P-orthogonal to l
    # so that ||l||_P still shrinks by the factor sqrt(1 - dt e + (dt e)^2)
    cap = np.sqrt(eps_corr * dt * sq) / dt
    norm_perp = np.sqrt(np.einsum("ij,ijk,ik->i", v_perp, P, v_perp))
    shrink = np.where(norm_perp > cap, cap / np.maximum(norm_perp, 1e-300), 1.0)
    return np.where(corr[:, None], shrink[:, None] * v_perp + eps_corr * ell, v), corr


def hands_over(log_h, has_next, switch_tol):
    """Eq. 17: the next subtask takes over when its weight is ``>= 1 - switch_tol``."""
    return has_next & (log_h[:, 1] >= np.log1p(-switch_tol))


def hand_over(curr, nxt, log_h, has_next, switch_tol, next_of):
    """Eq. 17 applied: the rows whose next subtask takes over move on, in place.

    ``curr`` / ``nxt`` (the current and next subtask of each row, ``nxt``
    clipped to ``curr`` where there is none) and ``log_h`` are updated: a row
    that hands over has its next subtask as current, that one's successor as
    next and the whole filter weight on the current one.
    """
    switch = hands_over(log_h, has_next, switch_tol)
    if np.any(switch):
        nxt_i = np.where(has_next, nxt, curr)
        curr[:] = np.where(switch, nxt_i, curr)
        nxt[:] = np.where(switch, next_of[nxt_i], nxt)
        log_h[switch] = [0.0, -np.inf]
