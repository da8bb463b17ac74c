"""StableLPVRegressor: LPV-EM (paper section 2) as a scikit-learn estimator."""

import warnings
from dataclasses import replace
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils._param_validation import Interval, StrOptions

from .._core.base import (
    MixtureDynamicsMixin, drop_stationary, keep_state_on_failure, lyapunov_form_for,
    warn_if_underdetermined,
)
from .em import (
    ATTRACTOR_ESTIMATORS, ATTRACTOR_INITS, LYAPUNOV_FORMS, EMSettings,
)
from .heading import unheaded_attractor, unheaded_message
from .joint_density import e_step
from .mstep_blocks import dynamics_prior_for
from .._core.qp_backend import check_solver
from .._core.threads import fitting_on_one_thread
from .._core.units import Standardizer
from .._core.validation import (
    check_attractor, check_dynamics_data, check_sequence_ids, split_state_alpha,
)
from .likelihood import LPVLikelihoodMixin
from .runs import FitData, LPVEMRuns
from .warp_fit import sequence_bounds
from .warp_select import search_warps
from ..policy.warped import WarpedPolicy

__all__ = ["StableLPVRegressor"]


class StableLPVRegressor(LPVLikelihoodMixin, MixtureDynamicsMixin, RegressorMixin,
                         BaseEstimator):
    """Stable Gaussian-mixture LPV dynamical system learned by LPV-EM.

    Learns ``xi_dot = -sum_c h_c(alpha) A_c (xi - xi*)`` with
    ``A_c^T P + P A_c >= eps P`` for every component, so the quadratic
    Lyapunov function ``V(xi) = (xi - xi*)^T P (xi - xi*)`` decreases along
    every trajectory and the system converges globally to the attractor
    ``xi*``. The attractor is learned from the data (``attractor=None``) or
    fixed; ``P`` is learned together with it (``lyapunov="learned"``) or is
    the identity (``lyapunov="identity"``: ``A_c + A_c^T >= eps I``, the
    paper). Medina & Billard, CoRL 2017, section 2.

    Parameters
    ----------
    n_components : int, default=7
        Number of local linear systems C.
    attractor : array-like of shape (n_state,) or None, default=None
        None learns the attractor; an array fixes it (the inverse-dynamics
        M-step is then skipped).
    lyapunov : {"learned", "likelihood", "identity"}, default="learned"
        The Lyapunov function that certifies the model.
        ``"learned"``: ``V = (xi - xi*)^T P (xi - xi*)`` with a symmetric
        ``P >= I`` (``lambda_min(P) = 1``) learned in every M-step at the
        current attractor, by a convex problem that asks ``V`` to decrease
        along as much of the demonstrated paths as possible; the
        inverse-dynamics and forward steps are then solved under
        ``B_c^T P + P B_c >= eps_inv P`` and ``A_c^T P + P A_c >= eps P``, so
        rollouts can follow curved demonstrations. ``"likelihood"``: the same
        ``P`` to start with, then moved at every forward M-step by a
        line-searched step that makes the constrained local systems fit the
        data better (never worse: EM stays monotone); from 3-D on, where
        descent alone does not determine ``P``. ``"identity"``: ``P = I``,
        the paper's ``A_c + A_c^T >= eps I``: the Euclidean distance to the
        goal shrinks along every trajectory, so rollouts cut inside curved
        shapes. With fewer samples than ``P`` has entries a learned ``P`` is
        not determined by the data: such a fit keeps ``P = I`` and warns.
        The user guide's "The learned Lyapunov function" and "The likelihood
        refinement" say how each is solved.
    eps : float, default=0.05
        Stability margin: the smallest eigenvalue of ``A_c^T P + P A_c``
        relative to ``P`` (of ``A_c + A_c^T`` for the identity form; the decay
        rate of ``V``) in dimensionless units: time is measured in
        ``time_scale_ = position scale / velocity scale`` of the data (RMS
        spread of the states over RMS speed), so the fitted model is the same
        whether the data are in seconds or milliseconds, metres or millimetres.
        In the data's own time unit the margin is ``eps / time_scale_``.
        The paper uses 1e-6; that is certified too, but components on the
        boundary then converge so slowly that rollouts started far outside
        the data take very long to arrive; 0.05 trades a small velocity
        error for a slowest mode fast enough to bring far starts in.
    eps_inv : float, default=0.5
        Margin of ``A_c^{-1}`` in the inverse problem (eq. 12), in the same
        form, dimensionless; the paper's value.
    attractor_estimator : {"inverse-hetero", "inverse", "inverse-weighted", \
            "likelihood"}, default="inverse-hetero"
        How the M-step estimates the attractor (see the user guide).
        ``"inverse"``: eq. 12 as written (identity residual weights scaled by
        the component mass). ``"inverse-weighted"``: eq. 12 with each
        component's residuals weighted by its inverse-residual precision.
        ``"inverse-hetero"``: additionally a heteroscedastic inverse noise
        ``Cov(e_i | c) = s_i^2 Sigma_c`` with ``s_i^2 = (|xi_dot_i|^2 + 0.1)
        (|xi_i - xi*_old|^2 + 0.01)`` (dimensionless), frozen at the previous
        attractor so every step stays the convex eq. 12. ``"likelihood"``:
        eq. 12 once, then exact coordinate ascent of the forward likelihood.
        Once an inverse step moves the attractor by less than 1e-3 position
        scales, the attractor is kept (the inverse QP is skipped).
    attractor_init : {"sink", "mean"}, default="sink"
        Initial attractor. ``"mean"``: the mean state (the paper).
        ``"sink"``: the sample where the demonstrations end, i.e. whose
        neighbours' velocities point at it best (speed-weighted mean cosine).
    warp : None, "auto" or int, default="auto"
        A learned diffeomorphism ``z = Phi(x)`` around the LPV system, for
        demonstrations that move away from their goal on the way (loops),
        which no quadratic ``V`` in ``x`` can follow. ``Phi`` is a
        composition of locally weighted translations, each kept inside its
        invertibility bound; the LPV system is fitted on
        ``(Phi(x), J_Phi(x) x_dot)``, the policy is
        ``x_dot = J_Phi(x)^{-1} f(Phi(x))`` and it is certified by
        ``V(x) = (Phi(x) - z*)^T P (Phi(x) - z*)``. None: no warp, the
        paper's model. ``"auto"``: no warp and greedy warps of at most
        ``AUTO_WARP_STEPS = 24`` steps towards two target slopes and towards
        the demonstrations half straightened (for zig-zags), the best one
        refitted jointly and refined in rounds; the candidate whose
        rollouts from the demonstrations' starts follow them best is kept
        (among those whose velocities fit nearly as well as no warp's), and a
        warp only if the way it was made also follows held-out demonstrations
        better than no warp (by more than ``AUTO_HELDOUT_MARGIN``); where they
        refuse it, the same search runs with greedy warps of
        ``AUTO_FALLBACK_STEPS = 12`` steps, kept by the same
        rules if its rollouts also get home (within 1% of their start's
        distance to the attractor after two demonstration durations) from as
        many starts as no warp's.
        Where there is nothing to choose by or to warp,
        the identity warp is kept and ``warp_skipped_`` says why. An int: a
        greedy warp of at most that many steps, always kept. The user guide's
        "Warped policies" section has every step and constant
        (:mod:`~lpv_estimators.lpv.warp_select`). Requires the
        demonstrations' order: pass ``sequence_ids`` (without them a new
        demonstration is assumed wherever consecutive samples jump by more
        than 20 median steps).
    dynamics_prior : "auto" or float, default="auto"
        Weight of a Gaussian prior on every local system, centred on
        ``xi_dot = -(xi - xi*) / time_scale_`` (a decay at the data's own
        pace), as pseudo-samples: ``dynamics_prior`` times the component's
        count of samples, at unit distance (one position scale) along every
        axis. Where the demonstrations determine a direction it hardly
        moves the fit; where they leave one undetermined (a single
        demonstration says nothing of how motion off its path turns back) the
        constrained least squares would decay there at the bare margin
        ``eps``, and rollouts started off the data crawl home. The forward
        M-step is then the MAP estimate (the user guide's "The systems'
        prior"); ``0``: the paper's maximum-likelihood step. ``"auto"``: 0.003
        from 3-D states on, 0 in 1-D and 2-D (on 2-D LASA, whose
        demonstrations cover their plane, the prior did not help).
    reg_covar : float, default=1e-6
        Added to the diagonal of every covariance (dimensionless units).
    max_iter : int, default=100
    tol : float, default=1e-3
        Convergence threshold on the change of the mean log-likelihood per
        sample (dimensionless units), as in GaussianMixture.
    n_init : int, default=1
        Number of restarts; the best log-likelihood is kept.
    init_params : {"kmeans", "random"}, default="kmeans"
    solver : str, default="osqp"
        qpsolvers backend of the constrained M-steps; when it fails, the
        installed ones of ``osqp, clarabel, piqp, proxqp, highs, cvxopt, scs``
        are tried in that order (a solution counts when its residuals and
        duality gap are at most 1e-5).
    scheduling : {"auto", "state", "all"}, default="auto"
        Which columns of ``X`` are ``alpha`` (see the user guide).
    random_state : int, RandomState instance or None, default=None
    warm_start : bool, default=False
        Start from the previous fit's responsibilities (``n_init`` ignored).
    verbose : int, default=0
    n_jobs : int or None, default=None
        Restarts (``n_init > 1``), and ``warp="auto"``'s candidates and
        held-out folds, in parallel through joblib (the search's runs then
        run their restarts one after the other; for an int ``random_state``
        the model does not depend on ``n_jobs``); None or 1 runs them one
        after the other in the calling thread, also inside a search that
        joblib parallelizes (unlike scikit-learn's convention, None ignores
        the active joblib backend, which keeps the parallelism at one level:
        a search's fits on dask workers do not submit nested tasks).

    Attributes
    ----------
    attractor_ : ndarray of shape (n_state,)
    A_ : ndarray of shape (C, n_state, n_state)
    weights_ : ndarray of shape (C,)
    means_ : ndarray of shape (C, n_alpha)
    covariances_ : ndarray of shape (C, n_alpha, n_alpha)
    noise_covariances_ : ndarray of shape (C, n_state, n_state)
        ``Sigma_c`` of the velocity noise of each local system (eq. 3).
    inverse_covariances_ : ndarray of shape (C, n_state, n_state)
        Residual covariances of the inverse dynamics ``xi - xi* = A_c^{-1}
        xi_dot`` (eq. 5), which the attractor's estimate weighs the components by.
    lyapunov_matrix_ : ndarray of shape (n_state, n_state)
        ``P`` of the certificate, symmetric with ``lambda_min(P) >= 1`` (the
        identity for ``lyapunov="identity"``).
    warp_ : TranslationWarp
        Only with ``warp`` set: ``Phi`` in data units. ``A_``, ``means_``,
        ``covariances_`` and ``lyapunov_matrix_`` are then the latent
        system's (in ``z = Phi(x)``); ``attractor_`` is ``Phi^{-1}(z*)``.
    latent_attractor_ : ndarray of shape (n_state,)
        Only with ``warp`` set: ``z* = Phi(attractor_)``.
    warp_rollout_errors_ : ndarray of shape (1 + n_greedy + 2 * n_rounds,)
        Only with ``warp="auto"`` (quasi-LPV): the mean DTW (dimensionless)
        of the training rollouts of every candidate: no warp, the greedy
        warps, then two per joint or refinement round (the kept latent system
        under the new warp, LPV-EM refitted under it). Not set when the
        search was skipped (``warp_skipped_``). Where the smaller warps'
        search kept a warp, this and the next two are that search's.
    warp_velocity_errors_ : ndarray of the shape of ``warp_rollout_errors_``
        The RMS velocity error (dimensionless) of each candidate on the
        training samples; one above ``AUTO_MAX_VELOCITY_RATIO = 1.25`` times
        no warp's is not kept, however its rollouts follow.
    warp_heldout_errors_ : ndarray of shape (2,) or (3,), or None
        Where the training rollouts chose a warp by less than
        ``AUTO_HELDOUT_RATIO``: the mean held-out rollout DTW
        (``AUTO_HELDOUT_FOLDS = 3`` folds of demonstrations) without a warp,
        under the greedy warp remade on the other folds, and after a joint
        round where the chosen warp had one; the warp is kept only where one
        of its errors is the lower. None where the search whose warp was kept
        ran no check (a smaller warp kept by its training rollouts alone).
    warp_skipped_ : str or None
        Only with ``warp="auto"``: None when the warps were searched;
        otherwise why not (every demonstration shorter than
        ``AUTO_MIN_DEMO_SAMPLES = 10`` samples, too short for rollouts to
        choose by; external scheduling parameters; no greedy warp moves a
        sample), and the model is the plain fit under the identity warp.
    warp_slack_ : float
        Only with ``warp`` set: the smallest ``1 - rho_j |v_j| /
        (exp(1/2) / sqrt(2))`` over the warp's steps, always > 0 (each step
        invertible); 1.0 for a warp without steps.
    stability_margin_ : float
        ``time_scale_`` times ``min_c`` of the smallest generalized eigenvalue
        of ``(A_c^T P + P A_c, P)`` (``lambda_min(A_c + A_c^T)`` for the
        identity form): the certified margin, dimensionless, always ``>= eps``.
    time_scale_ : float
        The unit of the dimensionless time, RMS spread of the states / RMS
        speed, in the data's time unit.
    solver_info_ : dict
        What the QP solver did over the fit: ``solver`` (requested),
        ``n_calls`` (constrained least-squares problems), ``n_solves`` (QP
        solves), ``n_fallbacks`` (solves answered by another installed backend
        after the requested one failed), ``solvers_used`` (backend -> solves)
        and ``max_repair`` (largest eigenvalue shift of the exact certificate,
        dimensionless); with ``lyapunov="likelihood"``, ``n_lyapunov_steps``
        and ``n_lyapunov_refused`` (steps on ``P`` accepted and refused).
    converged_ : bool
        Whether the best run's lower bound changed by less than ``tol`` before
        ``max_iter`` iterations.
    n_iter_ : int
        EM iterations of the best run.
    lower_bound_ : float
        Mean per-sample log-likelihood of the best run (data units).
    lower_bounds_ : ndarray of shape (n_iter_,) or (n_iter_ + 1,)
        The best run's lower bound after every E-step (data units); the last
        entry is ``lower_bound_`` (one more than ``n_iter_`` when the run
        stopped at ``max_iter``). A fall by more than ``tol`` across an
        M-step that kept the attractor warns (one that moved it solves the
        inverse problem of eq. 12, not a step on the likelihood).
    n_features_in_ : int
        Columns of ``X`` (state columns, then scheduling columns).
    feature_names_in_ : ndarray of shape (n_features_in_,)
        Only when ``X`` has string column names.
    n_state_ : int
        State dimension, ``y.shape[1]`` (the first ``n_state_`` columns of ``X``).
    policy_ : MixturePolicy or WarpedPolicy
        The fitted policy that ``predict`` and ``simulate`` evaluate (its
        arrays are the attributes above; see :mod:`lpv_estimators.policy`).

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import StableLPVRegressor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(300, 2)) + [2.0, 1.0]
    >>> y = -(X - [2.0, 1.0]) + 0.01 * rng.standard_normal((300, 2))
    >>> model = StableLPVRegressor(n_components=2, random_state=0).fit(X, y)
    >>> np.round(model.attractor_, 2)
    array([2., 1.])
    >>> model.stability_margin_ >= model.eps
    True
    """

    # What a pose policy sets on the instances it fits as its parts (not parameters:
    # per-instance switches, thread-safe where a warnings filter is not): what the
    # attractor is called in the warning that LPV-EM's is not kept, whether pauses are
    # warned about, and whether the ConvergenceWarnings of the fit are issued.
    _attractor_label = "attractor"
    _warn_pauses = True
    _warn_convergence = True

    _parameter_constraints = {
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "attractor": [None, "array-like"],
        "lyapunov": [StrOptions(set(LYAPUNOV_FORMS))],
        "eps": [Interval(Real, 0, None, closed="neither")],
        "eps_inv": [Interval(Real, 0, None, closed="neither")],
        "attractor_estimator": [StrOptions(set(ATTRACTOR_ESTIMATORS))],
        "attractor_init": [StrOptions(set(ATTRACTOR_INITS))],
        "warp": [None, StrOptions({"auto"}), Interval(Integral, 0, None, closed="left")],
        "dynamics_prior": [StrOptions({"auto"}), Interval(Real, 0, None, closed="left")],
        "reg_covar": [Interval(Real, 0, None, closed="left")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="left")],
        "n_init": [Interval(Integral, 1, None, closed="left")],
        "init_params": [StrOptions({"kmeans", "random"})],
        "solver": [str],
        "scheduling": [StrOptions({"auto", "state", "all"})],
        "random_state": ["random_state"],
        "warm_start": ["boolean"],
        "verbose": ["verbose"],
        "n_jobs": [None, Integral],
    }

    def __init__(self, n_components=7, *, attractor=None, lyapunov="learned", eps=0.05,
                 eps_inv=0.5,
                 attractor_estimator="inverse-hetero", attractor_init="sink",
                 warp="auto", dynamics_prior="auto", reg_covar=1e-6, max_iter=100,
                 tol=1e-3, n_init=1, init_params="kmeans", solver="osqp",
                 scheduling="auto", random_state=None, warm_start=False, verbose=0,
                 n_jobs=None):
        self.n_components = n_components
        self.attractor = attractor
        self.lyapunov = lyapunov
        self.eps = eps
        self.eps_inv = eps_inv
        self.attractor_estimator = attractor_estimator
        self.attractor_init = attractor_init
        self.warp = warp
        self.dynamics_prior = dynamics_prior
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.tol = tol
        self.n_init = n_init
        self.init_params = init_params
        self.solver = solver
        self.scheduling = scheduling
        self.random_state = random_state
        self.warm_start = warm_start
        self.verbose = verbose
        self.n_jobs = n_jobs

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sequence_ids=None):
        """Fit the LPV system to states/scheduling ``X`` and velocities ``y``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The first ``y.shape[1]`` columns are the state; any further
            columns are scheduling parameters (see ``scheduling``).
        y : array-like of shape (n_samples, n_state) or (n_samples,)
            Velocities of the state.
        sequence_ids : array-like of shape (n_samples,), default=None
            Demonstration label of each sample (samples of a demonstration
            contiguous, in time order). Optional: when given, the last sample
            of every demonstration is a candidate for the attractor's start
            (``attractor_init="sink"``). Route it in cross-validation with
            ``set_fit_request(sequence_ids="groups")``.

        Returns
        -------
        self

        Notes
        -----
        Samples with (near) zero velocity, ``|y| <= 1e-3`` times the RMS
        speed, are left out with a warning: a stable system rests only at its
        attractor, so a pause in a demonstration would pull the attractor to
        it. Slow samples that are kept can pull it too: with ``attractor=None``,
        where the demonstrations head for the learned attractor less than half
        as directly as for their mean end
        (:func:`~lpv_estimators.lpv.heading.unheaded_attractor`), the model
        is fitted again with the mean end as its attractor, with a warning.
        A fit that fails (or is interrupted) leaves the estimator as it was.
        """
        previous = self.policy_ if self.__sklearn_is_fitted__() else None
        with keep_state_on_failure(self), fitting_on_one_thread():
            return self._fit(X, y, sequence_ids, previous)

    def _fit(self, X, y, sequence_ids, previous):
        data = self._fit_data(X, y, sequence_ids)
        runs = LPVEMRuns(self, data, previous)
        fits, choice, info = search_warps(self.warp, data, runs)
        unheaded = None if self.attractor is not None else unheaded_attractor(
            fits[choice], data.z, data.u, data.settings.demo_ends)
        if unheaded is not None:  # the demonstrations head elsewhere: their mean end
            end, learned, to_learned, to_end = unheaded
            distance = data.scaler.scale * np.linalg.norm(learned - end)
            warnings.warn(unheaded_message(distance, to_learned, to_end,
                                           self._attractor_label), UserWarning)
            data = replace(data, settings=replace(data.settings, fixed_attractor=end))
            fits, choice, info = search_warps(self.warp, data, runs)
        return self._publish_fit(data, fits, choice, info)

    def _fit_data(self, X, y, sequence_ids):
        """The checked data, dimensionless, and LPV-EM's settings (a :class:`~.runs.FitData`)."""
        check_solver(self.solver)
        X, Y, y_1d = check_dynamics_data(self, X, y, min_samples=2)
        check_sequence_ids(sequence_ids, X.shape[0])
        X, Y, sequence_ids = drop_stationary(X, Y, sequence_ids, max(2, self.n_components),
                                             warn=self._warn_pauses)
        _, starts = check_sequence_ids(sequence_ids, X.shape[0])
        if X.shape[0] < self.n_components:
            raise ValueError(
                f"n_samples={X.shape[0]} should be >= n_components={self.n_components}."
            )
        n_state = Y.shape[1]
        warn_if_underdetermined(X.shape[0], self.n_components, n_state)
        lyapunov = lyapunov_form_for(self.lyapunov, X.shape[0], n_state)
        state, alpha = split_state_alpha(X, n_state, self.scheduling)
        scaler = Standardizer(state, Y, alpha, alpha is state)
        z, u, a = scaler.transform(state, Y, alpha)
        fixed = None
        if self.attractor is not None:
            fixed = (check_attractor(self.attractor, n_state) - scaler.offset) / scaler.scale
        settings = EMSettings(
            eps=self.eps, eps_inv=self.eps_inv,
            reg_covar=self.reg_covar, solver=self.solver,
            dynamics_prior=dynamics_prior_for(self.dynamics_prior, n_state),
            attractor_estimator=self.attractor_estimator, fixed_attractor=fixed,
            attractor_init=self.attractor_init, lyapunov=lyapunov,
            demo_ends=None if sequence_ids is None else starts[1:] - 1,
        )
        bounds = [(a, b) for a, b in sequence_bounds(sequence_ids, z) if b - a >= 2]
        return FitData(n_features=X.shape[1], y_1d=y_1d, scaler=scaler, z=z, u=u, a=a,
                       settings=settings, bounds=bounds)

    def _publish_fit(self, data, fits, choice, info):
        """The kept fit as a policy in data units, certified and published."""
        best, warp = fits[choice]
        params, lower_bound = best.params, best.lower_bound
        z, u, scaler, quasi = data.z, data.u, data.scaler, data.quasi
        if len(fits) > 1:
            # "auto" keeps some systems under a warp other than their EM run's: the
            # bound at the kept parameters under the kept warp
            zw, uw = warp.push_forward(z, u)
            lower_bound = e_step(zw if quasi else data.a, zw, uw, params)[1]
        p = scaler.to_data_units(params)
        attractor = p.attractor
        if self.attractor is not None and (warp is None or not warp.n_steps):
            # exactly the fixed attractor (the units' round trip is off by rounding)
            attractor = np.array(check_attractor(self.attractor, z.shape[1]), dtype=float)
        policy = self._new_policy(
            dict(attractor=attractor, A=p.A, weights=p.weights, means=p.means,
                 covariances=p.covariances, lyapunov_matrix=p.lyapunov_matrix),
            data.y_1d, data.n_features, time_scale=scaler.time_scale,
            noise_covariances=p.noise_covariances, inverse_covariances=p.inverse_covariances,
        )
        # the bound in data units: the standardization's Jacobian, and the warp's
        # (the densities of alpha and x_dot both change with z = Phi(x) when quasi-LPV)
        to_data = -scaler.log_jacobian(z.shape[1])
        if warp is not None:
            policy = WarpedPolicy(policy, warp.in_units(scaler.offset, scaler.scale))
            if warp.n_steps:
                log_det = np.linalg.slogdet(warp.transform_jacobian(z)[1])[1]
                to_data += np.mean(log_det) * (2 if quasi else 1)
        self._lyapunov_form = data.settings.lyapunov  # "identity" where P cannot be learned
        return self._certify_and_publish(
            policy, data.n_features, lower_bound=lower_bound + to_data,
            lower_bounds=np.array(best.monitor.history) + to_data,
            n_iter=best.n_iter, converged=best.converged,
            solver_info=best.diagnostics.as_dict(), **info)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        # Only stable velocity fields y = -A (x - x*) with A + A^T > 0 can be
        # represented; generic regression targets score poorly by design.
        tags.regressor_tags.poor_score = True
        return tags
