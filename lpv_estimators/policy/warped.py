"""A stable LPV system in warped coordinates: ``x_dot = J_Phi(x)^{-1} f(Phi(x))``.

``f(z) = -sum_c h_c(alpha) A_c (z - z*)`` is a :class:`MixturePolicy` in the
latent coordinates ``z = Phi(x)`` of a :class:`TranslationWarp`, certified by
``A_c^T P + P A_c >= eps P``. Along the warped policy
``V(x) = (Phi(x) - z*)^T P (Phi(x) - z*)`` has
``V_dot = 2 (z - z*)^T P J_Phi x_dot = 2 (z - z*)^T P f(z) < 0`` for
``x != x* = Phi^{-1}(z*)``, and ``V`` is radially unbounded because ``Phi``
moves no state by more than ``sum_j |v_j|``: every trajectory converges to
``x*``. The certificate is the latent LMI and every warp step's bound
``rho_j |v_j| < exp(1/2) / sqrt(2)`` (its slack > 0).
"""

import numpy as np

from .fitted import MixturePolicy
from .lyapunov import lyapunov_value
from .warp import TranslationWarp

__all__ = ["WarpedPolicy"]

_DELEGATED = ("weights", "means", "covariances", "lyapunov_matrix", "scheduling",
              "output_1d", "time_scale", "optional", "n_components", "constraint",
              "split", "margin")


class WarpedPolicy:
    """The policy ``x_dot = J_Phi(x)^{-1} f(Phi(x))`` of a latent mixture ``f``.

    Parameters
    ----------
    latent : MixturePolicy
        ``f`` in the latent coordinates (its ``attractor`` is ``z*``; in the
        quasi-LPV case its activations are functions of ``z``).
    warp : TranslationWarp
        ``Phi``, in the data's units.

    Attributes
    ----------
    attractor : ndarray of shape (n,)
        ``x* = Phi^{-1}(z*)``, where every trajectory ends.
    """

    def __init__(self, latent, warp):
        self.latent = latent
        self.warp = warp
        self.attractor = warp.inverse(latent.attractor[None])[0]

    def __getattr__(self, name):
        if name in _DELEGATED:
            return getattr(self.__dict__["latent"], name)
        raise AttributeError(name)

    @property
    def A(self):
        return self.latent.A

    @A.setter
    def A(self, value):
        self.latent.A = value

    @property
    def n_state(self):
        return self.latent.n_state

    @property
    def is_quasi_lpv(self):  # not delegated: velocity_at's guard reads it at every call
        return self.latent.is_quasi_lpv

    @property
    def latent_attractor(self):
        return self.latent.attractor

    def warp_slack(self):
        """The smallest step slack ``1 - rho_j |v_j| / bound`` (1.0 with no step)."""
        slack = self.warp.slack()
        return float(slack.min()) if slack.size else 1.0

    def _latent_alpha(self, z, alpha):
        return z if self.is_quasi_lpv else alpha

    def latent_alpha(self, alpha):
        """The latent system's scheduling vector: ``Phi(alpha)`` when alpha is the state."""
        return self.warp.transform(alpha) if self.is_quasi_lpv else alpha

    def log_weighted_densities(self, alpha):
        return self.latent.log_weighted_densities(self.latent_alpha(alpha))

    def log_density(self, alpha):
        return self.latent.log_density(self.latent_alpha(alpha))

    def log_activations(self, alpha):
        return self.latent.log_activations(self.latent_alpha(alpha))

    def activations(self, alpha):
        return self.latent.activations(self.latent_alpha(alpha))

    def velocity(self, state, alpha, chunk=16384):
        """``J_Phi(x)^{-1} f(Phi(x))`` at every row, in chunks."""
        out = np.empty_like(state, dtype=float)
        for start in range(0, state.shape[0], chunk):
            rows = slice(start, start + chunk)
            a = alpha[rows]
            _, out[rows] = self.warp.pull_back(
                state[rows], lambda z: self.latent.velocity(z, self._latent_alpha(z, a)))
        return out

    def velocity_at(self, state):
        """The velocity at one quasi-LPV state, without validation (control loops)."""
        return self.warp.pull_back_one(state, self.latent.velocity_at)[1]

    def lyapunov_value(self, state):
        """``V(x) = (Phi(x) - z*)^T P (Phi(x) - z*)`` of rows ``state``."""
        return lyapunov_value(self.warp.transform(state) - self.latent.attractor,
                              self.latent.lyapunov_matrix)

    def push_forward(self, state, velocity):
        """Latent states ``Phi(x)`` and velocities ``J_Phi(x) x_dot`` (the fit's data)."""
        return self.warp.push_forward(state, velocity)

    def log_abs_det_jacobian(self, state):
        """``log |det J_Phi(x)|`` of rows ``state`` (densities in ``x`` from ``z``)."""
        _, J = self.warp.transform_jacobian(state)
        return np.linalg.slogdet(J)[1]

    def fitted_arrays(self):
        """The estimator's ``*_`` attributes: the latent arrays, ``x*``, ``z*`` and the warp."""
        arrays = self.latent.fitted_arrays()
        arrays.update(attractor=self.attractor, latent_attractor=self.latent.attractor,
                      warp=self.warp)
        return arrays

    def to_dict(self):
        """The latent mixture block with the warp (``"warp"``) added."""
        out = self.latent.to_dict()
        out["warp"] = self.warp.to_dict()
        return out

    @classmethod
    def from_dict(cls, block, *, scheduling="state", output_1d=False):
        """Inverse of :meth:`to_dict` (the caller validates untrusted input)."""
        latent = MixturePolicy.from_dict(block, scheduling=scheduling, output_1d=output_1d)
        warp = block["warp"]
        if not isinstance(warp, TranslationWarp):
            warp = TranslationWarp.from_dict(warp, latent.n_state)
        return cls(latent, warp)
