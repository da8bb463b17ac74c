"""SEDSRegressor: the SEDS baseline (Khansari-Zadeh & Billard, IEEE T-RO 2011)."""

import warnings
from numbers import Integral, Real

import numpy as np
from scipy.optimize import BFGS, NonlinearConstraint, minimize
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from sklearn.utils._param_validation import Interval, StrOptions

from .._core.base import MixtureDynamicsMixin, drop_stationary, keep_state_on_failure
from .opt import (
    OBJECTIVES, SEDSSpec, constraint_violation, feasible_params, stability_constraints,
    stability_constraints_values, unpack,
)
from .._core.threads import fitting_on_one_thread, one_thread, sklearn_lock
from .._core.units import Standardizer
from .._core.validation import check_attractor, check_dynamics_data, check_sequence_ids

__all__ = ["SEDSRegressor"]

OPTIMIZERS = ("slsqp", "trust-constr")
# Largest eigenvalue violation (dimensionless) still repaired rather than
# rejected: beyond it the repaired model would not be the optimizer's.
_MAX_VIOLATION = 0.1
_GMM_MAX_ITER = 1000  # EM iterations of the initial joint GMM


class _QuietBFGS(BFGS):
    """scipy's BFGS, skipping an exactly zero gradient change without a warning.

    While no stability constraint is active their multipliers are zero, so
    the gradient of the constraints' Lagrangian term does not change between
    iterates; scipy then skips the update too, after a ``UserWarning``
    ("delta_grad == 0.0"). The result is the same; only the warning (which
    could only be hidden by changing the process-wide warnings filters) is
    gone.
    """

    def update(self, delta_x, delta_grad):
        if np.all(delta_grad == 0.0):
            return
        super().update(delta_x, delta_grad)


class SEDSRegressor(MixtureDynamicsMixin, RegressorMixin, BaseEstimator):
    """Stable Estimator of Dynamical Systems (SEDS), the paper's baseline.

    A Gaussian mixture over ``[xi; xi_dot]`` whose regression (GMR) is
    ``xi_dot = sum_k h_k(xi) A_k^seds (xi - xi*)`` with
    ``A_k^seds = Sigma_k^{xi_dot xi} (Sigma_k^{xi})^{-1}``, the velocity
    means tied to the position means (``mu_k^{xi_dot} = A_k^seds (mu_k^{xi}
    - xi*)``) and ``A_k^seds + A_k^seds^T`` negative definite, so the
    system converges globally to ``xi*`` (Khansari-Zadeh & Billard,
    "Learning Stable Nonlinear Dynamical Systems With Gaussian Mixture
    Models", IEEE T-RO 2011). The fitted model is exposed in the package's
    convention ``xi_dot = -sum_k h_k(xi) A_k (xi - xi*)``, i.e.
    ``A_ = -A^seds``, with ``A_k + A_k^T >= eps I``.

    The decision variables are those of the original: logits of the priors,
    position means, Cholesky factors of the full joint covariances and, with
    ``attractor=None`` (the paper's "SEDS variant"), the attractor itself,
    initialized at the mean of the states. The start point is an EM fit of a
    full-covariance GMM to ``[xi; xi_dot]``, made feasible; the constrained
    problem is solved by :func:`scipy.optimize.minimize` with analytic
    gradients of the objective and of the eigenvalue constraints. The fit is
    done in dimensionless units (one scale for the positions, one for the
    velocities), so it does not depend on the data's units.

    SEDS is quasi-LPV: ``X`` must hold exactly the state (``y.shape[1]``
    columns).

    Parameters
    ----------
    n_components : int, default=7
        Number of Gaussian components K.
    attractor : array-like of shape (n_state,) or None, default=None
        None learns the attractor as an extra decision variable; an array
        fixes it.
    objective : {"likelihood", "mse"}, default="likelihood"
        ``"likelihood"``: mean negative log-likelihood of the joint GMM;
        ``"mse"``: mean squared velocity error of the GMR.
    eps : float, default=1e-3
        Stability margin: ``A_k + A_k^T >= eps I`` in dimensionless units
        (time in ``time_scale_``, see StableLPVRegressor), so the fitted
        model does not depend on the data's units.
    max_iter : int, default=1000
        Maximum number of optimizer iterations.
    tol : float, default=1e-6
        Tolerance of the optimizer (``ftol`` of SLSQP, ``gtol`` and
        ``xtol`` of trust-constr), on the dimensionless objective.
    optimizer : {"slsqp", "trust-constr"}, default="slsqp"
        :func:`scipy.optimize.minimize` method. SLSQP is much faster on
        LASA-sized problems (see the benchmark); trust-constr is kept for
        comparison.
    reg_covar : float, default=1e-6
        Added to the diagonal of every joint covariance (dimensionless).
    random_state : int, RandomState instance or None, default=None
        Seeds the EM initialization.
    verbose : int, default=0

    Attributes
    ----------
    attractor_ : ndarray of shape (n_state,)
    A_ : ndarray of shape (K, n_state, n_state)
        ``-A_k^seds``, so ``xi_dot = -sum_k h_k A_k (xi - xi*)``.
    weights_ : ndarray of shape (K,)
    means_ : ndarray of shape (K, n_state)
        Position means.
    covariances_ : ndarray of shape (K, n_state, n_state)
        Position covariances (the activations' Gaussians).
    joint_means_ : ndarray of shape (K, 2 n_state)
        Means of ``[xi; xi_dot]`` (data units).
    joint_covariances_ : ndarray of shape (K, 2 n_state, 2 n_state)
    stability_margin_ : float
        ``time_scale_ * min_k lambda_min(A_k + A_k^T)``, always ``>= eps``.
    time_scale_ : float
        RMS spread of the states / RMS speed, in the data's time unit.
    max_repair_ : float
        Largest eigenvalue shift (dimensionless) needed to make the
        optimizer's solution satisfy the constraint exactly; 0 if the solver
        ended feasible. SEDS solvers often end slightly infeasible; the
        symmetric parts are then clipped (and the joint covariances rebuilt
        to match). A result that is not finite, worse than the start point
        or infeasible by more than 0.1 is discarded for the feasible start
        point, with a :class:`~sklearn.exceptions.ConvergenceWarning`.
    converged_ : bool
        Whether the optimizer reported success.
    n_iter_ : int
        Optimizer iterations.
    lower_bound_ : float
        Final objective in data units, oriented so that higher is better:
        the mean log-likelihood of the joint GMM (``"likelihood"``) or minus
        the mean squared velocity error (``"mse"``).
    objective_value_ : float
        The minimized dimensionless objective.
    n_features_in_ : int

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import SEDSRegressor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(200, 2)) + [2.0, 1.0]
    >>> y = -(X - [2.0, 1.0]) + 0.01 * rng.standard_normal((200, 2))
    >>> model = SEDSRegressor(n_components=1, attractor=[2.0, 1.0],
    ...                       random_state=0).fit(X, y)
    >>> np.round(-model.A_[0], 1) + 0.0
    array([[-1.,  0.],
           [ 0., -1.]])
    >>> model.stability_margin_ >= model.eps
    True
    """

    _parameter_constraints = {
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "attractor": [None, "array-like"],
        "objective": [StrOptions(set(OBJECTIVES))],
        "eps": [Interval(Real, 0, None, closed="neither")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="neither")],
        "optimizer": [StrOptions(set(OPTIMIZERS))],
        "reg_covar": [Interval(Real, 0, None, closed="neither")],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(self, n_components=7, *, attractor=None, objective="likelihood", eps=1e-3,
                 max_iter=1000, tol=1e-6, optimizer="slsqp", reg_covar=1e-6,
                 random_state=None, verbose=0):
        self.n_components = n_components
        self.attractor = attractor
        self.objective = objective
        self.eps = eps
        self.max_iter = max_iter
        self.tol = tol
        self.optimizer = optimizer
        self.reg_covar = reg_covar
        self.random_state = random_state
        self.verbose = verbose

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sequence_ids=None):
        """Fit SEDS to positions ``X`` and velocities ``y``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_state)
            Positions (the state; no scheduling columns).
        y : array-like of shape (n_samples, n_state) or (n_samples,)
            Velocities.
        sequence_ids : array-like of shape (n_samples,), default=None
            Demonstration label of each sample (contiguous, in time order).
            Optional: with the attractor unknown, the optimizer then starts
            from the mean of the demonstrations' last samples instead of the
            mean state. Route it with ``set_fit_request(sequence_ids="groups")``.

        Returns
        -------
        self

        Notes
        -----
        Samples with (near) zero velocity are left out with a warning, and a
        failed fit leaves the estimator as it was (see StableLPVRegressor.fit).
        """
        with keep_state_on_failure(self), fitting_on_one_thread():
            return self._fit(X, y, sequence_ids)

    def _fit(self, X, y, sequence_ids):
        X, Y, y_1d = check_dynamics_data(self, X, y, min_samples=2)
        check_sequence_ids(sequence_ids, X.shape[0])
        X, Y, sequence_ids = drop_stationary(X, Y, sequence_ids, max(2, self.n_components))
        _, starts = check_sequence_ids(sequence_ids, X.shape[0])
        n_state = Y.shape[1]
        if X.shape[1] != n_state:
            raise ValueError(
                f"SEDS is quasi-LPV: X must hold exactly the state ({n_state} columns, "
                f"y.shape[1]), got {X.shape[1]} columns. Use StableLPVRegressor for "
                "external scheduling parameters."
            )
        if X.shape[0] < self.n_components:
            raise ValueError(
                f"n_samples={X.shape[0]} should be >= n_components={self.n_components}."
            )
        scaler = Standardizer(X, Y, X, True)
        Z, U, _ = scaler.transform(X, Y, X)
        fixed = None
        if self.attractor is not None:
            fixed = (check_attractor(self.attractor, n_state) - scaler.offset) / scaler.scale
        eps_std = self.eps  # dimensionless (see Standardizer.time_scale)
        spec = SEDSSpec(self.n_components, n_state, float(self.reg_covar), eps_std, fixed)

        start = None if sequence_ids is None else Z[starts[1:] - 1].mean(axis=0)
        theta0 = self._initial_point(Z, U, spec, start)
        fun = OBJECTIVES[self.objective]
        f0 = fun(theta0, Z, U, spec)[0]
        with one_thread():  # tiny dense algebra: threads only add overhead
            theta, n_iter, converged, message = self._optimize(fun, theta0, Z, U, spec)
        f = _safe_value(fun, theta, Z, U, spec)
        violation = constraint_violation(theta, spec) if np.isfinite(f) else np.inf
        refused = _refusal(f, f0, violation)
        if refused:
            # scipy's own message may read "terminated successfully": say why it is refused
            warnings.warn(
                f"The SEDS optimizer's answer is not kept ({self.optimizer}: {message}): "
                f"{refused}; falling back to the feasible initialization.",
                ConvergenceWarning,
            )
            theta, f, converged = theta0, f0, False
        elif not converged:
            warnings.warn(
                f"The SEDS optimizer did not converge ({message}); try a larger max_iter "
                "or a larger tol.", ConvergenceWarning,
            )
        if self.verbose:
            print(f"SEDS ({self.optimizer}, {self.objective}): {n_iter} iterations, "
                  f"objective {f0:.5g} -> {f:.5g}, converged={converged}: {message}")

        # exact feasibility in dimensionless units: clip the symmetric parts
        p = unpack(theta, spec)
        theta, max_repair = feasible_params(p.weights, p.mu, p.Sigma, p.attractor, spec)
        objective_value = float(fun(theta, Z, U, spec)[0])
        if self.objective == "likelihood":
            lower_bound = -objective_value - n_state * np.log(scaler.scale * scaler.vscale)
        else:
            lower_bound = -objective_value * scaler.vscale ** 2
        return self._certify_and_publish(self._policy(unpack(theta, spec), scaler, y_1d),
                                         X.shape[1], max_repair=max_repair,
                                         objective_value=objective_value,
                                         lower_bound=lower_bound, n_iter=int(n_iter),
                                         converged=bool(converged))

    def _initial_point(self, Z, U, spec, start=None):
        """EM on the joint data, velocity means tied, then made feasible."""
        # max_iter: EM converges within 100 iterations on 727 of 728 LASA fits
        # measured (26 shapes, C up to 25), all within 1000; the estimator's own
        # warnings say how the fit went, so GaussianMixture's would be noise
        # (and filtering it would change the process-wide warnings filters)
        gmm = GaussianMixture(
            self.n_components, covariance_type="full", reg_covar=spec.reg_covar,
            random_state=self.random_state, max_iter=_GMM_MAX_ITER,
        )
        with one_thread(), sklearn_lock():
            gmm.fit(np.hstack([Z, U]))
        d = spec.n_state
        if spec.fixed_attractor is not None:
            attractor = spec.fixed_attractor
        else:  # the demonstrations' mean end, else the mean state (the origin)
            attractor = np.zeros(d) if start is None else start
        # the states are centered: their mean is the origin of the dimensionless units
        theta0, _ = feasible_params(gmm.weights_, gmm.means_[:, :d], gmm.covariances_,
                                    attractor, spec, velocity_means=gmm.means_[:, d:])
        return theta0

    def _optimize(self, fun, theta0, Z, U, spec):
        def objective(t):
            try:
                return fun(t, Z, U, spec)
            except (ValueError, np.linalg.LinAlgError):  # singular covariance
                return np.inf, np.zeros_like(t)

        if self.optimizer == "slsqp":
            cons = {
                "type": "ineq",
                "fun": lambda t: stability_constraints_values(t, spec),
                "jac": lambda t: stability_constraints(t, spec)[1],
            }
            res = minimize(objective, theta0, jac=True, method="SLSQP", constraints=[cons],
                           options={"maxiter": self.max_iter, "ftol": self.tol})
            return res.x, res.nit, bool(res.success), res.message
        cons = NonlinearConstraint(
            lambda t: stability_constraints_values(t, spec), 0.0, np.inf,
            jac=lambda t: stability_constraints(t, spec)[1], hess=_QuietBFGS(),
        )
        res = minimize(objective, theta0, jac=True, hess=_QuietBFGS(), method="trust-constr",
                       constraints=[cons],
                       options={"maxiter": self.max_iter, "gtol": self.tol,
                                "xtol": self.tol, "verbose": 0})
        return res.x, res.nit, res.status in (1, 2), res.message

    def _policy(self, p, scaler, y_1d):
        """The fitted policy in data units."""
        d = p.mu.shape[1]
        s, vs = scaler.scale, scaler.vscale
        means = scaler.offset + s * p.mu
        block = np.block([[np.full((d, d), s * s), np.full((d, d), s * vs)],
                          [np.full((d, d), s * vs), np.full((d, d), vs * vs)]])
        return self._new_policy(
            dict(attractor=scaler.offset + s * p.attractor, A=-p.A / scaler.time_scale,
                 weights=p.weights, means=means, covariances=p.Sigma[:, :d, :d] * s ** 2),
            y_1d, d, time_scale=scaler.time_scale,
            joint_means=np.hstack([means, vs * p.joint_means[:, d:]]),
            joint_covariances=p.Sigma * block,
        )

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        # Only stable velocity fields of the state itself can be represented.
        tags.regressor_tags.poor_score = True
        return tags


def _refusal(value, initial, violation):
    """Why the optimizer's answer is not kept ('' when it is): a non-finite objective, one
    above the feasible initialization's, or a constraint violation above ``_MAX_VIOLATION``."""
    if not np.isfinite(value):
        return "its objective is not finite"
    if value > initial + 1e-12:
        return f"its objective {value:.4g} is above the initialization's {initial:.4g}"
    if violation > _MAX_VIOLATION:
        return (f"it violates the stability constraints by {violation:.3g} "
                f"(more than {_MAX_VIOLATION:g})")
    return ""


def _safe_value(fun, theta, Z, U, spec):
    try:
        if not np.all(np.isfinite(theta)):
            return np.inf
        return float(fun(theta, Z, U, spec)[0])
    except (ValueError, np.linalg.LinAlgError):
        return np.inf
