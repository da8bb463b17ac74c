"""StableLPVRegressor: LPV-EM (paper section 2) as a scikit-learn estimator."""

import functools
import warnings
from dataclasses import dataclass, replace
from numbers import Integral, Real

import numpy as np
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from .._core.base import (
    MixtureDynamicsMixin, drop_stationary, keep_state_on_failure, lyapunov_form_for,
    warn_if_underdetermined,
)
from .._core.em import best_of_restarts, kmeans_labels, warn_about_run
from .em import (
    ATTRACTOR_ESTIMATORS, ATTRACTOR_INITS, LYAPUNOV_FORMS, EMSettings, LPVParams, fit_lpv_em,
)
from .joint_density import e_step, log_joint
from .sink import initial_attractor
from .._core.stable_qp import check_solver
from .._core.units import Standardizer
from .._core.validation import (
    check_attractor, check_dynamics_data, check_sequence_ids, check_velocities, split_state_alpha,
)
from ..policy.warp import TranslationWarp
from .warp_fit import fit_translation_warp, monotone_targets, sequence_bounds
from .warp_select import (  # noqa: F401  (the AUTO_* constants: also this module's names)
    AUTO_HELDOUT_FOLDS, AUTO_HELDOUT_RATIO, AUTO_JOINT_ROUNDS, AUTO_MAX_STATE_DIM,
    AUTO_MAX_VELOCITY_RATIO, AUTO_MIN_DEMO_SAMPLES, AUTO_MIN_PATH_AGREEMENT,
    AUTO_REFINE_ROUNDS, AUTO_REFINE_STEPS, AUTO_WARP_SLOPES, AUTO_WARP_STEPS, choose_warp,
    posterior, search_skipped,
)
from ..policy.warped import WarpedPolicy

__all__ = ["StableLPVRegressor"]

class StableLPVRegressor(MixtureDynamicsMixin, RegressorMixin, BaseEstimator):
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
        along as much of the demonstrated paths as possible (see the user
        guide); the inverse-dynamics and forward steps are then solved under
        ``B_c^T P + P B_c >= eps_inv P`` and ``A_c^T P + P A_c >= eps P``.
        Rollouts can then follow curved demonstrations, which the identity
        form cannot (see the results page, "Learned quadratic Lyapunov
        function"). ``"likelihood"``: the same ``P`` to start with, then
        moved at every forward M-step by a line-searched step that makes the
        constrained local systems fit the data better (never worse: EM stays
        monotone), until the constraints cost less than 0.1% of the
        velocities' variance. Descent of the demonstrations does not
        determine ``P`` from 3-D on; the refinement lets the local systems
        reach what unconstrained ones fit under the same gates, and brings
        more rollouts of real robot demonstrations home; on the 2-D LASA
        shapes it fits velocities better but its rollouts are not closer
        (the user guide's "The likelihood refinement"). ``"identity"``: ``P = I``, the
        paper's ``A_c + A_c^T >= eps I``; the Euclidean distance to the goal
        then shrinks monotonically along every trajectory, so rollouts cut
        inside curved shapes. With fewer samples than ``P`` has entries
        (``n_state (n_state + 1) / 2``) a learned ``P`` is not determined by
        the data: such a fit keeps ``P = I`` and warns.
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
        scales, the attractor is kept for the remaining iterations (the
        inverse QP is skipped, which shortens the fit without changing its
        accuracy).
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
        ``(Phi(x), J_Phi(x) x_dot)`` and the policy is
        ``x_dot = J_Phi(x)^{-1} f(Phi(x))``, certified by
        ``V(x) = (Phi(x) - z*)^T P (Phi(x) - z*)`` (see the user guide).
        ``Phi`` moves every demonstrated sample along its ray from the
        initial attractor to the smallest distance profile that approaches
        the goal all the way (nothing moves where a demonstration already
        approaches), fitted greedily, one step at a time. None: no warp
        (``Phi`` the identity: the plain LPV system). ``"auto"``: no warp and warps of
        at most ``AUTO_WARP_STEPS = 24`` steps for two target slopes are
        fitted; the better of the two warps then has all its steps refitted
        together (``AUTO_JOINT_ROUNDS = 1`` round: the policy's velocities
        matched through the warp by Gauss-Newton with the latent system
        fixed, then LPV-EM under the result; :mod:`~lpv_estimators.lpv.warp_joint`),
        and the model whose rollouts from the demonstrations' starts follow
        them best is kept (of those whose velocities on the samples err by
        at most ``AUTO_MAX_VELOCITY_RATIO = 1.25`` times the plain fit's);
        then, in up to ``AUTO_REFINE_ROUNDS = 3`` rounds of at most
        ``AUTO_REFINE_STEPS = 12`` steps, the kept warp is extended by steps
        that bring the demonstrations onto the kept system's own flow; a
        round is kept when it lowers the rollout error, with the kept system
        or with LPV-EM refitted under the extended warp (from the kept
        system's responsibilities), whichever follows better
        (``warp_rollout_errors_``; the latent attractor moves with the added
        steps, so ``x*`` stays where it was). Unless its training rollouts
        err less than half as much as without a warp
        (``AUTO_HELDOUT_RATIO``), a warp so chosen is kept only if the way it
        was made, repeated without some demonstrations, follows those
        demonstrations better than no warp (``warp_heldout_errors_``;
        choosing on the training rollouts alone can prefer a warp that does
        not generalize); a jointly fitted warp whose greedy start does
        better held out gives way to that start. Where there is nothing to
        choose by (external scheduling parameters, recordings too short for
        rollouts) or nothing to warp (demonstrations that approach the goal
        already), the identity warp is kept and ``warp_skipped_`` says why.
        An int: a warp of at most that many steps, always kept (0 is the
        identity warp); with external scheduling, the slope-0.05 greedy warp.
        None is the paper's model. Requires the
        demonstrations' order: pass ``sequence_ids`` (without them a new
        demonstration is assumed wherever consecutive samples jump by more
        than 20 median steps).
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
        Restarts (``n_init > 1``) in parallel through joblib; None or 1 runs
        them one after the other in the calling thread, also inside a search
        that joblib parallelizes (unlike scikit-learn's convention, None
        ignores the active joblib backend, which keeps the parallelism at one
        level: a search's fits on dask workers do not submit nested tasks).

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
        of the training rollouts without a warp, with the greedy warps (the
        two slopes', less one that moves no sample),
        then of the joint round's two candidates (the latent system under
        the jointly fitted warp, LPV-EM refitted under it; absent where the
        joint fit gained nothing) and of every refinement round's two; the
        smallest of those whose velocities fit (``warp_velocity_errors_``)
        is the model's, unless held-out demonstrations reject it
        (``warp_heldout_errors_``). Not set when the search was skipped
        (``warp_skipped_``).
    warp_velocity_errors_ : ndarray of the shape of ``warp_rollout_errors_``
        Set with it: the RMS velocity error (dimensionless) of each
        candidate on the training samples; a candidate above
        ``AUTO_MAX_VELOCITY_RATIO = 1.25`` times the first's (no warp) is
        not kept, however its rollouts follow (a warp fitted to noise).
    warp_heldout_errors_ : ndarray of shape (2,) or (3,), or None
        Set with ``warp_rollout_errors_``: where the training rollouts chose
        a warp (by less than ``AUTO_HELDOUT_RATIO``), the mean DTW
        (dimensionless) of rollouts on held-out demonstrations of LPV-EM
        fitted on the others (``AUTO_HELDOUT_FOLDS = 3`` folds) without a
        warp, under the greedy warp of the chosen warp's slope refitted on
        them, and (where the chosen warp was fitted jointly) after a joint
        round; the warp is kept only where one of its errors is the lower.
        None where the training rollouts chose no warp or a warp by more
        than that margin, or (the training choice kept) with a single
        demonstration or folds too small to fit, or where the chosen warp
        was refinement steps on no warp (which the folds cannot repeat:
        no warp is kept).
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
        stopped at ``max_iter``). A fall by more than ``tol`` warns.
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

    _parameter_constraints = {
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "attractor": [None, "array-like"],
        "lyapunov": [StrOptions(set(LYAPUNOV_FORMS))],
        "eps": [Interval(Real, 0, None, closed="neither")],
        "eps_inv": [Interval(Real, 0, None, closed="neither")],
        "attractor_estimator": [StrOptions(set(ATTRACTOR_ESTIMATORS))],
        "attractor_init": [StrOptions(set(ATTRACTOR_INITS))],
        "warp": [None, StrOptions({"auto"}), Interval(Integral, 0, None, closed="left")],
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
                 warp="auto", reg_covar=1e-6, max_iter=100,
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
        it. A fit that fails (or is interrupted) leaves the estimator as it
        was.
        """
        previous = self.policy_ if self.__sklearn_is_fitted__() else None
        with keep_state_on_failure(self):
            return self._fit(X, y, sequence_ids, previous)

    def _fit(self, X, y, sequence_ids, previous):
        data = self._fit_data(X, y, sequence_ids)
        fits, choice, info = self._fit_candidates(data, _Restarts(self, data, previous))
        return self._publish_fit(data, fits, choice, info)

    def _fit_data(self, X, y, sequence_ids):
        """The checked data, dimensionless, and LPV-EM's settings (a :class:`_FitData`)."""
        check_solver(self.solver)
        X, Y, y_1d = check_dynamics_data(self, X, y, min_samples=2)
        check_sequence_ids(sequence_ids, X.shape[0])
        X, Y, sequence_ids = drop_stationary(X, Y, sequence_ids, max(2, self.n_components))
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
            attractor_estimator=self.attractor_estimator, fixed_attractor=fixed,
            attractor_init=self.attractor_init, lyapunov=lyapunov,
            demo_ends=None if sequence_ids is None else starts[1:] - 1,
        )
        bounds = [(a, b) for a, b in sequence_bounds(sequence_ids, z) if b - a >= 2]
        return _FitData(n_features=X.shape[1], y_1d=y_1d, scaler=scaler, z=z, u=u, a=a,
                        settings=settings, bounds=bounds)

    def _fit_candidates(self, data, initial):
        """LPV-EM under every warp ``warp`` asks for; ``(fits, choice, info)``.

        ``fits`` are ``(best, warp)``, ``choice`` the index kept and ``info``
        the ``warp_*`` attributes of ``warp="auto"`` (:mod:`.warp_select`).
        """
        z, u, a, settings, bounds = data.z, data.u, data.a, data.settings, data.bounds
        n_state = z.shape[1]
        candidates, info = [None], {}
        skipped = search_skipped(self.warp, data.quasi, bounds, z, u)
        if skipped is not None:
            candidates, info = [TranslationWarp.identity(n_state)], {"warp_skipped": skipped}
        elif self.warp == "auto" and data.quasi:
            goal = initial_attractor(z, u, settings)
            greedy = [(slope, self._fit_warp(z, bounds, goal, slope))
                      for slope in AUTO_WARP_SLOPES]
            # a greedy warp that moves no sample is the identity, fitted already
            greedy = [(slope, warp) for slope, warp in greedy if warp.n_steps]
            slopes = [slope for slope, _ in greedy]
            candidates = [TranslationWarp.identity(n_state)] + [warp for _, warp in greedy]
            info["warp_skipped"] = None if greedy else (
                "no warp searched: the demonstrations approach the goal already (no greedy "
                "warp of AUTO_WARP_SLOPES moves a sample)")
        elif self.warp is not None:
            candidates = [self._fit_warp(z, bounds, initial_attractor(z, u, settings),
                                         AUTO_WARP_SLOPES[0])]
        # "auto" compares several runs (see warp_select): they do not warn, the kept one does
        search = len(candidates) > 1
        run_em = functools.partial(self._run_em, warn=not search)
        fits = [run_em(z, u, a, warp, settings, initial) for warp in candidates]
        choice = 0
        if search:
            fits, choice, selected = choose_warp(
                fits, slopes, z, u, a, bounds, settings, run_em,
                self._initial_responsibilities,
                self.random_state, self.n_components,
                lambda state, demos, slope: self._fit_warp(state, demos, goal, slope))
            info.update(selected)
            warn_about_run(fits[choice][0], "LPV-EM")
        return fits, choice, info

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
        policy = self._new_policy(
            dict(attractor=p.attractor, A=p.A, weights=p.weights, means=p.means,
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

    def _initial_responsibilities(self, alpha, rng):
        n, C = alpha.shape[0], self.n_components
        if self.init_params == "kmeans":
            labels = kmeans_labels(alpha, C, rng)
            resp = np.zeros((n, C))
            resp[np.arange(n), labels] = 1.0
        else:
            resp = rng.uniform(size=(n, C))
            resp /= resp.sum(axis=1, keepdims=True)
        return resp

    def _fit_warp(self, state, bounds, goal, slope):
        """``Phi`` (dimensionless units) towards the monotone targets around ``goal``."""
        targets = monotone_targets(state, bounds, goal, slope)
        n_steps = AUTO_WARP_STEPS if self.warp == "auto" else int(self.warp)
        return fit_translation_warp(state, targets, n_steps)

    def _run_em(self, z, u, a, warp, settings, initial, warn=True):
        """LPV-EM on the data, warped by ``warp`` (None: as they are); ``(best, warp)``.

        ``initial(a, z, u)`` gives the restarts' initial responsibilities;
        ``warn``: :func:`~lpv_estimators._core.em.warn_about_run`'s
        ConvergenceWarnings about the best run.
        """
        if warp is not None:
            quasi = a is z
            z, u = warp.push_forward(z, u)
            a = z if quasi else a
            if settings.fixed_attractor is not None:
                settings = replace(settings, fixed_attractor=warp.transform(
                    settings.fixed_attractor[None])[0])
        inits = initial(a, z, u)
        best = best_of_restarts(
            fit_lpv_em, [(a, z, u, resp, settings, self.max_iter, self.tol) for resp in inits],
            name="LPV-EM", n_jobs=self.n_jobs, verbose=self.verbose, warn=warn,
        )
        return best, warp

    def _warm_responsibilities(self, alpha, state, velocity, previous, scaler):
        """Responsibilities of the previous model's (latent) system, dimensionless data."""
        latent = getattr(previous, "latent", previous)
        params = scaler.from_data_units(LPVParams.from_policy(latent))
        return posterior(alpha, state, velocity, params)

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
        m = self.means_.shape[1]
        learned = 0 if self.attractor is not None else n
        learned_p = n * (n + 1) // 2 - 1 if getattr(
            self, "_lyapunov_form", self.lyapunov) in ("learned", "likelihood") else 0
        warp = getattr(self.policy_, "warp", None)
        warp_steps = 0 if warp is None else warp.n_steps * (2 * n + 1)
        return (C - 1) + C * m + C * m * (m + 1) // 2 + C * n * n \
            + C * n * (n + 1) // 2 + learned + learned_p + warp_steps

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
        return -2 * ll.sum() + self._n_parameters() * np.log(len(ll))

    def aic(self, X, y):
        """Akaike information criterion (lower is better).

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
        return -2 * self.score_samples(X, y).sum() + 2 * self._n_parameters()

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        # Only stable velocity fields y = -A (x - x*) with A + A^T > 0 can be
        # represented; generic regression targets score poorly by design.
        tags.regressor_tags.poor_score = True
        return tags


@dataclass(frozen=True, eq=False)
class _FitData:
    """What a fit of :class:`StableLPVRegressor` works on, in dimensionless units."""

    n_features: int        # columns of X
    y_1d: bool             # fitted on a 1-D target
    scaler: Standardizer   # the units: data <-> dimensionless
    z: np.ndarray          # states
    u: np.ndarray          # velocities
    a: np.ndarray          # scheduling parameters (``z`` itself when quasi-LPV)
    settings: EMSettings
    bounds: list           # ``(start, stop)`` rows of every demonstration of 2+ samples

    @property
    def quasi(self):
        """The scheduling parameters are the state (quasi-LPV)."""
        return self.scaler.quasi


class _Restarts:
    """The initial responsibilities of an LPV-EM run's restarts: ``(a, z, u) -> list``.

    The same for every candidate warp (the same seeds for an int
    ``random_state``): each warp's EM is the plain EM on its latent data. With
    ``warm_start`` and a previous model of the same sizes, one restart from
    the previous model's responsibilities.
    """

    def __init__(self, estimator, data, previous):
        warm = estimator.warm_start and previous is not None
        if warm and (previous.n_components != estimator.n_components
                     or previous.n_state != data.z.shape[1]
                     or previous.means.shape[1] != data.a.shape[1]):
            warnings.warn(
                "warm_start=True but n_components or the data's dimensions changed since "
                "the last fit: fitting from a new initialization.", UserWarning)
            warm = False
        self.estimator, self.scaler = estimator, data.scaler
        self.previous = previous if warm else None

    def __call__(self, a, z, u):
        estimator = self.estimator
        if self.previous is not None:
            return [estimator._warm_responsibilities(a, z, u, self.previous, self.scaler)]
        rng = check_random_state(estimator.random_state)
        return [estimator._initial_responsibilities(a, rng) for _ in range(estimator.n_init)]
