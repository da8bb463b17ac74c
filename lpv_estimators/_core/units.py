"""Dimensionless units shared by the three estimators.

Every fit runs on centred data divided by one scalar scale for the state and
one for the velocity (plus one per column for external scheduling
parameters), so ``A`` only changes by a scalar factor, the stability LMIs
keep their meaning and a Lyapunov matrix ``P`` is unchanged.
"""

from dataclasses import replace

import numpy as np

__all__ = ["STATIONARY_SPEED", "Standardizer"]

STATIONARY_SPEED = 1e-3  # |xi_dot| at rest, dimensionless (the RMS speed is 1)


class Standardizer:
    """Affine change to dimensionless units: one scale for the state, one
    for the velocity (so ``A`` only changes by a scalar and the LMIs keep
    their meaning), one per column for external scheduling parameters."""

    def __init__(self, state, velocity, alpha, quasi):
        with np.errstate(over="ignore", invalid="ignore"):
            self.offset = state.mean(axis=0)
            self.scale = float(np.sqrt(state.var(axis=0).mean()))
            self.vscale = float(np.sqrt(np.mean(velocity ** 2)))
            a_std = None if quasi else alpha.std(axis=0)
        for name, spread, data in (("X", self.scale, state), ("y", self.vscale, velocity),
                                   ("X", 0.0 if quasi else a_std.max(), alpha)):
            if not np.isfinite(spread):  # finite data whose squares overflow
                raise ValueError(
                    f"{name} has values too large to standardize (|value| up to "
                    f"{np.abs(data).max():.3g}: their squares overflow float64); change the "
                    "unit of the data (the fitted model does not depend on it).")
        if not (self.scale > 0):
            raise ValueError("The states do not vary: every sample is at one point, so "
                             "there is no motion to learn.")
        if not (self.vscale > 0):
            raise ValueError("Every velocity in y is zero: there is no motion to learn.")
        self.quasi = quasi
        if quasi:
            self.a_offset, self.a_scale = self.offset, np.full(state.shape[1], self.scale)
        else:
            self.a_offset = alpha.mean(axis=0)
            # a constant scheduling column is harmless: it is only centred
            self.a_scale = np.array([s if s > 0 else 1.0 for s in a_std])

    def transform(self, state, velocity, alpha):
        z = (state - self.offset) / self.scale
        a = z if self.quasi else (alpha - self.a_offset) / self.a_scale
        return z, velocity / self.vscale, a

    @property
    def time_scale(self):
        """The dimensionless unit of time, ``position scale / velocity scale``.

        Stability margins are dimensionless in this unit: a margin ``e`` of
        the dimensionless ``A`` is ``e / time_scale`` in the data's units, so
        ``eps`` means the same for data in seconds or milliseconds, metres or
        millimetres.
        """
        return self.scale / self.vscale

    def log_jacobian(self, n_state):
        return np.log(self.a_scale).sum() + n_state * np.log(self.vscale)

    def to_data_units(self, p):
        """Mixture parameters ``p`` (a dataclass such as ``LPVParams``) in data units."""
        a_outer = np.outer(self.a_scale, self.a_scale)
        return replace(
            p,
            weights=p.weights,
            means=self.a_offset + self.a_scale * p.means,
            covariances=p.covariances * a_outer,
            attractor=self.offset + self.scale * p.attractor,
            A=p.A / self.time_scale,
            noise_covariances=p.noise_covariances * self.vscale ** 2,
            inverse_covariances=p.inverse_covariances * self.scale ** 2,
            lyapunov_matrix=p.lyapunov_matrix,  # invariant under one scalar scale
        )

    def from_data_units(self, p):
        """Mixture parameters ``p`` in data units, in these dimensionless units."""
        a_outer = np.outer(self.a_scale, self.a_scale)
        return replace(
            p,
            weights=p.weights,
            means=(p.means - self.a_offset) / self.a_scale,
            covariances=p.covariances / a_outer,
            attractor=(p.attractor - self.offset) / self.scale,
            A=p.A * self.time_scale,
            noise_covariances=p.noise_covariances / self.vscale ** 2,
            inverse_covariances=p.inverse_covariances / self.scale ** 2,
            lyapunov_matrix=p.lyapunov_matrix,
        )
