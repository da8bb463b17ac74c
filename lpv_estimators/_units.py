"""Dimensionless units shared by the three estimators.

Every fit runs on centred data divided by one scalar scale for the state and
one for the velocity (plus one per column for external scheduling
parameters), so ``A`` only changes by a scalar factor, the stability LMIs
keep their meaning and a Lyapunov matrix ``P`` is unchanged.
"""

import numpy as np

from ._lpv_em import LPVParams

__all__ = ["Standardizer"]


class Standardizer:
    """Affine change to dimensionless units: one scale for the state, one
    for the velocity (so ``A`` only changes by a scalar and the LMIs keep
    their meaning), one per column for external scheduling parameters."""

    def __init__(self, state, velocity, alpha, quasi):
        self.offset = state.mean(axis=0)
        self.scale = _positive(np.sqrt(state.var(axis=0).mean()))
        self.vscale = _positive(np.sqrt(np.mean(velocity ** 2)))
        self.quasi = quasi
        if quasi:
            self.a_offset, self.a_scale = self.offset, np.full(state.shape[1], self.scale)
        else:
            self.a_offset = alpha.mean(axis=0)
            self.a_scale = np.array([_positive(s) for s in alpha.std(axis=0)])

    def transform(self, state, velocity, alpha):
        z = (state - self.offset) / self.scale
        a = z if self.quasi else (alpha - self.a_offset) / self.a_scale
        return z, velocity / self.vscale, a

    @property
    def time_scale(self):
        """The dimensionless unit of time, ``position scale / velocity scale``."""
        return self.scale / self.vscale

    def dimensionless_eps(self, eps):
        """The stability margin to impose in dimensionless units.

        A margin ``e`` on ``A`` in dimensionless units is ``e / time_scale``
        in the data's units; raising it to ``eps * max(1, time_scale)`` keeps
        ``stability_margin_ >= eps`` in the data's units as well.
        """
        return eps * max(1.0, self.time_scale)

    def log_jacobian(self, n_state):
        return np.log(self.a_scale).sum() + n_state * np.log(self.vscale)

    def to_data_units(self, p):
        a_outer = np.outer(self.a_scale, self.a_scale)
        return LPVParams(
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
        a_outer = np.outer(self.a_scale, self.a_scale)
        return LPVParams(
            weights=p.weights,
            means=(p.means - self.a_offset) / self.a_scale,
            covariances=p.covariances / a_outer,
            attractor=(p.attractor - self.offset) / self.scale,
            A=p.A * self.time_scale,
            noise_covariances=p.noise_covariances / self.vscale ** 2,
            inverse_covariances=p.inverse_covariances / self.scale ** 2,
            lyapunov_matrix=p.lyapunov_matrix,
        )


def _positive(s):
    return float(s) if s > 1e-12 * max(abs(s), 1.0) and np.isfinite(s) and s > 0 else 1.0
