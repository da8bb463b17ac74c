"""What every mixture-of-stable-linear-systems model shares.

``xi_dot = -sum_c h_c(alpha) A_c (xi - xi*)`` (paper eq. 6), evaluated by the
fitted :class:`~lpv_estimators.policy.fitted.MixturePolicy` in ``policy_``. A
subclass fits into local variables and ends with ``_certify_and_publish``,
which certifies the policy and sets every fitted attribute at once (so a fit that
fails half-way leaves the previous model, or an unfitted estimator, intact).
"""

import numbers
import warnings
from contextlib import contextmanager

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ..policy.fitted import MixturePolicy, scheduling_mode
from ..policy.rollout import check_step, integrate, max_stable_step, raise_if_diverged
from ..policy.sequence import STALL_RATE
from .threads import sklearn_lock
from .units import STATIONARY_SPEED  # samples slower than this x the RMS speed rest
from .validation import check_features, check_states

__all__ = [
    "FittedPolicyMixin", "InconsistentVersionWarning", "MixtureDynamicsMixin",
    "drop_stationary", "keep_state_on_failure", "moving_samples",
]


class InconsistentVersionWarning(UserWarning):
    """An estimator pickled by another version of lpv-estimators was loaded."""


def _package_version():
    from .. import __version__

    return __version__


@contextmanager
def keep_state_on_failure(estimator):
    """Undo what input validation set on ``estimator`` if the fit then fails.

    Every fitted attribute is published at the end of a fit; only
    ``validate_data`` writes earlier (``n_features_in_``,
    ``feature_names_in_``). A fit that raises (or is interrupted) restores
    them, so the estimator stays as it was: fitted with its previous model,
    or unfitted. With ``reg_covar=0`` (allowed, as in scikit-learn's mixtures)
    a numerical failure of the solvers is raised as a ``ValueError`` that says so.
    """
    names = ("n_features_in_", "feature_names_in_")
    saved = {k: estimator.__dict__[k] for k in names if k in estimator.__dict__}
    try:
        yield
    except BaseException as exc:
        for k in names:
            estimator.__dict__.pop(k, None)
        estimator.__dict__.update(saved)
        if getattr(estimator, "reg_covar", None) == 0 and isinstance(
                exc, (np.linalg.LinAlgError, RuntimeError)):
            raise ValueError(
                f"The fit failed with reg_covar=0 ({type(exc).__name__}: {exc}): without a "
                "ridge on the covariances a degenerate component breaks the M-steps; use a "
                "positive reg_covar (the default is 1e-6).") from exc
        raise


def moving_samples(Y):
    """Rows of velocities ``Y`` that move: ``|y| > STATIONARY_SPEED`` x the RMS speed."""
    speed = np.linalg.norm(Y, axis=1)
    return speed > STATIONARY_SPEED * np.sqrt(np.mean(speed ** 2))


def drop_stationary(X, Y, sequence_ids, min_samples, warn=True):
    """Leave out samples that do not move (pauses in a demonstration).

    A sample with ``|xi_dot| <= 1e-3 * RMS speed`` says only that the state
    is at rest; a stable time-invariant system rests only at its attractor, so
    a pause in the middle of a demonstration would pull the attractor
    estimate to it. Such samples are dropped, with a warning where ``warn``
    (a pose policy's parts do not warn: a pause of one part is motion of the
    other, and the pose policy warns about the pauses of both).
    """
    if not np.any(np.linalg.norm(Y, axis=1) > 0):
        raise ValueError("Every velocity in y is zero: there is no motion to learn.")
    moving = moving_samples(Y)
    if moving.all():
        return X, Y, sequence_ids
    n_drop = int((~moving).sum())
    if moving.sum() < min_samples:
        raise ValueError(
            f"Only {int(moving.sum())} of {len(Y)} samples move (|y| > {STATIONARY_SPEED} x "
            f"RMS speed); at least {min_samples} are needed.")
    if warn:
        warnings.warn(
            f"{n_drop} of {len(Y)} samples have (near) zero velocity (pauses) and were left "
            "out of the fit: a stable dynamical system rests only at its attractor.",
            UserWarning,
        )
    ids = None if sequence_ids is None else np.asarray(sequence_ids)[moving]
    return X[moving], Y[moving], ids


def warn_if_underdetermined(n_samples, n_components, n_state):
    """Warn when the velocities cannot determine the components' dynamics.

    ``n_samples`` velocities give ``n_samples * n_state`` equations for the
    ``n_components * n_state**2`` entries of the matrices ``A_c``: with fewer,
    the fit is the certified regularized solution of an underdetermined
    problem, not a model the data support.
    """
    n_equations, n_parameters = n_samples * n_state, n_components * n_state ** 2
    if n_equations < n_parameters:
        warnings.warn(
            f"{n_samples} samples of a {n_state}-D state give {n_equations} velocity "
            f"equations for the {n_parameters} entries of {n_components} dynamics "
            f"matrices: the data cannot determine the model. Use fewer components "
            "(n_components) or more demonstrations.", UserWarning)


def lyapunov_form_for(lyapunov, n_samples, n_state):
    """The Lyapunov form a fit uses: ``"identity"`` where the samples cannot determine ``P``.

    A learned ``P`` has ``n_state (n_state + 1) / 2`` entries; with fewer
    samples than that the P-step's optimum is set by its ridge alone, and the
    attractor and ``P`` refitted in turn never settle: EM runs to
    ``max_iter`` where the identity form converges in a few iterations.
    Such fits keep ``P = I``, with a warning.
    """
    n_entries = n_state * (n_state + 1) // 2
    if lyapunov in ("learned", "likelihood") and n_state > 1 and n_samples < n_entries:
        warnings.warn(
            f"{n_samples} samples cannot determine the {n_entries} entries of a learned "
            f"{n_state}-D Lyapunov matrix: fitting with lyapunov_matrix_ = I (the "
            "identity form).", UserWarning)
        return "identity"
    return lyapunov


class FittedPolicyMixin:
    """Publishing a fitted policy: ``policy_`` and its arrays as ``*_`` attributes."""

    def __sklearn_is_fitted__(self):
        return hasattr(self, "policy_")

    def _check_quasi_lpv(self):
        check_is_fitted(self)
        if not self.policy_.is_quasi_lpv:
            raise ValueError(
                "simulate needs a quasi-LPV model (alpha = state); this model "
                "was fitted with external scheduling parameters."
            )

    def __getstate__(self):
        state = super().__getstate__()
        state["_lpv_estimators_version"] = _package_version()
        return state

    def __setstate__(self, state):
        version = state.pop("_lpv_estimators_version", "pre-0.2")
        if version != _package_version():
            warnings.warn(
                f"Trying to unpickle {type(self).__name__} from lpv-estimators version "
                f"{version} when using version {_package_version()}. This might lead "
                "to breaking code or invalid results. Use at your own risk.",
                InconsistentVersionWarning, stacklevel=2)
        super().__setstate__(state)

    def _publish(self, policy, n_features_in, **fit_info):
        """Verify ``policy``'s certificate for ``eps`` and set every fitted attribute.

        ``policy_``, the policy's arrays as the ``*_`` attributes (the same
        arrays, see ``fitted_arrays``), ``stability_margin_``, ``n_state_``,
        ``n_features_in_`` and every ``fit_info`` item as ``<name>_`` are set
        together, after the check, so a failure changes nothing.
        """
        margin = policy.margin()
        if not margin >= self.eps:  # also catches NaN
            raise ValueError(
                f"The policy's A matrices violate A^T P + P A >= (eps / time_scale) P "
                f"(dimensionless margin {margin:.6g} < eps={self.eps}); nothing is "
                "repaired."
            )
        warp_slack = policy.warp_slack() if hasattr(policy, "warp") else None
        if warp_slack is not None and not warp_slack > 0:
            raise ValueError(
                f"A warp step violates its invertibility bound rho |v| < exp(1/2) / sqrt(2) "
                f"(smallest slack {warp_slack:.6g}); nothing is repaired.")
        if warp_slack is not None:
            fit_info = {**fit_info, "warp_slack": warp_slack}
        for name, value in {**fit_info, **policy.fitted_arrays()}.items():
            setattr(self, name + "_", value)
        self.policy_ = policy
        self.time_scale_ = policy.time_scale
        self.stability_margin_ = margin
        self.n_state_ = policy.n_state
        self.n_features_in_ = n_features_in
        return self

    @classmethod
    def from_policy(cls, policy, *, params=None, n_features_in=None, **fit_info):
        """A fitted estimator that evaluates ``policy`` (e.g. one read from a file).

        Parameters
        ----------
        policy : MixturePolicy or SequencePolicy
            Its certificate ``A_c^T P + P A_c >= eps P`` is checked for the
            estimator's ``eps`` (``ValueError`` otherwise; nothing is repaired).
        params : dict, optional
            Hyperparameters of the estimator.
        n_features_in : int, optional
            Width of ``X`` (default: the state dimension).
        **fit_info
            Fit diagnostics stored as ``<name>_`` (e.g. ``lower_bound``).

        Returns
        -------
        estimator
        """
        model = cls(**(params or {}))
        return model._publish(policy, policy.n_state if n_features_in is None
                              else n_features_in, **fit_info)


class MixtureDynamicsMixin(FittedPolicyMixin):
    """Prediction, activations, rollouts and a fast path for control loops."""

    def _certify_and_publish(self, policy, n_features_in, **fit_info):
        """Repair rounding of the certificate in data units, then publish.

        The margin is certified with a cushion of 1e-12 (relative) in data
        units, so that multiplied back by ``time_scale`` it stays ``>= eps``
        (without it a margin repaired to exactly ``eps / time_scale`` could
        round to just below ``eps`` and the fit would be refused), and above
        the rounding of its own check (see ``certify_beyond_rounding``).
        """
        policy.A, _ = policy.constraint.certify_beyond_rounding(
            policy.A, self.eps * (1 + 1e-12) / policy.time_scale)
        return self._publish(policy, n_features_in, **fit_info)

    def _new_policy(self, params, y_1d, n_features, time_scale, **optional):
        """A :class:`MixturePolicy` of this estimator's scheduling mode."""
        n_state = params["attractor"].shape[0]
        scheduling = scheduling_mode(getattr(self, "scheduling", "state"), n_features,
                                     n_state)
        return MixturePolicy(**params, scheduling=scheduling, output_1d=y_1d,
                             time_scale=time_scale, **optional)

    def _state_alpha(self, X):
        check_is_fitted(self)
        return self.policy_.split(check_features(self, X))

    def predict(self, X):
        """Expected velocity ``sum_c h_c(alpha) (-A_c (xi - xi*))`` (eq. 6).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            States (first ``n_state_`` columns) and scheduling parameters.

        Returns
        -------
        velocities : ndarray of shape (n_samples, n_state_) or (n_samples,)
            Expected velocities; 1-D when the model was fitted on a 1-D ``y``.
        """
        state, alpha = self._state_alpha(X)
        v = self.policy_.velocity(state, alpha)
        return v[:, 0] if self.policy_.output_1d else v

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

        y_pred = self.predict(X)
        with sklearn_lock():
            return r2_score(y, y_pred, sample_weight=sample_weight)

    def predict_proba(self, X):
        """Activations ``h_c(alpha)`` of the components (paper eq. 6).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            States (first ``n_state_`` columns) and scheduling parameters.

        Returns
        -------
        ndarray of shape (n_samples, n_components)
            Rows sum to one.
        """
        _, alpha = self._state_alpha(X)
        return np.exp(self.policy_.log_activations(alpha))

    def velocity_at(self, state):
        """Velocity at one state, with only the checks a control loop can afford.

        Parameters
        ----------
        state : array-like of shape (n_state_,)
            One state; only valid for quasi-LPV models (alpha = state). Use
            :meth:`predict` for many states.

        Returns
        -------
        ndarray of shape (n_state_,)

        Raises
        ------
        NotFittedError
            Before ``fit``.
        ValueError
            For a model with external scheduling parameters (its velocity
            depends on more than the state), a ``state`` of another shape, or
            one with NaN or infinity.
        """
        policy = getattr(self, "policy_", None)
        if policy is None:
            check_is_fitted(self)  # raises NotFittedError (kept off the fast path)
        if not policy.is_quasi_lpv:
            raise ValueError("velocity_at needs a quasi-LPV model (alpha = state); use "
                             "predict for a model with scheduling parameters.")
        state = np.asarray(state, dtype=float)
        if state.shape != (policy.n_state,):
            raise ValueError(f"velocity_at takes one state of shape ({policy.n_state},), got "
                             f"an array of shape {state.shape}; use predict for many states.")
        if not np.isfinite(state).all():
            raise ValueError("state contains NaN or infinity.")
        return policy.velocity_at(state)


    def simulate(self, x0, *, dt=None, n_steps=None, method="euler"):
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

        Notes
        -----
        A ``dt`` above the largest stable step of the integrator for the
        local systems (:meth:`max_stable_step`) gives a warning, and a rollout
        that then diverges (non-finite states, or states 1000 times farther
        from the attractor than the starts) raises ``ValueError``, for Euler
        and RK4 alike; so does a rollout too large to allocate (stating its
        size). The cost is
        linear in ``n_steps * n_starts``, and many starts share one step's
        work, so simulate the starts of interest in one call.
        """
        dt, n_steps = check_rollout_args(dt, n_steps, method, type(self).__name__)
        self._check_quasi_lpv()
        x0 = check_states(x0, self.n_state_)
        dt_max = self.max_stable_step(method)
        check_step(dt, dt_max, method)

        def velocity(x):
            return self.policy_.velocity(x, x)

        with np.errstate(all="ignore"):  # a divergence raises below
            paths = integrate(velocity, x0, dt=dt, n_steps=n_steps, method=method)
        return raise_if_diverged(paths, dt, dt_max, self.attractor_[None])

    def max_stable_step(self, method="euler"):
        """The ``dt`` above which ``simulate``'s integrator is unstable.

        For the fastest local system: ``2 / rho`` for Euler, ``2.785 / rho``
        for RK4, with ``rho`` the largest eigenvalue modulus of the ``A_c``.

        Parameters
        ----------
        method : {"euler", "rk4"}, default="euler"

        Returns
        -------
        float
        """
        check_is_fitted(self)
        return max_stable_step(self.A_, method)


def check_rollout_args(dt, n_steps, method, owner="simulate"):
    """Validate the time step, the number of steps and the integrator."""
    for name, value, example in (("dt", dt, "dt=0.01, the time step"),
                                 ("n_steps", n_steps, "n_steps=1000")):
        if value is None:
            raise TypeError(f"{owner}.simulate() needs the keyword argument {name!r} "
                            f"(e.g. {example}).")
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not np.isfinite(dt) \
            or dt <= 0:
        raise ValueError(f"dt must be a positive finite float, got {dt!r}.")
    if isinstance(n_steps, bool) or not isinstance(n_steps, numbers.Integral) \
            or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative int, got {n_steps!r}.")
    if method not in ("euler", "rk4"):
        raise ValueError(f"method must be 'euler' or 'rk4', got {method!r}.")
    return float(dt), int(n_steps)


def check_hand_over_args(switch_tol, min_rate, eps_corr):
    """Validate a sequence rollout's ``switch_tol`` and ``min_rate``; returns ``min_rate``.

    ``min_rate=None`` means ``STALL_RATE * eps_corr``.
    """
    if not (0 < switch_tol < 1):
        raise ValueError(f"switch_tol must be in (0, 1), got {switch_tol!r}.")
    min_rate = STALL_RATE * eps_corr if min_rate is None else float(min_rate)
    if not (np.isfinite(min_rate) and min_rate >= 0):
        raise ValueError(f"min_rate must be a non-negative float, got {min_rate!r}.")
    return min_rate
