"""The least DTW any model certified by a quadratic ``V`` can reach on 2-D demonstrations.

:func:`lpv_estimators.metrics.lyapunov_dtw_bound` bounds the DTW of every
rollout along which ``V(x) = (x - x*)^T P (x - x*)`` does not increase, for one
``P``. A model's ``P`` is common to all its rollouts, so the least mean bound
over every symmetric positive definite ``P`` (:func:`dtw_floor`) is a floor
for every model certified by a quadratic Lyapunov function centred at ``x*``
(LPV-EM with ``warp=None``, SEDS, LPV-DS), whatever its local systems. It is
a floor, not a reachable figure: a rollout that slides along ``V``'s level set
is not a solution of any particular model.

In 2-D, ``P = R(theta) diag(1, k) R(theta)^T`` up to scale (the bound does
not depend on it): a grid over ``theta`` and ``log k``, then Nelder-Mead from
the best cell, with ``k`` kept in ``[1, max_condition]``.
"""

import numpy as np
from scipy.optimize import minimize

from lpv_estimators.metrics import lyapunov_dtw_bound

MAX_CONDITION = 1e6  # cond(P) of the search; the floor is nearly flat beyond it


def rotated_lyapunov(theta, log_condition):
    """``R(theta) diag(1, exp(log_condition)) R(theta)^T``."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s], [s, c]])
    return (R * np.array([1.0, np.exp(log_condition)])) @ R.T


def mean_bound(demos, attractor, P):
    """Mean over ``demos`` (arrays of points) of their DTW bounds under ``P``."""
    return float(np.mean([lyapunov_dtw_bound(d, attractor, P) for d in demos]))


def dtw_floor(demos, attractor, max_condition=MAX_CONDITION, n_angles=24, n_conditions=10):
    """``(floor, P)``: the least :func:`mean_bound` over ``P``, ``cond(P) <= max_condition``."""
    top = np.log(max_condition)

    def objective(p):
        return mean_bound(demos, attractor, rotated_lyapunov(p[0], np.clip(p[1], 0.0, top)))

    grid = [(t, k) for t in np.linspace(0.0, np.pi, n_angles, endpoint=False)
            for k in np.linspace(0.0, top, n_conditions)]
    start = min(grid, key=objective)
    result = minimize(objective, start, method="Nelder-Mead",
                      options=dict(xatol=1e-4, fatol=1e-3, initial_simplex=[
                          start, (start[0] + np.pi / n_angles, start[1]),
                          (start[0], start[1] + top / n_conditions)]))
    best = min((result.x, start), key=objective)
    return objective(best), rotated_lyapunov(best[0], np.clip(best[1], 0.0, top))
