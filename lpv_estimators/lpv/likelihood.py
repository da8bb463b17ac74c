"""The likelihood of a fitted :class:`~lpv_estimators.StableLPVRegressor` and its criteria.

``score_samples`` is eq. 3's ``log P([alpha; xi_dot] | xi)`` of each sample,
through the warp's change of variables where there is one; ``bic`` and
``aic`` count the model's free parameters (:mod:`~lpv_estimators._core.criteria`).
"""

from scipy.special import logsumexp
from sklearn.utils.validation import check_is_fitted

from .._core.criteria import aic, bic, lpv_mixture_parameters, lyapunov_parameters
from .._core.validation import check_velocities
from .em import LPVParams
from .joint_density import log_joint

__all__ = ["LPVLikelihoodMixin"]


class LPVLikelihoodMixin:
    """``score_samples``, ``bic`` and ``aic`` of a fitted LPV model (``policy_``)."""

    def _params(self):
        return LPVParams.from_policy(getattr(self.policy_, "latent", self.policy_))

    def _dynamics_data(self, X, y):
        check_is_fitted(self)
        state, alpha = self._state_alpha(X)
        return state, alpha, check_velocities(y, state)

    def score_samples(self, X, y):
        """Log-likelihood ``log P([alpha; xi_dot] | xi)`` of each sample (eq. 3).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            States (first ``n_state_`` columns) and scheduling parameters.
        y : array-like of shape (n_samples, n_state) or (n_samples,)
            Velocities.

        Returns
        -------
        ndarray of shape (n_samples,)
        """
        state, alpha, Y = self._dynamics_data(X, y)
        policy = self.policy_
        if not hasattr(policy, "warp"):
            return logsumexp(log_joint(alpha, state, Y, self._params()), axis=1)
        # densities of (alpha, x_dot) from those of the latent (alpha, J x_dot)
        z, u = policy.push_forward(state, Y)
        log_det = policy.log_abs_det_jacobian(state)
        latent = logsumexp(log_joint(policy.latent_alpha(alpha), z, u, self._params()), axis=1)
        return latent + log_det * (2 if policy.is_quasi_lpv else 1)

    def _n_parameters(self):
        C, n = self.A_.shape[:2]
        learned = 0 if self.attractor is not None else n
        learned_p = lyapunov_parameters(n) if getattr(
            self, "_lyapunov_form", self.lyapunov) in ("learned", "likelihood") else 0
        warp = getattr(self.policy_, "warp", None)
        warp_steps = 0 if warp is None else warp.n_steps * (2 * n + 1)
        return lpv_mixture_parameters(C, self.means_.shape[1], n) + learned + learned_p \
            + warp_steps

    def bic(self, X, y):
        """Bayesian information criterion (lower is better).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            States (first ``n_state_`` columns) and scheduling parameters.
        y : array-like of shape (n_samples, n_state) or (n_samples,)
            Velocities.

        Returns
        -------
        float
        """
        ll = self.score_samples(X, y)
        return bic(ll.sum(), len(ll), self._n_parameters())

    def aic(self, X, y):
        """Akaike information criterion (lower is better); parameters as :meth:`bic`.

        Returns
        -------
        float
        """
        return aic(self.score_samples(X, y).sum(), self._n_parameters())
