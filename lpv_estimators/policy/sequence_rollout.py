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
   with ``l^T xi_dot -> 0+`` so the correction never fires and rollouts
   stall short of the last attractor (seen on chained LASA data). Near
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

from .rollout import empty_rollout
from .sequence import filtered_dynamics, hand_over, stabilizing_input, start_pairs

__all__ = ["simulate_sequence"]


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
    x = traj[:, 0] = x0
    curr, nxt, log_h, next_of = start_pairs(first, S, topology)
    for k in range(n_steps):
        subtasks[:, k] = curr
        f, emis = evaluate(x)
        log_h, v, has_next = filtered_dynamics(log_h, f, emis, *log_termination(x), curr, nxt)
        # eq. 19: stabilizing input towards the current attractor, in the
        # metric of the current subtask's V = l^T P l
        v, corr = stabilizing_input(v, attractors[curr] - x, lyapunov_matrices[curr],
                                    eps_corr=eps_corr, min_rate=min_rate, dt=dt)
        corrected[:, k] = corr
        x = x + dt * v
        if perturb is not None:
            x = x + np.asarray(perturb(k, x), dtype=float).reshape(m, n)
        traj[:, k + 1] = x
        # eq. 17: hand over when the next subtask has all the weight
        hand_over(curr, nxt, log_h, has_next, switch_tol, next_of)
    subtasks[:, n_steps] = curr
    return traj, subtasks, corrected
