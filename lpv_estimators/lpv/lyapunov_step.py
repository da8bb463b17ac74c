"""The Lyapunov step of LPV-EM: the matrix ``P`` of ``V(xi) = (xi - xi*)^T P (xi - xi*)``.

``P`` fixes which local systems count as stable (``A_c^T P + P A_c >= eps P``,
:class:`~lpv_estimators.policy.lyapunov.LyapunovConstraint`), so it decides
how well the constrained forward M-step can fit the data. It is found in two
stages (``lyapunov="likelihood"``; ``"learned"`` stops after the first):

1. **A descent seed**, :func:`m_step_lyapunov`: the ``P >= I`` nearest ``I``
   under which the demonstrated velocities descend ``V`` (a convex hinge
   problem). It depends on the samples and the attractor only:
   ``"learned"`` refreshes it while the attractor moves, ``"likelihood"``
   solves it at the first M-step and refines from there. Descent alone does not identify
   ``P``: many matrices make the samples descend, and the one nearest ``I``
   need not admit the local systems that fit them.
2. **A likelihood refinement**, :func:`refine_lyapunov`: steps on the value
   of the constrained forward M-step itself,

       J*(P) = min_A sum_c tr(W_c E_c(A_c))  subject to  A_c^T P + P A_c >= eps P,

   ``E_c(A_c) = sum_i r_ic (xi_dot_i + A_c d_i)(xi_dot_i + A_c d_i)^T`` with
   ``d_i = xi_i - xi*`` and ``W_c`` the noise precisions: ``-J*/2`` is the
   dynamics' part of the expected complete-data log-likelihood, so every
   accepted step raises EM's objective. ``J*`` is not convex in ``P``, but
   its gradient is free once the M-step is solved (:func:`lyapunov_gradient`,
   the envelope theorem), and each step is checked by solving the M-step at
   the new ``P`` (a step that does not lower ``J*`` is refused; EM stays
   monotone). Steps follow the affine-invariant geometry of the positive
   definite matrices (:func:`lyapunov_retraction`), so every iterate is a
   valid Lyapunov matrix and the step size does not depend on ``P``'s
   conditioning.
"""

import numpy as np

from .hinge_barrier import hinge_lmi, screened_hinge_lmi
from .._core.stable_qp import solve_stable_lsq

_ARMIJO = 1e-4  # a step must gain this fraction of what the gradient predicts
_GROW = 1.25  # the step after an accepted one
#: the likelihood refinement refuses a trial ``P`` of a larger condition number: beyond it
#: the whitened certificate ``R M R^-1`` can lose the margin to rounding (demonstrations that
#: move away from where they end ask for ever more elongated ``P``)
LYAPUNOV_MAX_CONDITION = 1e6

__all__ = [
    "LYAPUNOV_MAX_CONDITION", "LyapunovSearch", "forward_objective", "lyapunov_gradient",
    "lyapunov_hinge_rows", "lyapunov_retraction", "lyapunov_subset", "m_step_lyapunov",
    "refine_lyapunov", "residual_moments",
]


def lyapunov_subset(state, max_samples=20000):
    """The samples of the Lyapunov step: all, or ``max_samples`` spread in position order.

    ``P`` has ``n (n + 1) / 2`` entries, which such a spread pins down; taken in
    position order, the subset does not depend on the order of the rows.

    Returns
    -------
    ndarray of int or None
        Row indices; None for all rows.
    """
    if state.shape[0] <= max_samples:
        return None
    return np.lexsort(state.T[::-1])[np.linspace(0, state.shape[0] - 1, max_samples).astype(int)]


def lyapunov_hinge_rows(state, velocity, attractor, margin, max_samples=20000, subset=None):
    """Rows ``vec(S_i)`` of the Lyapunov step's hinge terms ``s_i(P) = <S_i, P>``.

    ``S_i = w_i (sym(d_i v_i^T) / (|d_i| |v_i|) + delta d_i d_i^T / |d_i|^2)``
    with ``d_i = xi_i - xi*``, ``v_i = xi_dot_i``, ``w_i = |v_i| / mean |v|``
    and ``delta = margin``; samples at the attractor or at rest are left out.
    Above ``max_samples`` samples, the :func:`lyapunov_subset` (``subset``, if
    already known: it depends on the states only).

    Returns
    -------
    ndarray of shape (n_kept, n * n)
    """
    n = state.shape[1]
    subset = subset if subset is not None else lyapunov_subset(state, max_samples)
    if subset is not None:
        state, velocity = state[subset], velocity[subset]
    d = state - attractor
    d_norm = np.linalg.norm(d, axis=1)
    norm = d_norm * np.linalg.norm(velocity, axis=1)
    keep = norm > 1e-12 * max(norm.max(), 1e-300)
    S = (d[keep, :, None] * velocity[keep, None, :]) / norm[keep, None, None]
    S = 0.5 * (S + np.swapaxes(S, 1, 2))
    dn = d[keep] / d_norm[keep, None]
    S = (S + margin * dn[:, :, None] * dn[:, None, :]).reshape(-1, n * n)
    speed = np.linalg.norm(velocity[keep], axis=1)
    if not len(S):
        return S
    return S * (speed / max(speed.mean(), 1e-300))[:, None]  # per unit of arc length


def m_step_lyapunov(state, velocity, attractor, ridge, solver, P=None, cuts=None,
                    margin=0.02, max_rounds=200, tol=1e-4, floor=1e-3, diagnostics=None,
                    max_samples=20000, subset=None):
    """Lyapunov matrix ``P >= I`` whose ``V`` the demonstrations descend best.

    Minimizes the speed-weighted hinge of the normalised Lyapunov derivative
    with a decay margin ``delta``,

    ``sum_i w_i max(0, s_i(P)) + ridge n_samples |P - I|_F^2``,
    ``s_i(P) = d_i^T P v_i / (|d_i| |v_i|) + delta d_i^T P d_i / |d_i|^2``,

    with ``d_i = xi_i - xi*``, ``v_i = xi_dot_i`` and ``w_i = |v_i| /
    mean |v|``, subject to ``P >= I`` (the normalisation
    ``lambda_min(P) >= 1``); see :func:`lyapunov_hinge_rows` (``max_samples``,
    ``subset``: the samples it takes). Each ``s_i`` is
    linear in ``P`` and invariant to the scale of ``d_i`` and ``v_i``; the
    weights turn the sum over samples into one over arc length, so the
    objective measures how much of the demonstrated paths climbs ``V``. The
    hinge (not its square) lets the stretches no quadratic ``V`` can explain
    stay violated rather than pull ``P`` back towards ``I``, as the squared
    hinge does (the user guide compares the two on LASA).

    Convex in ``P``, and solved exactly by the interior-point method of
    :func:`~lpv_estimators.lpv.hinge_barrier.hinge_lmi`, warm-started at the
    previous ``P`` on the hinges near their kink there
    (:func:`~lpv_estimators.lpv.hinge_barrier.screened_hinge_lmi`, which checks
    that the others kept their sign). Should it stop short of its
    tolerances, majorize-minimize rounds continue from its point: ``max(0, s) = (s + |s|)/2`` and
    ``|s| <= s^2 / (2 t) + t / 2`` with ``t = max(|s_old|, floor)``, so each
    round is a least squares in ``P`` under ``P >= I`` -- the shared QP
    helper with ``P + P^T >= 2 I`` on the full ``n x n`` block, whose
    antisymmetric part the ridge sets to zero -- until one improves the
    objective by less than ``tol`` relative.

    Returns
    -------
    P : ndarray of shape (n, n)
        Symmetric, ``lambda_min(P) >= 1``.
    cuts : list
        Cutting planes of the fallback rounds, to warm-start the next call.
    """
    n = state.shape[1]
    S = lyapunov_hinge_rows(state, velocity, attractor, margin, max_samples, subset)
    if not len(S):  # no sample away from the attractor: the ridge alone, minimized by I
        return np.eye(n), cuts
    lam = ridge * max(len(S), 1)
    point = hinge_lmi(S, lam) if P is None else screened_hinge_lmi(S, lam, P)
    if diagnostics is not None:
        diagnostics.add_newton(point.n_newton)
    best = point.P
    if not point.converged:
        best, cuts = _lyapunov_mm(S, lam, point.P, solver, cuts, max_rounds, tol, floor,
                                  diagnostics)
    # exact normalisation: lambda_min(P) >= 1 after symmetrizing
    w, V = np.linalg.eigh(0.5 * (best + best.T))
    P = (V * np.maximum(w, 1.0)) @ V.T
    return 0.5 * (P + P.T), cuts


def _lyapunov_mm(S, lam, P, solver, cuts, max_rounds, tol, floor, diagnostics):
    """Majorize-minimize rounds on the Lyapunov step's objective from ``P``."""
    n = P.shape[0]
    eye = np.eye(n).ravel()
    linear = 0.5 * S.sum(axis=0) - 2.0 * lam * eye
    best_value, best = np.inf, P
    for _ in range(max_rounds):
        s = S @ P.ravel()
        value = np.maximum(s, 0.0).sum() + lam * np.sum((P - np.eye(n)) ** 2)
        if value < best_value:
            improvement, best_value, best = best_value - value, value, P
        else:
            improvement = 0.0
        if improvement <= tol * max(abs(value), 1.0):
            break
        w = 0.5 / np.maximum(np.abs(s), floor)  # curvature of the |s| bound
        H = (S.T * w) @ S + 2.0 * lam * np.eye(n * n)
        res = solve_stable_lsq(H, linear, [(0, n)], eps=2.0, solver=solver, cuts=cuts)
        if diagnostics is not None:
            diagnostics.add(res)
        cuts = res.cuts
        P = res.x.reshape(n, n)
        P = 0.5 * (P + P.T)
    return best, cuts


# ----------------------------------------------------------------------------- likelihood


def residual_moments(S_uu, S_uw, S_ww, M):
    """``sum_i r_i e_i e_i^T`` of the residuals ``e_i = u_i + M w_i``, per component.

    From the moments ``S_uu = sum r u u^T``, ``S_uw = sum r u w^T``, ``S_ww =
    sum r w w^T``: ``S_uu + S_uw M^T + M S_uw^T + M S_ww M^T``.
    """
    MT = np.swapaxes(M, 1, 2)
    cross = S_uw @ MT
    return S_uu + cross + np.swapaxes(cross, 1, 2) + M @ S_ww @ MT


def forward_objective(A, moments, noise_precisions):
    """``sum_c tr(W_c E_c(A_c))``: twice the forward M-step's weighted least squares.

    ``moments = (S_dd, S_vd, S_vv)``, the responsibility-weighted sums of
    ``d d^T``, ``xi_dot d^T`` and ``xi_dot xi_dot^T`` with ``d = xi - xi*``.
    """
    sdd, svd, svv = moments
    return float(np.sum(noise_precisions * residual_moments(svv, svd, sdd, A)))


def lyapunov_gradient(A, P, moments, noise_precisions, eps):
    """Gradient in ``P`` of the constrained optimum ``J*(P)`` (:func:`forward_objective`).

    ``A`` must be the forward M-step's solution under ``P``. There the
    objective's gradient ``G_c = 2 W_c (S_vd + A_c S_dd)`` equals ``2 P Z_c``
    with ``Z_c >= 0`` the multiplier of the LMI ``A_c^T P + P A_c - eps P >=
    0`` (stationarity of the Lagrangian), and by the envelope theorem

        dJ*/dP = -sum_c (A_c Z_c + Z_c A_c^T - eps Z_c).

    ``J*`` does not change when ``P`` is scaled, so the gradient is orthogonal
    to ``P`` (complementary slackness); components whose LMI is inactive have
    ``G_c = 0`` and do not contribute.

    Returns
    -------
    ndarray of shape (n, n)
        Symmetric.
    """
    sdd, svd, _ = moments
    G = 2.0 * noise_precisions @ (svd + A @ sdd)
    Z = 0.5 * np.linalg.solve(P, G)
    Z = 0.5 * (Z + np.swapaxes(Z, 1, 2))
    D = -np.sum(A @ Z + Z @ np.swapaxes(A, 1, 2) - eps * Z, axis=0)
    return 0.5 * (D + D.T)


def lyapunov_retraction(P, D, step):
    """``P`` moved against ``D`` along the affine-invariant geodesic, ``lambda_min = 1``.

    ``P^{1/2} expm(-step D~) P^{1/2}`` with ``D~ = P^{1/2} D P^{1/2} /
    |P^{1/2} D P^{1/2}|_2``: ``step`` is the largest change of ``log P``'s
    eigenvalues, whatever ``P``'s conditioning, and the result is symmetric
    positive definite for every ``step``. Rescaled to ``lambda_min = 1`` (the
    LMI does not depend on the scale of ``P``).
    """
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    root = (V * np.sqrt(w)) @ V.T
    D = root @ D @ root
    e, U = np.linalg.eigh(0.5 * (D + D.T))
    size = np.abs(e).max()
    if not size > 0:
        return P
    moved = root @ ((U * np.exp(-step * e / size)) @ U.T) @ root
    moved = 0.5 * (moved + moved.T)
    return moved / np.linalg.eigvalsh(moved)[0]


class LyapunovSearch:
    """What the likelihood refinement carries from one EM iteration to the next.

    Attributes
    ----------
    step : float
        The step size to try first (:func:`lyapunov_retraction`'s ``step``);
        doubled after a step is accepted, halved after one is refused.
    settled : bool
        A refinement gained less than its tolerance: ``P`` is kept from then on.
    n_steps, n_refused : int
        Steps accepted, trial steps refused.
    """

    def __init__(self, step=0.5):
        self.step = step
        self.settled = False
        self.n_steps = 0
        self.n_refused = 0


def refine_lyapunov(P, value, solution, evaluate, gradient, search, *, tol, done=None,
                    max_trials=5, max_step=1.0):
    """One line-searched step on ``J*(P)`` from ``P``; never a step that raises it.

    Parameters
    ----------
    P : ndarray of shape (n, n)
        Current Lyapunov matrix.
    value, solution
        ``evaluate(P)``.
    evaluate : callable
        ``evaluate(P) -> (value, solution)``: ``J*(P)`` and the M-step's
        solution that attains it.
    gradient : callable
        ``gradient(P, solution) -> D``, e.g. :func:`lyapunov_gradient`.
    search : LyapunovSearch
        Step size and status, updated in place.
    tol : float
        A step that lowers ``J*`` by less than ``tol`` settles the search.
    done : callable, optional
        ``done(value, solution) -> bool``: the search settles where it is true
        (e.g. the constraints cost next to nothing over the unconstrained
        optimum).
    max_trials : int
        Trial steps (each half the last) before the search settles.
    max_step : float
        Largest step size.

    A trial is accepted when it lowers ``J*`` by at least ``1e-4`` of the
    decrease the gradient predicts for it (Armijo's rule) and its condition
    number is at most ``LYAPUNOV_MAX_CONDITION``.

    Returns
    -------
    P, value, solution
        The accepted point, or the given one if no trial lowered ``J*``.

    Examples
    --------
    A one-dimensional caricature, ``J*(P) = (log P_00 - 1)^2`` on ``P = diag(p, 1)``:

    >>> import numpy as np
    >>> from lpv_estimators.lpv.lyapunov_step import LyapunovSearch, refine_lyapunov
    >>> evaluate = lambda P: ((np.log(P[0, 0]) - 1.0) ** 2, None)
    >>> gradient = lambda P, _: np.diag([2 * (np.log(P[0, 0]) - 1.0) / P[0, 0], 0.0])
    >>> P, search = np.eye(2), LyapunovSearch()
    >>> for _ in range(20):
    ...     P, value, _ = refine_lyapunov(P, *evaluate(P), evaluate, gradient, search, tol=1e-9)
    >>> round(float(np.log(P[0, 0])), 3), search.settled
    (1.0, True)
    """
    if search.settled or (done is not None and done(value, solution)):
        search.settled = True
        return P, value, solution
    D = gradient(P, solution)
    # J*'s rate of change along the geodesic, per unit of step: -<D, P D P> / |P D|_2
    size = np.abs(np.linalg.eigvals(P @ D)).max()
    rate = np.sum(D * (P @ D @ P)) / size if size > 0 else 0.0
    for _ in range(max_trials):
        trial = lyapunov_retraction(P, D, search.step)
        # lambda_min(trial) = 1: its largest eigenvalue is its condition number
        if not np.linalg.eigvalsh(trial)[-1] <= LYAPUNOV_MAX_CONDITION:
            search.n_refused += 1
            search.step *= 0.5
            continue
        trial_value, trial_solution = evaluate(trial)
        if trial_value < value - _ARMIJO * search.step * rate:
            search.n_steps += 1
            search.settled = bool(value - trial_value < tol)
            search.step = min(_GROW * search.step, max_step)
            return trial, trial_value, trial_solution
        search.n_refused += 1
        search.step *= 0.5
    search.settled = True
    return P, value, solution
