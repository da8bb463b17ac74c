"""What every mixture-of-stable-linear-systems model shares.

``xi_dot = -sum_c h_c(alpha) A_c (xi - xi*)`` (paper eq. 6), with
``h_c(alpha)`` the posterior of a Gaussian mixture over ``alpha``.
Subclasses set ``attractor_``, ``A_``, ``weights_``, ``means_``,
``covariances_`` and call :meth:`_finish_fit`.
"""

import numbers

import numpy as np
from sklearn.utils.validation import check_is_fitted, validate_data

from ._gaussian import cholesky_precisions, log_activations, log_gaussian, small_matmul
from ._rollout import integrate
from ._lyapunov import LyapunovConstraint
from ._validation import check_states, split_state_alpha

__all__ = ["MixtureDynamicsMixin"]


class MixtureDynamicsMixin:
    """Prediction, activations, rollouts and a fast path for control loops."""

    def _finish_fit(self, eps, y_1d, scheduling, lyapunov_matrix=None):
        """Certify stability in data units and precompute the fast path.

        The certificate is ``A_c^T P + P A_c >= eps P`` with ``P`` the
        ``lyapunov_matrix`` (None: the identity, ``A_c + A_c^T >= eps I``),
        stored as ``lyapunov_matrix_``.
        """
        n = self.A_.shape[1]
        self.lyapunov_matrix_ = np.eye(n) if lyapunov_matrix is None else np.array(
            lyapunov_matrix, dtype=float)
        self.A_, self.stability_margin_ = LyapunovConstraint(
            self.lyapunov_matrix_).certify(self.A_, eps)
        self._y_1d = y_1d
        self._scheduling = scheduling
        self.n_state_ = self.attractor_.shape[0]
        self._precisions_chol = cholesky_precisions(self.covariances_)
        log_det = np.sum(np.log(np.diagonal(self._precisions_chol, axis1=1, axis2=2)), 1)
        m = self.means_.shape[1]
        self._log_norm = np.log(self.weights_) + log_det - 0.5 * m * np.log(2 * np.pi)

    def _state_alpha(self, X):
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        return split_state_alpha(X, self.n_state_, self._scheduling)

    def _velocity(self, state, alpha, chunk=4096):
        """Eq. 6 evaluated in cache-sized chunks of rows."""
        out = np.empty_like(state)
        for start in range(0, state.shape[0], chunk):
            rows = slice(start, start + chunk)
            out[rows] = self._velocity_block(state[rows], alpha[rows])
        return out

    def _velocity_block(self, state, alpha):
        C, n = self.A_.shape[:2]
        log_p = log_gaussian(alpha, self.means_, self._precisions_chol)
        log_p += np.log(self.weights_)
        h = np.exp(log_p - log_p.max(axis=1, keepdims=True))
        h /= h.sum(axis=1, keepdims=True)
        # local[i, c] = A_c (x_i - x*) from one product with the stacked A_c
        local = small_matmul(state - self.attractor_, self.A_.reshape(C * n, n).T)
        return -np.einsum("ic,icj->ij", h, local.reshape(-1, C, n))

    def predict(self, X):
        """Expected velocity ``sum_c h_c(alpha) (-A_c (xi - xi*))`` (eq. 6).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            States (first ``n_state_`` columns) and scheduling parameters.

        Returns
        -------
        ndarray of shape (n_samples, n_state_), or (n_samples,) if fitted
        on a 1-D ``y``.
        """
        state, alpha = self._state_alpha(X)
        v = self._velocity(state, alpha)
        return v[:, 0] if self._y_1d else v

    def score(self, X, y, sample_weight=None):
        """Coefficient of determination R^2 of the predicted velocities.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : array-like of shape (n_samples, n_state) or (n_samples,)
            True velocities.
        sample_weight : array-like of shape (n_samples,), default=None

        Returns
        -------
        float
            R^2 averaged uniformly over the state dimensions.
        """
        from sklearn.metrics import r2_score

        return r2_score(y, self.predict(X), sample_weight=sample_weight)

    def predict_proba(self, X):
        """Activations ``h_c(alpha)`` of the components, shape (n_samples, C)."""
        _, alpha = self._state_alpha(X)
        return np.exp(log_activations(alpha, self.weights_, self.means_, self._precisions_chol))

    def velocity_at(self, state):
        """Velocity at one state without input validation (control loops).

        Parameters
        ----------
        state : ndarray of shape (n_state_,)
            A float64 state; only valid for quasi-LPV models (alpha = state).

        Returns
        -------
        ndarray of shape (n_state_,)
        """
        y = np.einsum("cj,cjk->ck", state - self.means_, self._precisions_chol)
        log_p = self._log_norm - 0.5 * np.einsum("ck,ck->c", y, y)
        h = np.exp(log_p - log_p.max())
        return -(h @ (self.A_ @ (state - self.attractor_))) / h.sum()

    def _check_quasi_lpv(self):
        check_is_fitted(self)
        if self.n_features_in_ != self.n_state_ or self._scheduling == "all":
            raise ValueError(
                "simulate needs a quasi-LPV model (alpha = state); this model "
                "was fitted with external scheduling parameters."
            )

    def simulate(self, x0, *, dt, n_steps, method="euler"):
        """Roll out the learned dynamics from one or many start states.

        Parameters
        ----------
        x0 : array-like of shape (n_state_,) or (n_starts, n_state_)
        dt : float
            Integration step, > 0.
        n_steps : int
            Number of steps.
        method : {"euler", "rk4"}, default="euler"

        Returns
        -------
        ndarray of shape (n_starts, n_steps + 1, n_state_)
        """
        self._check_quasi_lpv()
        x0 = check_states(x0, self.n_state_)
        dt, n_steps = check_rollout_args(dt, n_steps, method)

        def velocity(x):
            return self._velocity(x, x)

        return integrate(velocity, x0, dt=dt, n_steps=n_steps, method=method)


def check_rollout_args(dt, n_steps, method):
    """Validate the time step, the number of steps and the integrator."""
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not np.isfinite(dt) \
            or dt <= 0:
        raise ValueError(f"dt must be a positive finite float, got {dt!r}.")
    if isinstance(n_steps, bool) or not isinstance(n_steps, numbers.Integral) \
            or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative int, got {n_steps!r}.")
    if method not in ("euler", "rk4"):
        raise ValueError(f"method must be 'euler' or 'rk4', got {method!r}.")
    return float(dt), int(n_steps)
