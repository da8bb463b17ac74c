"""A diffeomorphism of the whole state space: composed locally weighted translations.

``Phi = psi_K o ... o psi_1`` with every step

    psi_j(y) = y + exp(-rho_j^2 |y - c_j|^2) v_j,

a translation by ``v_j`` weighted by a Gaussian bump of width ``1 / rho_j``
around ``c_j`` (Perrin & Schlehuber-Caissier 2016). The bump's gradient has
norm at most ``rho_j sqrt(2) exp(-1/2)``, so the displacement
``y -> exp(...) v_j`` is a contraction, and ``psi_j`` a diffeomorphism of
``R^n``, whenever

    rho_j |v_j| < STEP_BOUND = exp(1/2) / sqrt(2).

Each step moves no point by more than ``|v_j|``, so ``|Phi(x) - x| <=
sum_j |v_j|``: ``Phi`` is radially unbounded, and a Lyapunov function
``V(Phi(x))`` that is radially unbounded in ``z = Phi(x)`` is so in ``x``.

This module is numpy only (no scikit-learn): it is what a controller
evaluates, next to :mod:`lpv_estimators.policy.evaluator`.
"""

import functools
import math
import operator

import numpy as np

__all__ = ["STEP_BOUND", "TranslationWarp"]

#: ``rho |v|`` below which a step is invertible: ``exp(1/2) / sqrt(2)``.
STEP_BOUND = math.exp(0.5) / math.sqrt(2.0)


def _far_states_exact(method):
    """Evaluate ``method`` without overflow warnings: far from every centre
    ``|y - c|^2`` overflows to inf, and the bump ``exp(-inf) = 0`` is exact there."""
    @functools.wraps(method)
    def quiet(*args, **kwargs):
        with np.errstate(over="ignore"):
            return method(*args, **kwargs)
    return quiet


class TranslationWarp:
    """``Phi = psi_K o ... o psi_1``, ``psi_j(y) = y + exp(-rho_j^2 |y - c_j|^2) v_j``.

    Parameters
    ----------
    centers : array-like of shape (K, n)
        ``c_j``.
    widths : array-like of shape (K,)
        ``rho_j > 0`` (inverse widths of the bumps).
    displacements : array-like of shape (K, n)
        ``v_j``.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.policy.warp import TranslationWarp
    >>> warp = TranslationWarp([[0.0, 0.0]], [1.0], [[0.5, 0.0]])
    >>> bool(warp.slack().min() > 0)
    True
    >>> z = warp.transform(np.array([[0.2, 0.1]]))
    >>> np.allclose(warp.inverse(z), [[0.2, 0.1]])
    True
    """

    def __init__(self, centers, widths, displacements):
        self.centers = np.atleast_2d(np.asarray(centers, dtype=float))
        self.widths = np.asarray(widths, dtype=float).reshape(-1)
        self.displacements = np.asarray(displacements, dtype=float).reshape(
            self.centers.shape)
        if self.centers.shape[0] != self.widths.shape[0]:
            raise ValueError(f"{self.widths.shape[0]} widths for {self.centers.shape[0]} "
                             "centers.")

    @classmethod
    def identity(cls, n_state):
        """The warp with no step (``Phi(x) = x``)."""
        return cls(np.zeros((0, n_state)), np.zeros(0), np.zeros((0, n_state)))

    def then(self, other):
        """The warp ``other o self`` (this warp's steps, then ``other``'s)."""
        return TranslationWarp(np.vstack([self.centers, other.centers]),
                               np.concatenate([self.widths, other.widths]),
                               np.vstack([self.displacements, other.displacements]))

    @property
    def n_steps(self):
        return self.widths.shape[0]

    @property
    def n_state(self):
        return self.centers.shape[1]

    def slack(self):
        """``1 - rho_j |v_j| / STEP_BOUND`` of every step: all > 0 certifies ``Phi``."""
        return 1.0 - self.widths * np.linalg.norm(self.displacements, axis=1) / STEP_BOUND

    def max_displacement(self):
        """``sum_j |v_j|``: no state moves farther (so ``Phi`` is radially unbounded)."""
        return float(np.linalg.norm(self.displacements, axis=1).sum())

    # The passes work on states as columns, (n, n_samples): every operation is
    # then on contiguous rows of length n_samples (measured 3x faster in 2-D).

    def _bumps(self, yt, j):
        """The weight ``exp(-rho^2 |y - c|^2)`` of step ``j`` and ``y - c``, columns ``yt``."""
        d = yt - self.centers[j][:, None]
        return np.exp(-self.widths[j] ** 2 * np.sum(d * d, axis=0)), d

    @_far_states_exact
    def transform(self, x):
        """``Phi(x)`` of rows ``x`` (n_samples, n)."""
        yt = np.array(np.asarray(x, dtype=float).T)
        for j in range(self.n_steps):
            g, _ = self._bumps(yt, j)
            yt += self.displacements[j][:, None] * g
        return yt.T.copy()

    @_far_states_exact
    def transform_jacobian(self, x):
        """``Phi(x)`` and its Jacobian ``J_Phi(x)`` (n_samples, n, n)."""
        yt = np.array(np.asarray(x, dtype=float).T)
        n, N = yt.shape
        J = np.broadcast_to(np.eye(n)[:, :, None], (n, n, N)).copy()  # J[a, b, i]
        for j in range(self.n_steps):
            g, d = self._bumps(yt, j)
            grad = (-2.0 * self.widths[j] ** 2 * g) * d  # of the bump, (n, N)
            # J <- (I + v grad^T) J
            J += self.displacements[j][:, None, None] * np.sum(grad[:, None] * J, axis=0)[None]
            yt += self.displacements[j][:, None] * g
        return yt.T.copy(), np.moveaxis(J, 2, 0).copy()

    @_far_states_exact
    def push_forward(self, x, velocity):
        """``Phi(x)`` and ``J_Phi(x) velocity`` without forming the Jacobian."""
        yt = np.array(np.asarray(x, dtype=float).T)
        ut = np.array(np.asarray(velocity, dtype=float).T)
        for j in range(self.n_steps):
            g, d = self._bumps(yt, j)
            rate = (-2.0 * self.widths[j] ** 2 * g) * np.sum(d * ut, axis=0)
            ut += self.displacements[j][:, None] * rate
            yt += self.displacements[j][:, None] * g
        return yt.T.copy(), ut.T.copy()

    @_far_states_exact
    def pull_back(self, x, latent_velocity):
        """``Phi(x)`` and ``J_Phi(x)^{-1} w`` for latent velocities ``w`` at ``Phi(x)``.

        ``J_Phi = J_K ... J_1`` with ``J_j = I + v_j grad_j^T`` (rank one), so
        ``J_j^{-1} = I - v_j grad_j^T / (1 + grad_j^T v_j)`` (Sherman-Morrison;
        ``1 + grad_j^T v_j >= 1 - rho_j |v_j| / STEP_BOUND > 0``): a forward
        pass for the steps' gradients, a backward pass of rank-one solves.

        Parameters
        ----------
        x : ndarray of shape (n_samples, n)
        latent_velocity : callable
            ``w(z)`` for rows ``z = Phi(x)``, returning (n_samples, n).

        Returns
        -------
        z, velocity : ndarrays of shape (n_samples, n)
        """
        if self.n_state == 2:
            return _pull_back_planar_rows(self._step_floats(), x, latent_velocity)
        yt = np.array(np.asarray(x, dtype=float).T)
        grads = np.empty((self.n_steps,) + yt.shape)
        for j in range(self.n_steps):
            g, d = self._bumps(yt, j)
            np.multiply(d, -2.0 * self.widths[j] ** 2 * g, out=grads[j])
            yt += self.displacements[j][:, None] * g
        z = yt.T.copy()
        wt = np.array(np.asarray(latent_velocity(z), dtype=float).T)
        for j in range(self.n_steps - 1, -1, -1):
            v = self.displacements[j]
            k = np.sum(grads[j] * wt, axis=0) / (1.0 + v @ grads[j])
            wt -= v[:, None] * k
        return z, wt.T.copy()

    def pull_back_one(self, x, latent_velocity):
        """:meth:`pull_back` at one state (n,), in Python floats (control loops).

        The same passes without per-step array overhead; a step whose bump
        weighs less than ``exp(-40)`` at the current point (it would move it
        by less than ``4e-18 |v_j|``) is skipped, so the result agrees with
        :meth:`pull_back` to rounding. Planar states take a path with the
        coordinates unrolled, faster than the general one, which loops over
        the coordinates.
        """
        steps = self._step_floats()
        if self.n_state == 2:
            return _pull_back_planar(steps, x, latent_velocity)
        y = [float(t) for t in x]
        active = []
        for c, r2, v, slope in steps:
            q = r2 * math.dist(y, c) ** 2
            if q > 40.0:
                continue
            g = math.exp(-q)
            d = list(map(operator.sub, y, c))
            rate = slope * g  # grad = rate * d
            active.append((rate, d, v, 1.0 + rate * sum(map(operator.mul, d, v))))
            y = [a + g * b for a, b in zip(y, v)]
        z = np.array(y)
        w = np.asarray(latent_velocity(z), dtype=float).tolist()
        for rate, d, v, denominator in reversed(active):
            k = rate * sum(map(operator.mul, d, w)) / denominator
            w = [a - k * b for a, b in zip(w, v)]
        return z, np.array(w)

    def _step_floats(self):
        """``(c, rho^2, v, -2 rho^2)`` of every step as Python floats, made once.

        Planar warps: flat tuples ``(c0, c1, rho^2, v0, v1, -2 rho^2)``.
        """
        steps = self.__dict__.get("_floats")  # (not "_steps": 0.2.0's nested planar cache)
        if steps is None:
            steps = [(c.tolist(), float(r * r), v.tolist(), float(-2.0 * r * r))
                     for c, r, v in zip(self.centers, self.widths, self.displacements)]
            if self.n_state == 2:
                steps = [(c0, c1, r2, v0, v1, slope) for (c0, c1), r2, (v0, v1), slope in steps]
            self._floats = steps
        return steps

    def inverse(self, z, *, tol=1e-13, max_iter=100):
        """``Phi^{-1}(z)``, step by step backwards, each to ``tol`` (relative).

        ``psi_j(w) = y`` means ``w = y - t v_j`` with the scalar ``t`` the
        root of ``t = exp(-rho_j^2 |y - t v_j - c_j|^2)`` in ``(0, 1]``; the
        right side is a contraction of ``t`` (slope below one under the step
        bound), so the root is unique. It is found by safeguarded Newton
        steps inside the bracket ``[0, 1]``.
        """
        w = np.array(z, dtype=float)
        for j in range(self.n_steps - 1, -1, -1):
            w = self._invert_step(w, j, tol, max_iter)
        return w

    def _invert_step(self, y, j, tol, max_iter):
        c, v, r2 = self.centers[j], self.displacements[j], self.widths[j] ** 2
        d, vv = y - c, v @ v
        dd, dv = np.einsum("ij,ij->i", d, d), d @ v
        low, high = np.zeros(y.shape[0]), np.ones(y.shape[0])
        tried_one = np.zeros(y.shape[0], dtype=bool)
        t = np.exp(-r2 * dd)  # the fixed-point iterate from t = 0
        for _ in range(max_iter):
            e = np.exp(-r2 * (dd - 2 * t * dv + t * t * vv))  # of |y - t v - c|^2
            f = t - e  # increasing in t
            low, high = np.where(f < 0, t, low), np.where(f > 0, t, high)
            step = f / (1.0 - e * r2 * (2 * dv - 2 * t * vv))
            if np.all(np.abs(step) <= tol * np.maximum(1.0, np.abs(t))):
                return y - (t - step)[:, None] * v
            t_new = t - step
            # outside the bracket: bisect, but try the bracket's end t = 1 (never
            # evaluated) first, where a state at a bump's centre has its root
            # (bisecting towards it took 30-40 iterations)
            to_one = (t_new > high) & (high == 1.0) & ~tried_one
            tried_one |= to_one
            t = np.where((t_new < low) | (t_new > high), 0.5 * (low + high), t_new)
            t[to_one] = 1.0
        return y - t[:, None] * v

    def in_units(self, offset, scale):
        """This warp for states ``offset + scale * x`` (one scalar scale).

        ``rho |v|`` and hence the certificate are unchanged.
        """
        return TranslationWarp(offset + scale * self.centers, self.widths / scale,
                               scale * self.displacements)

    def to_dict(self):
        return {"centers": self.centers.tolist(), "widths": self.widths.tolist(),
                "displacements": self.displacements.tolist()}

    @classmethod
    def from_dict(cls, block, n_state):
        """Inverse of :meth:`to_dict` (the caller validates untrusted input)."""
        n = n_state
        widths = np.asarray(block["widths"], dtype=float).reshape(-1)
        return cls(np.asarray(block["centers"], dtype=float).reshape(len(widths), n), widths,
                   np.asarray(block["displacements"], dtype=float).reshape(len(widths), n))


def _pull_back_planar(steps, x, latent_velocity):
    """:meth:`TranslationWarp.pull_back_one` for n = 2, the coordinates unrolled."""
    exp = math.exp
    y0, y1 = float(x[0]), float(x[1])
    active = []
    push = active.append
    for c0, c1, r2, v0, v1, slope in steps:
        d0 = y0 - c0
        d1 = y1 - c1
        q = r2 * (d0 * d0 + d1 * d1)
        if q > 40.0:
            continue
        g = exp(-q)
        rate = slope * g
        g0 = rate * d0  # the bump's gradient
        g1 = rate * d1
        push((g0, g1, v0, v1, 1.0 + g0 * v0 + g1 * v1))
        y0 += g * v0
        y1 += g * v1
    z = np.array((y0, y1))
    w0, w1 = np.asarray(latent_velocity(z), dtype=float).tolist()
    for g0, g1, v0, v1, denominator in reversed(active):
        k = (g0 * w0 + g1 * w1) / denominator
        w0 -= k * v0
        w1 -= k * v1
    return z, np.array((w0, w1))


def _pull_back_planar_rows(steps, x, latent_velocity, chunk=8192):
    """:meth:`TranslationWarp.pull_back` for n = 2: the Jacobian carried forward.

    ``J <- (I + v_j grad_j^T) J`` step by step, its four entries as separate
    rows, then one 2 x 2 solve per state: no per-step storage and only
    elementwise operations on contiguous rows, in place, which is faster
    than the backward pass over stored steps.
    """
    x = np.asarray(x, dtype=float)
    N = x.shape[0]
    z = np.empty((N, 2))
    J = np.empty((4, N))  # J00, J01, J10, J11
    for start in range(0, N, chunk):
        rows = slice(start, start + chunk)
        y0, y1 = np.array(x[rows, 0]), np.array(x[rows, 1])
        j00, j01, j10, j11 = J[:, rows]
        j00.fill(1.0), j01.fill(0.0), j10.fill(0.0), j11.fill(1.0)
        d0, d1, g, t, a0, a1 = np.empty((6, y0.shape[0]))
        for c0, c1, r2, v0, v1, slope in steps:
            np.subtract(y0, c0, out=d0)
            np.subtract(y1, c1, out=d1)
            np.multiply(d0, d0, out=g)
            np.multiply(d1, d1, out=t)
            g += t
            g *= -r2
            np.exp(g, out=g)  # the bump
            np.multiply(g, v0, out=t)
            y0 += t
            np.multiply(g, v1, out=t)
            y1 += t
            g *= slope  # the gradient is g d; a = grad^T J
            np.multiply(d0, j00, out=a0)
            np.multiply(d1, j10, out=t)
            a0 += t
            a0 *= g
            np.multiply(d0, j01, out=a1)
            np.multiply(d1, j11, out=t)
            a1 += t
            a1 *= g
            for entry, a, v in ((j00, a0, v0), (j01, a1, v0), (j10, a0, v1), (j11, a1, v1)):
                np.multiply(a, v, out=t)
                entry += t
        z[rows, 0], z[rows, 1] = y0, y1
    w = np.asarray(latent_velocity(z), dtype=float)
    j00, j01, j10, j11 = J
    det = j00 * j11 - j01 * j10
    out = np.empty((N, 2))
    out[:, 0] = (j11 * w[:, 0] - j01 * w[:, 1]) / det
    out[:, 1] = (j00 * w[:, 1] - j10 * w[:, 0]) / det
    return z, out
