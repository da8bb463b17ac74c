"""HMMLPVSequencer: task sequences of stable LPV subtasks (paper section 3).

A thin estimator over :mod:`lpv_estimators.hmm.em` (Baum-Welch, with the LPV-EM M-step of
:mod:`lpv_estimators.lpv.mstep` per subtask), :mod:`lpv_estimators.hmm.inference`
(filtering, smoothing, Viterbi and the likelihood of fitted models) and
:mod:`lpv_estimators.policy.sequence_rollout` (motion generation, eq. 15-19).
"""

from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from .._core.base import (
    FittedPolicyMixin, check_hand_over_args, check_rollout_args, keep_state_on_failure,
)
from ..policy.rollout import check_step, max_stable_step, raise_if_diverged
from .._core.em import best_of_restarts
from .em import BaumWelchSettings, fit_baum_welch, log_start
from .inference import SequenceInferenceMixin
from ..lpv.em import ATTRACTOR_ESTIMATORS, LYAPUNOV_FORMS, EMSettings
from ..policy.fitted import MixturePolicy, SequencePolicy
from ..policy.sequence import DEFAULT_SWITCH_TOL
from ..policy.sequence_rollout import simulate_sequence
from .._core.qp_backend import check_solver
from .._core.threads import fitting_on_one_thread
from .._core.units import Standardizer
from .._core.validation import (
    check_dynamics_data, check_sequence_ids, check_states, split_state_alpha,
)

__all__ = ["HMMLPVSequencer"]


# ----------------------------------------------------------------------------
# the estimator
# ----------------------------------------------------------------------------

class HMMLPVSequencer(SequenceInferenceMixin, FittedPolicyMixin, RegressorMixin,
                      BaseEstimator):
    """HMM whose hidden states are stable LPV subtasks (HMM-LPV).

    Medina & Billard, CoRL 2017, section 3. Each subtask ``s`` is a stable
    quasi-LPV system ``xi_dot = -sum_c h_{s,c}(alpha) A_{s,c} (xi - xi*_s)``
    with its own attractor ``xi*_s`` and ``A_{s,c}^T P_s + P_s A_{s,c} >= eps P_s``
    (``P_s = I`` for ``lyapunov="identity"``: ``A_{s,c} + A_{s,c}^T >= eps I``);
    subtask ``s`` ends with the state-dependent probability
    ``P(b=1 | s, xi) = exp(-(xi - mu_b,s)^T Sigma_b,s^{-1} (xi - mu_b,s))``
    (eq. 14) with ``mu_b,s = xi*_s`` (eq. 18/21), and is followed by its
    successor (left-to-right or periodic topology, ``a_jk = 1``).

    Training is Baum-Welch (eq. 20-21) over many demonstrations in log
    space: the E-step is the forward-backward pass with the termination
    variable; the M-step updates the initial probabilities in closed form,
    each subtask's emission by one LPV-EM M-step (Gaussians of alpha,
    inverse-dynamics attractor QP, forward ``A`` QP with the stability LMI,
    noise) with responsibilities ``gamma_s(i) r_{c|s}(i)``, and each
    termination covariance by maximizing its Bernoulli log-likelihood
    (below).

    Deviations from the paper (section 3.4), each with its reason in the
    task-sequence page (``docs/sequences.rst``, "Deviations from the
    paper"): the M-step is split
    (emissions, then the termination precision given ``mu_b,s = xi*_s``: a
    generalized EM step instead of the joint FMINSDP problem); the
    initialization cuts the demonstrations at their shared hand-overs
    (``init_params="speed"``, the default) instead of k-means; the last
    subtask of a left-to-right model never terminates; ``predict*`` filter
    on the alpha-marginals unless given ``y``; the stabilizing input of
    eq. 19 also fires when the motion stalls (``min_rate``) and projects
    with ``||l||^2``.

    Parameters
    ----------
    n_subtasks : int, default=3
        Number of subtasks S (hidden states).
    n_components : int, default=5
        Number of local linear systems C per subtask.
    topology : {"left-to-right", "periodic"}, default="left-to-right"
    lyapunov : {"identity", "learned", "likelihood"}, default="identity"
        Each subtask's Lyapunov function ``V_s = (xi - xi*_s)^T P_s (xi -
        xi*_s)``: ``"identity"`` (``P_s = I``, the paper), ``"learned"``
        (``P_s`` learned with the subtask's attractor, as in
        StableLPVRegressor) or ``"likelihood"`` (that ``P_s`` refined for the
        subtask's fit, as in StableLPVRegressor). The stabilizing input of eq. 19 uses ``V_s``.
    eps : float, default=1e-3
        Stability margin of every ``A_{s,c}`` in its subtask's form,
        dimensionless (time in ``time_scale_``, see StableLPVRegressor): the
        fitted model does not depend on the data's units.
    eps_inv : float, default=0.5
        Margin of the inverse-dynamics problem (eq. 12).
    eps_corr : float, default=1.0
        Gain of the stabilizing input (eq. 19), 1 / time units.
    attractor_estimator : {"inverse-hetero", "inverse", "inverse-weighted", \
            "likelihood"}, default="inverse-hetero"
        Attractor estimate of the LPV-EM M-step (see StableLPVRegressor).
        Each subtask's attractor starts at its sink point (where its
        initial segment's samples converge, see StableLPVRegressor).
    reg_covar : float, default=1e-6
    termination_prior : float, default=1.0
        Weight (pseudo-counts) of the prior of the termination M-step.
    max_iter : int, default=50
        Baum-Welch iterations.
    tol : float, default=1e-3
        Convergence threshold on the change of the mean per-sample
        log-likelihood.
    n_init : int, default=1
        Restarts; the best log-likelihood is kept.
    init_params : {"auto", "uniform", "speed", "kmeans"}, default="auto"
        ``"auto"`` is ``"speed"`` (the hand-overs) for both topologies.
    solver : str, default="osqp"
        qpsolvers backend of the constrained M-steps.
    random_state : int, RandomState instance or None, default=None
    verbose : int, default=0

    Attributes
    ----------
    attractors_ : ndarray of shape (S, n_state)
    A_ : ndarray of shape (S, C, n_state, n_state)
    weights_ : ndarray of shape (S, C)
    means_ : ndarray of shape (S, C, n_alpha)
    covariances_ : ndarray of shape (S, C, n_alpha, n_alpha)
    noise_covariances_ : ndarray of shape (S, C, n_state, n_state)
    termination_means_ : ndarray of shape (S, n_state)
        ``mu_b,s``, equal to ``attractors_`` (eq. 21).
    termination_covariances_ : ndarray of shape (S, n_state, n_state)
    startprob_ : ndarray of shape (S,)
    transmat_ : ndarray of shape (S, S)
        Transition after termination, ``a_jk = 1`` for the successor (the
        last subtask of a left-to-right model is absorbing).
    lyapunov_matrices_ : ndarray of shape (S, n_state, n_state)
        ``P_s`` of each subtask's certificate (identities for
        ``lyapunov="identity"``).
    stability_margin_ : float
        ``time_scale_`` times ``min_{s,c}`` of the smallest generalized
        eigenvalue of ``(A_{s,c}^T P_s + P_s A_{s,c}, P_s)``, always ``>= eps``.
    time_scale_ : float
        RMS spread of the states / RMS speed, in the data's time unit.
    solver_info_ : dict
        What the QP solver did over the fit: ``solver`` (requested),
        ``n_calls`` (constrained least-squares problems), ``n_solves`` (QP
        solves), ``n_fallbacks`` (solves answered by another installed backend
        after the requested one failed), ``solvers_used`` (backend -> solves)
        and ``max_repair`` (largest eigenvalue shift of the exact certificate,
        dimensionless).
    converged_ : bool
    n_iter_ : int
    lower_bound_ : float
        Mean per-sample log-likelihood of the training data (data units).
    lower_bounds_ : ndarray of shape (n_iter_,) or (n_iter_ + 1,)
        The best run's lower bound after every E-step of Baum-Welch (data
        units); the last entry is ``lower_bound_``. A fall by more than
        ``tol`` warns.
    n_features_in_ : int

    Examples
    --------
    >>> from lpv_estimators import HMMLPVSequencer
    >>> from lpv_estimators.datasets import make_lasa_sequence
    >>> seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], subsample=20,
    ...                          random_state=0)
    >>> model = HMMLPVSequencer(n_subtasks=3, n_components=3, random_state=0)
    >>> model = model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    >>> labels = model.predict_subtasks(seq.data, seq.sequence_ids)
    >>> bool((labels == seq.subtasks).mean() > 0.9)
    True
    """

    _parameter_constraints = {
        "n_subtasks": [Interval(Integral, 1, None, closed="left")],
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "topology": [StrOptions({"left-to-right", "periodic"})],
        "lyapunov": [StrOptions(set(LYAPUNOV_FORMS))],
        "eps": [Interval(Real, 0, None, closed="neither")],
        "eps_inv": [Interval(Real, 0, None, closed="neither")],
        "eps_corr": [Interval(Real, 0, None, closed="neither")],
        "attractor_estimator": [StrOptions(set(ATTRACTOR_ESTIMATORS))],
        "reg_covar": [Interval(Real, 0, None, closed="left")],
        "termination_prior": [Interval(Real, 0, None, closed="left")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="left")],
        "n_init": [Interval(Integral, 1, None, closed="left")],
        "init_params": [StrOptions({"auto", "uniform", "speed", "kmeans"})],
        "solver": [str],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(self, n_subtasks=3, n_components=5, *, topology="left-to-right",
                 lyapunov="identity", eps=1e-3, eps_inv=0.5, eps_corr=1.0,
                 attractor_estimator="inverse-hetero", reg_covar=1e-6,
                 termination_prior=1.0, max_iter=50, tol=1e-3, n_init=1,
                 init_params="auto", solver="osqp", random_state=None, verbose=0):
        self.n_subtasks = n_subtasks
        self.n_components = n_components
        self.topology = topology
        self.lyapunov = lyapunov
        self.eps = eps
        self.eps_inv = eps_inv
        self.eps_corr = eps_corr
        self.attractor_estimator = attractor_estimator
        self.reg_covar = reg_covar
        self.termination_prior = termination_prior
        self.max_iter = max_iter
        self.tol = tol
        self.n_init = n_init
        self.init_params = init_params
        self.solver = solver
        self.random_state = random_state
        self.verbose = verbose

    # ------------------------------------------------------------------ fit

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sequence_ids=None):
        """Learn the subtasks, their attractors and termination policies.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            States (first ``y.shape[1]`` columns) and optional scheduling
            parameters; samples of each sequence in time order.
        y : array-like of shape (n_samples, n_state) or (n_samples,)
            Velocities.
        sequence_ids : array-like of shape (n_samples,), default=None
            Demonstration label of each sample (any hashable values; the
            samples of a demonstration contiguous). None: one demonstration.
            Route it in cross-validation with
            ``set_fit_request(sequence_ids="groups")``.

        Returns
        -------
        self
        """
        with keep_state_on_failure(self), fitting_on_one_thread():
            return self._fit(X, y, sequence_ids)

    def _fit(self, X, y, sequence_ids):
        check_solver(self.solver)
        X, Y, y_1d = check_dynamics_data(self, X, y, min_samples=2)
        _, starts = check_sequence_ids(sequence_ids, X.shape[0])
        S, C = self.n_subtasks, self.n_components
        if X.shape[0] < S * C:
            raise ValueError(
                f"n_samples={X.shape[0]} should be >= n_subtasks * n_components = {S * C}."
            )
        n_state = Y.shape[1]
        state, alpha = split_state_alpha(X, n_state, "auto")
        quasi = alpha is state
        scaler = Standardizer(state, Y, alpha, quasi)
        z, u, a = scaler.transform(state, Y, alpha)
        emission = EMSettings(
            eps=self.eps, eps_inv=self.eps_inv,
            reg_covar=self.reg_covar, solver=self.solver,
            attractor_estimator=self.attractor_estimator, lyapunov=self.lyapunov,
        )
        init = self.init_params
        if init == "auto":
            init = "speed"
        settings = BaumWelchSettings(
            n_subtasks=S, n_components=C, topology=self.topology, init_params=init,
            emission=emission, termination_prior=self.termination_prior,
            max_iter=self.max_iter, tol=self.tol, verbose=self.verbose,
        )
        rng = check_random_state(self.random_state)
        # sequential: the restarts share one random generator, in order
        best = best_of_restarts(
            fit_baum_welch, [(a, z, u, starts, settings, rng, run) for run in range(self.n_init)],
            name="Baum-Welch", verbose=self.verbose,
        )
        return self._store(best, scaler, n_state, y_1d, quasi, X.shape[1])

    def _store(self, best, scaler, n_state, y_1d, quasi, n_features):
        """Certify the subtasks in data units and publish the fitted policy."""
        scheduling = "state" if quasi else "extra_columns"
        fitted = best.params
        subtasks = []
        for params in fitted.subtasks:
            p = scaler.to_data_units(params)
            A, _ = p.constraint.certify_beyond_rounding(p.A, self.eps / scaler.time_scale)
            subtasks.append(MixturePolicy(
                p.attractor, A, p.weights, p.means, p.covariances,
                lyapunov_matrix=p.lyapunov_matrix, scheduling=scheduling,
                time_scale=scaler.time_scale,
                noise_covariances=p.noise_covariances,
                inverse_covariances=p.inverse_covariances))
        cov = np.linalg.inv(fitted.termination_precisions) * scaler.scale ** 2
        policy = SequencePolicy(
            subtasks, np.array([p.attractor for p in subtasks]),  # eq. 21: mu_b,s = xi*_s
            0.5 * (cov + np.swapaxes(cov, 1, 2)), fitted.startprob, self.topology,
            scheduling=scheduling, output_1d=y_1d)
        return self._publish(policy, n_features,
                             lower_bound=best.lower_bound - scaler.log_jacobian(n_state),
                             lower_bounds=(np.array(best.monitor.history)
                                           - scaler.log_jacobian(n_state)),
                             n_iter=best.n_iter, converged=best.converged,
                             solver_info=best.diagnostics.as_dict())

    # ------------------------------------------------------------ rollouts

    def simulate(self, x0, *, dt=None, n_steps=None, perturbation=None, min_rate=None,
                 switch_tol=DEFAULT_SWITCH_TOL):
        """Generate motions with the stabilized HMM-LPV policy (eq. 15-19).

        Parameters
        ----------
        x0 : array-like of shape (n_state_,) or (n_starts, n_state_)
            Start states; each rollout starts in the subtask that best explains
            its start (initial probabilities and state densities).
        dt : float
            Euler step, > 0 (the control period).
        n_steps : int
            Number of steps; the rollouts last ``n_steps * dt``.
        perturbation : None, callable or array-like, default=None
            Displacement added to the state after each step: a callable
            ``(step, states) -> (n_starts, n_state_)``, or an array of shape
            ``(n_steps, n_state_)`` or ``(n_starts, n_steps, n_state_)``.
        min_rate : float or None, default=None
            The stabilizing input is active when ``l^T xi_dot <= 0`` (the
            paper's trigger, ``l = xi*_curr - xi``) or when the motion has
            stalled, ``||xi_dot|| < min_rate ||l||``. None means
            ``0.1 * eps_corr``; 0 is the paper's trigger alone, which can
            stall at an equilibrium of the mixed dynamics of two subtasks
            (see the user guide, "The stabilizing input").
        switch_tol : float, default=1e-3
            The next subtask takes over when its filter weight is
            ``>= 1 - switch_tol`` (``= 1`` in eq. 17).

        Returns
        -------
        trajectory : ndarray of shape (n_starts, n_steps + 1, n_state_)
            The states, ``trajectory[:, 0]`` the starts. (A ``dt`` above
            :meth:`max_stable_step` warns; a rollout that diverges to
            non-finite states raises ``ValueError``.)
        subtasks : ndarray of shape (n_starts, n_steps + 1) of int
            Current subtask ``s_curr`` at each state.
        corrected : ndarray of shape (n_starts, n_steps) of bool
            Whether the stabilizing input (eq. 19) was active at each step.
        """
        self._check_quasi_lpv()
        x0 = check_states(x0, self.n_state_)
        dt, n_steps = check_rollout_args(dt, n_steps, "euler", type(self).__name__)
        min_rate = check_hand_over_args(switch_tol, min_rate, self.eps_corr)
        log_p0 = log_start(self.startprob_)

        dt_max = self.max_stable_step()
        check_step(dt, dt_max, "euler")
        policy = self.policy_
        first = np.argmax(log_p0 + policy.evaluate(x0, x0)[1], axis=1)
        with np.errstate(all="ignore"):  # a divergence raises below
            out = simulate_sequence(
                lambda x: policy.evaluate(x, x), policy.termination,
                policy.attractors, first, x0, dt=dt, n_steps=n_steps,
                topology=self.topology, eps_corr=self.eps_corr, min_rate=min_rate,
                switch_tol=switch_tol, perturbation=perturbation,
                lyapunov_matrices=policy.lyapunov_matrices,
            )
        raise_if_diverged(out[0], dt, dt_max, policy.attractors)
        return out

    def max_stable_step(self):
        """The Euler step above which ``simulate`` is unstable.

        For the fastest local system of any subtask (``2 / rho``, ``rho`` the
        largest eigenvalue modulus of the ``A_{s,c}``), or ``1 / eps_corr``
        for the stabilizing input of eq. 19, whichever is smaller.

        Returns
        -------
        float
        """
        check_is_fitted(self)
        return min(max_stable_step(self.A_, "euler"), 1.0 / self.eps_corr)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        tags.regressor_tags.poor_score = True
        return tags
