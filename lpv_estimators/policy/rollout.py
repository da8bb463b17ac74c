"""Time integration of learned velocity fields (vectorized over starts)."""

import warnings

import numpy as np

__all__ = ["check_step", "empty_rollout", "integrate", "max_stable_step", "raise_if_diverged"]

# |1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 holds on the negative real axis up to 2.785
_RK4_REAL_LIMIT = 2.785
# With dt above the stable step, a rollout that gets this many times farther from the
# attractors than its start (or they are from each other) has diverged
_GROWTH = 1e3


def max_stable_step(A, method="euler"):
    """The step above which the integrator is unstable for the fastest ``-A_c``.

    For ``x_dot = -A (x - x*)`` with ``rho`` the largest ``|lambda|`` over the
    eigenvalues of every ``A_c``: ``2 / rho`` for explicit Euler and
    ``2.785 / rho`` for RK4 (their stability intervals on the real axis);
    above it the fastest local system grows in every direction. (A strongly
    rotating local system, ``lambda = a + ib`` with ``b >> a``, is already
    mildly unstable under Euler from ``dt = 2 a / |lambda|^2``; rollouts only
    pass through such regions, and the bound does not flag it.)
    """
    lam = np.linalg.eigvals(np.asarray(A, dtype=float)).ravel()
    rho = float(np.abs(lam).max()) if lam.size else 0.0
    if rho == 0.0:
        return np.inf
    return (2.0 if method == "euler" else _RK4_REAL_LIMIT) / rho


def check_step(dt, dt_max, method):
    """Warn when ``dt`` exceeds the largest stable step of the integrator."""
    if dt > dt_max:
        warnings.warn(
            f"dt={dt:g} is larger than the stable step of the {method} integrator "
            f"for this model's fastest local system, about {dt_max:.4g}: the rollout "
            "would oscillate or diverge. Use a smaller dt.", UserWarning, stacklevel=3)


def raise_if_diverged(trajectory, dt, dt_max, attractors):
    """A rollout that diverged is an error, not a result.

    Diverged: it left the floating-point range, or, with ``dt`` above the
    stable step, some state got ``_GROWTH`` times farther from the
    attractors (rows of ``attractors``) than the starts and the attractors
    are from their centre. The same test for every integrator, so Euler and
    RK4 fail alike however many steps the rollout has.
    """
    diverged = not np.all(np.isfinite(trajectory))
    if not diverged and dt > dt_max:
        center = np.mean(attractors, axis=0)
        reach = max(np.abs(trajectory[:, 0] - center).max(), np.abs(attractors - center).max())
        diverged = np.abs(trajectory - center).max() > _GROWTH * reach
    if diverged:
        raise ValueError(
            f"The rollout diverged (non-finite states, or {_GROWTH:g} times farther from the "
            f"attractor than it started) with dt={dt:g}; the stable step for this model's "
            f"fastest local system is about {dt_max:.4g}.")
    return trajectory


def empty_rollout(shape, dtype=float):
    """``np.empty(shape)``, or a ``ValueError`` that states the size if it cannot be allocated."""
    try:
        return np.empty(shape, dtype=dtype)
    except MemoryError:
        size = float(np.prod(shape, dtype=float)) * np.dtype(dtype).itemsize
        raise ValueError(
            f"The rollout needs an array of shape {tuple(shape)} ({size / 2**30:.3g} GiB), "
            "more than can be allocated; use fewer steps or starts (or roll out in pieces)."
        ) from None


def euler_step(velocity, x, dt):
    """One explicit Euler step ``x + dt f(x)`` of every row of ``x``.

    ``dt`` is a scalar or a column ``(n_rows, 1)`` of per-row steps.
    """
    return x + dt * velocity(x)


def rk4_step(velocity, x, dt):
    """One classical Runge-Kutta step of every row of ``x``: the one home of RK4.

    ``x + dt / 6 (k1 + 2 k2 + 2 k3 + k4)`` with ``k1 = f(x)``, ``k2 = f(x +
    dt k1 / 2)``, ``k3 = f(x + dt k2 / 2)``, ``k4 = f(x + dt k3)``; ``dt`` is a
    scalar or a column ``(n_rows, 1)`` of per-row steps (demonstrations
    recorded at different rates integrated together).

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.policy.rollout import rk4_step
    >>> x = rk4_step(lambda x: -x, np.array([[1.0], [1.0]]), np.array([[0.1], [0.2]]))
    >>> bool(np.allclose(x.ravel(), np.exp([-0.1, -0.2]), rtol=1e-5))
    True
    """
    k1 = velocity(x)
    k2 = velocity(x + 0.5 * dt * k1)
    k3 = velocity(x + 0.5 * dt * k2)
    k4 = velocity(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def integrate(velocity, x0, *, dt, n_steps, method="euler"):
    """Integrate ``x_dot = velocity(x)`` from every row of ``x0``.

    Parameters
    ----------
    velocity : callable
        Maps states (n_starts, n) to velocities (n_starts, n).
    x0 : ndarray of shape (n_starts, n)
    dt : float
        Step, > 0.
    n_steps : int
    method : {"euler", "rk4"}
        Explicit Euler (what a control loop at rate ``1/dt`` does) or
        classical Runge-Kutta.

    Returns
    -------
    ndarray of shape (n_starts, n_steps + 1, n)
    """
    out = empty_rollout((x0.shape[0], n_steps + 1, x0.shape[1]))
    x = out[:, 0] = x0
    for k in range(n_steps):
        if not np.all(np.isfinite(x)):
            out[:, k + 1:] = np.nan  # diverged: the caller raises
            break
        x = euler_step(velocity, x, dt) if method == "euler" else rk4_step(velocity, x, dt)
        out[:, k + 1] = x
    return out
