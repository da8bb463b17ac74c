"""Time integration of learned velocity fields (vectorized over starts)."""

import numpy as np

__all__ = ["integrate"]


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
    out = np.empty((x0.shape[0], n_steps + 1, x0.shape[1]))
    x = out[:, 0] = x0
    for k in range(n_steps):
        if method == "euler":
            x = x + dt * velocity(x)
        else:
            k1 = velocity(x)
            k2 = velocity(x + 0.5 * dt * k1)
            k3 = velocity(x + 0.5 * dt * k2)
            k4 = velocity(x + dt * k3)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[:, k + 1] = x
    return out
