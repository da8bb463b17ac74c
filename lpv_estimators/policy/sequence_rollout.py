"""Motion generation of the HMM-LPV model (paper section 3.2, eq. 15-19).

Vectorized over start states. At every step, for each start:

1. forward filtering (eq. 16) restricted to the pair ``{s_curr, s_next}``
   (as in Proposition 2): the filter weight of ``s_curr`` moves to
   ``s_next`` with the termination probability ``P(b=1 | s_curr, xi)``;
2. expected dynamics (eq. 15): the filter-weighted mix of the two subtasks'
   stable LPV dynamics (eq. 6);
3. the stabilizing input (eq. 19), in the metric of the current subtask's
   Lyapunov function ``V = l^T P l`` (``l = xi*_curr - xi``; ``P = I`` is
   the paper's): when the mixed velocity does not decrease ``V``
   (``l^T P xi_dot <= 0``, the paper's trigger for ``P = I``) or has
   stalled away from ``xi*_curr`` (``||xi_dot||_P < min_rate ||l||_P``), its
   component along ``l`` (the oblique projection that leaves
   ``l^T P xi_dot = 0``) is replaced by ``eps_corr * l``, so that
   ``dV/dt = -2 eps_corr V``. The stall guard is ours: with the paper's trigger
   alone the mix of two subtasks can have an equilibrium away from
   ``xi*_curr`` (the filter weight of ``s_next`` settles where the emissions
   balance the small termination probability), which the state approaches
   with ``l^T xi_dot -> 0+`` so the correction never fires (observed on
   chained LASA data: rollouts stuck 54 mm from the last attractor). Near
   such an equilibrium the speed vanishes, so the guard fires; along the
   demonstrated paths the speed is far above ``min_rate ||l||`` and the
   paper's behaviour is unchanged. ``min_rate = 0`` is the paper's rule.
   With an explicit Euler step the component of the velocity orthogonal to
   ``l`` (which eq. 19 keeps) can make the state circle around
   ``xi*_curr`` at a distance of order ``sqrt(dt / eps_corr) |v_perp|``;
   while the correction is active that component is therefore capped at
   ``sqrt(eps_corr / dt) ||l||_P``, so that ``||l||_P`` shrinks by at least
   the factor ``sqrt(1 - dt eps_corr + (dt eps_corr)^2)`` per step (a
   discretization safeguard, inactive in continuous time);
4. the subtask logic (eq. 17): when the filter weight of ``s_next`` reaches
   one (``>= 1 - switch_tol``), ``s_curr <- s_next`` and
   ``s_next <- successor(s_next)``.

Because ``P(b=1 | s, xi*_s) = 1`` (eq. 18), the weight of ``s_next`` tends to
one as the state approaches ``xi*_curr``; so every subtask hands over in
finite time, a left-to-right model ends at the last attractor and a
periodic model cycles through its subtasks.
"""

import numpy as np

from .fitted import successors
from .rollout import empty_rollout

__all__ = ["DEFAULT_SWITCH_TOL", "STALL_RATE", "simulate_sequence"]

STALL_RATE = 0.1  # default min_rate of a rollout, in units of eps_corr
DEFAULT_SWITCH_TOL = 1e-3  # "h_next = 1" of eq. 17 as h_next >= 1 - switch_tol


def _as_perturbation(perturbation, n_starts, n_steps, n):
    if perturbation is None or callable(perturbation):
        return perturbation
    p = np.asarray(perturbation, dtype=float)
    if p.shape == (n_steps, n):
        p = np.broadcast_to(p, (n_starts, n_steps, n))
    if p.shape != (n_starts, n_steps, n):
        raise ValueError(
            "perturbation must be None, a callable (step, states) -> displacements, "
            f"or a finite array of shape ({n_steps}, {n}) or ({n_starts}, {n_steps}, "
            f"{n}); got shape {p.shape}."
        )
    if not np.all(np.isfinite(p)):
        raise ValueError("perturbation contains NaN or infinity.")
    return lambda k, x: p[:, k]


def simulate_sequence(evaluate, log_termination, attractors, first,
                      x0, *, dt, n_steps, topology, eps_corr, min_rate=0.0,
                      switch_tol=1e-3, perturbation=None, lyapunov_matrices=None):
    """Roll out the HMM-LPV policy (eq. 15-19) from every row of ``x0``.

    Parameters
    ----------
    evaluate : callable
        ``states (m, n) -> (velocities (m, S, n), log_emissions (m, S))``:
        each subtask's expected dynamics (eq. 6) and ``log P(xi | s)`` (the
        alpha-marginal of its mixture).
    log_termination : callable
        ``states (m, n) -> (log_end, log_stay)``, each ``(m, S)`` (eq. 14).
    attractors : ndarray of shape (S, n)
    first : ndarray of shape (m,) of int
        Starting subtask of each rollout.
    x0 : ndarray of shape (m, n)
    dt : float
    n_steps : int
    topology : {"left-to-right", "periodic"}
    eps_corr : float
        Gain of the stabilizing input (eq. 19), in 1 / time units.
    min_rate : float, default=0.0
        Trigger of the stabilizing input: active when
        ``l^T xi_dot <= 0`` or ``||xi_dot|| < min_rate ||l||`` (0: the
        paper's trigger alone).
    switch_tol : float, default=1e-3
        ``h_next >= 1 - switch_tol`` counts as ``h_next = 1`` in eq. 17.
    perturbation : None, callable or array
        Displacement added to the state after each step: a callable
        ``(step, states) -> (m, n)`` or an array ``(n_steps, n)`` /
        ``(m, n_steps, n)``.
    lyapunov_matrices : ndarray of shape (S, n, n), optional
        ``P_s`` of each subtask's Lyapunov function (default: identities).

    Returns
    -------
    trajectory : ndarray of shape (m, n_steps + 1, n)
    subtasks : ndarray of shape (m, n_steps + 1) of int
        ``s_curr`` at each state.
    corrected : ndarray of shape (m, n_steps) of bool
        Whether the stabilizing input of eq. 19 was active at each step.
    """
    m, n = x0.shape
    S = attractors.shape[0]
    if lyapunov_matrices is None:
        lyapunov_matrices = np.broadcast_to(np.eye(n), (S, n, n))
    perturb = _as_perturbation(perturbation, m, n_steps, n)
    traj = empty_rollout((m, n_steps + 1, n))
    subtasks = empty_rollout((m, n_steps + 1), dtype=int)
    corrected = empty_rollout((m, n_steps), dtype=bool)
    corrected[:] = False
    rows = np.arange(m)
    x = traj[:, 0] = x0
    curr = np.asarray(first, dtype=int).copy()

    next_of = successors(S, topology)

    def successor(s):
        return next_of[s]

    nxt = successor(curr)
    log_h = np.zeros((m, 2))  # log weights of (s_curr, s_next)
    log_h[:, 1] = -np.inf
    log_threshold = np.log1p(-switch_tol)
    for k in range(n_steps):
        subtasks[:, k] = curr
        has_next = nxt >= 0
        nxt_i = np.where(has_next, nxt, curr)
        f, emis = evaluate(x)
        log_end, log_stay = log_termination(x)
        e_c, e_n = emis[rows, curr], emis[rows, nxt_i]
        with np.errstate(invalid="ignore"):
            w_curr = log_h[:, 0] + e_c + log_stay[rows, curr]
            w_next = np.logaddexp(log_h[:, 0] + e_c + log_end[rows, curr],
                                  log_h[:, 1] + e_n)
        w_curr = np.where(has_next, w_curr, 0.0)
        w_next = np.where(has_next, w_next, -np.inf)
        norm = np.logaddexp(w_curr, w_next)
        ok = np.isfinite(norm)  # both emissions underflowed: keep the weights
        log_h = np.where(ok[:, None], np.column_stack([w_curr, w_next]) - norm[:, None],
                         log_h)
        h = np.exp(log_h)
        v = h[:, 0, None] * f[rows, curr] + h[:, 1, None] * f[rows, nxt_i]
        # eq. 19: stabilizing input towards the current attractor, in the
        # metric of the current subtask's V = l^T P l
        P = lyapunov_matrices[curr]
        ell = attractors[curr] - x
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
        v = np.where(corr[:, None], shrink[:, None] * v_perp + eps_corr * ell, v)
        corrected[:, k] = corr
        x = x + dt * v
        if perturb is not None:
            x = x + np.asarray(perturb(k, x), dtype=float).reshape(m, n)
        traj[:, k + 1] = x
        # eq. 17: hand over when the next subtask has all the weight
        switch = has_next & (log_h[:, 1] >= log_threshold)
        if np.any(switch):
            curr = np.where(switch, nxt_i, curr)
            nxt = np.where(switch, successor(nxt_i), nxt)
            log_h[switch] = [0.0, -np.inf]
    subtasks[:, n_steps] = curr
    return traj, subtasks, corrected
