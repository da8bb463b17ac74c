"""PoseHMMSequencer: task sequences of certified pose subtasks (HMM-LPV on poses)."""

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils._param_validation import StrOptions
from sklearn.utils.validation import check_is_fitted

from .._core.base import (
    FittedPolicyMixin, check_hand_over_args, check_rollout_args, keep_state_on_failure,
)
from .._core.threads import fitting_on_one_thread, sklearn_lock
from .._core.validation import check_features, check_sequence_ids
from ..hmm import passes
from ..hmm.em import log_start
from ..hmm.estimator import HMMLPVSequencer
from ..lpv.em import LYAPUNOV_FORMS
from ..policy.pose import ORIENTATION_SCHEDULING, PosePolicy, chart_log
from ..policy.pose_sequence import PoseSequencePolicy, simulate_pose_sequence
from ..policy.rollout import check_step, raise_if_diverged
from ..policy.sequence import successors
from .goal import rest_orientation
from .orientation import fit_orientation, fit_orientation_termination, orientation_params
from .segmentation import pose_labels, subtask_pieces
from .validation import check_pose_data, check_position_motion, check_poses, split_poses

__all__ = ["PoseHMMSequencer"]

#: ``simulate``'s default: the next subtask takes over once it holds half the filter weight
HAND_OVER_TOL = 0.5


class PoseHMMSequencer(FittedPolicyMixin, RegressorMixin, BaseEstimator):
    """A task sequence of stable pose subtasks: HMM-LPV on positions, orientation per subtask.

    Subtask ``s`` brings the tool to its own goal pose ``(p*_s, q*_s)``. The
    position follows the subtasks of an :class:`HMMLPVSequencer` fitted on
    the positions (Baum-Welch finds the subtasks, their attractors ``p*_s``
    and terminations); each subtask's orientation follows a stable LPV system
    in the tangent chart at its own goal orientation, ``u_s = Log(q*_s^-1 q)``,
    ``u_s_dot = -sum_c g_{s,c}(p) B_{s,c} u_s`` with ``B_{s,c}^T Q_s + Q_s
    B_{s,c} >= eps Q_s``, fitted as in :class:`PoseLPVRegressor` on the samples
    of the subtask's pieces (the Viterbi segmentation of the position HMM), its
    goal ``q*_s`` the mean orientation where those pieces hand over. A subtask
    ends with ``P(b=1 | s, p, q) = exp(-(p - p*_s)^T Sigma_b,s^{-1} (p - p*_s)
    - u_s^T T_s u_s)`` (1 at the goal pose, eq. 18):
    the position's termination from Baum-Welch, ``T_s`` by maximum likelihood
    of the pieces' hand-overs given it. The segmentation is then redone once
    with the orientation
    (:func:`~lpv_estimators.pose.segmentation.pose_labels`: the Viterbi path
    with each orientation system's likelihood of the angular velocity and the
    pose termination) and the orientation parts refitted on its pieces.

    Motion generation (:meth:`simulate`) is the paper's (eq. 15-19) on poses:
    the filter over the current and the next subtask, the filter-weighted
    twist, and the stabilizing input of eq. 19 on each part, in the chart and
    metric of the current subtask, so that the current subtask's ``V_p`` and
    ``u^T Q u`` both decrease. Each subtask's goal pose is reached, its
    termination is then certain and it hands over: a left-to-right sequence
    ends at the last goal pose, a periodic one cycles through the goal poses
    (every orientation but the rotations by ``pi`` from a goal, where its chart
    ends; ``certified_angle_`` with learned ``Q_s``).

    What this does not do: the orientation does not take part in Baum-Welch,
    so subtasks are told apart by their positions (a turn in place is not a
    subtask of its own; it belongs to the subtask whose position it waits at).

    Parameters
    ----------
    n_subtasks : int, default=3
    n_components : int, default=5
        Local linear systems of every subtask's position and orientation.
    topology : {"left-to-right", "periodic"}, default="left-to-right"
    lyapunov : {"identity", "learned", "likelihood"}, default="identity"
        The position subtasks' Lyapunov form (see :class:`HMMLPVSequencer`).
    orientation_lyapunov : {"identity", "learned", "likelihood"}, default="identity"
        The orientation systems' (see :class:`PoseLPVRegressor`).
    scheduling : {"position", "pose"}, default="position"
        The orientation systems' activations: of ``p``, or of ``[u_s, p]``.
    eps : float, default=1e-3
        Dimensionless stability margin of every local system.
    eps_inv : float, default=0.5
    eps_corr : float, default=1.0
        Gain of the stabilizing input (eq. 19), 1 / time units, both parts.
    termination_prior : float, default=1.0
    max_iter : int, default=50
        Baum-Welch iterations; the orientation systems' LPV-EM runs twice as many.
    tol : float, default=1e-3
    n_init : int, default=1
    init_params : {"auto", "uniform", "speed", "kmeans"}, default="auto"
    solver : str, default="osqp"
    random_state : int, RandomState instance or None, default=None
    verbose : int, default=0

    Attributes
    ----------
    attractors_ : ndarray of shape (S, 7)
        The subtasks' goal poses ``[p*_s, q*_s]`` (``q*_s`` scalar-last, ``w >= 0``).
    position_model_ : HMMLPVSequencer
        The sequence of the positions.
    orientation_models_ : list of StableLPVRegressor
        Subtask ``s``'s orientation system, fitted on ``([u_s, p], u_s_dot)``.
    orientation_termination_precisions_ : ndarray of shape (S, 3, 3)
        ``T_s`` (1 / rad^2); the last subtask of a left-to-right sequence
        keeps its initial value (it never ends).
    stability_margin_ : float
        The smallest certified dimensionless margin of all the systems, ``>= eps``.
    certified_angle_ : float
        Orientations closer than this to a subtask's goal converge to it (radians).
    startprob_, transmat_ : ndarrays
        Those of ``position_model_``.
    n_iter_ : int
        Baum-Welch iterations.
    converged_ : bool
        Baum-Welch and every orientation fit converged.
    n_features_in_ : int
        7.
    policy_ : PoseSequencePolicy

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> from lpv_estimators import PoseHMMSequencer, pose_velocities
    >>> t = np.linspace(0, 1, 60)[:, None]
    >>> goals = [np.array([0.0, 0, 0]), np.array([0.4, 0.2, 0.0])]
    >>> demos = []
    >>> for start in ([-0.3, 0.1, 0.1], [-0.2, -0.2, -0.1], [-0.35, 0.0, 0.05]):
    ...     p1 = np.exp(-5 * t) * start                         # to the first goal, turning
    ...     r1 = np.exp(-5 * t) * [0, 0, 0.8]
    ...     p2 = goals[1] - np.exp(-5 * t) * goals[1]           # on to the second, turning back
    ...     r2 = (1 - np.exp(-5 * t)) * [0.6, 0, 0]
    ...     p, r = np.vstack([p1, p2[1:]]), np.vstack([r1, r2[1:]])
    ...     demos.append(np.hstack([p, Rotation.from_rotvec(r).as_quat()]))
    >>> X, ids = np.vstack(demos), np.repeat([0, 1, 2], 119)
    >>> y = pose_velocities(X, 0.0167, ids)
    >>> model = PoseHMMSequencer(n_subtasks=2, n_components=2, random_state=0)
    >>> model = model.fit(X, y, sequence_ids=ids)
    >>> np.round(model.attractors_[:, :3], 1) + 0.0        # the two goal positions
    array([[0. , 0. , 0. ],
           [0.4, 0.2, 0. ]])
    >>> paths, subtasks, _ = model.simulate(X[0], dt=0.005, n_steps=1200)
    >>> int(subtasks[0, -1]), bool(np.linalg.norm(paths[0, -1, :3] - goals[1]) < 0.01)
    (1, True)
    >>> angle = Rotation.from_quat(paths[0, -1, 3:]).inv() * Rotation.from_rotvec([0.6, 0, 0])
    >>> bool(angle.magnitude() < 0.02)                   # the last goal orientation
    True
    """

    _parameter_constraints = {
        **{k: v for k, v in HMMLPVSequencer._parameter_constraints.items()
           if k not in ("attractor_estimator", "reg_covar")},
        "orientation_lyapunov": [StrOptions(set(LYAPUNOV_FORMS))],
        "scheduling": [StrOptions(set(ORIENTATION_SCHEDULING))],
    }

    def __init__(self, n_subtasks=3, n_components=5, *, topology="left-to-right",
                 lyapunov="identity", orientation_lyapunov="identity", scheduling="position",
                 eps=1e-3, eps_inv=0.5, eps_corr=1.0, termination_prior=1.0, max_iter=50,
                 tol=1e-3, n_init=1, init_params="auto", solver="osqp", random_state=None,
                 verbose=0):
        self.n_subtasks = n_subtasks
        self.n_components = n_components
        self.topology = topology
        self.lyapunov = lyapunov
        self.orientation_lyapunov = orientation_lyapunov
        self.scheduling = scheduling
        self.eps = eps
        self.eps_inv = eps_inv
        self.eps_corr = eps_corr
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
        """Learn the subtasks, their goal poses and their terminations.

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)
            Position, then a unit quaternion scalar-last; samples of each
            demonstration in time order.
        y : array-like of shape (n_samples, 6)
            Linear, then angular velocity (world frame), e.g. from
            :func:`pose_velocities`.
        sequence_ids : array-like of shape (n_samples,), default=None
            Demonstration label of each sample (contiguous); None: one
            demonstration. Route it with ``set_fit_request(sequence_ids="groups")``.

        Returns
        -------
        self
        """
        with keep_state_on_failure(self), fitting_on_one_thread():
            return self._fit(X, y, sequence_ids)

    def _fit(self, X, y, sequence_ids):
        positions, quaternions, Y = check_pose_data(self, X, y)
        _, starts = check_sequence_ids(sequence_ids, len(positions))
        check_position_motion(Y)
        hmm_params = {k: getattr(self, k) for k in (
            "n_subtasks", "n_components", "topology", "lyapunov", "eps", "eps_inv",
            "eps_corr", "termination_prior", "max_iter", "tol", "n_init", "init_params",
            "solver", "random_state", "verbose")}
        position = HMMLPVSequencer(**hmm_params).fit(positions, Y[:, :3], sequence_ids)
        labels = position.predict_subtasks(positions, sequence_ids, y=Y[:, :3])
        data = (positions, quaternions, Y, starts)
        policy, models = self._fit_orientations(position, labels, data)
        # the segmentation again with the orientation (its emissions and termination),
        # then the orientation systems of the new pieces, once
        refined = pose_labels(policy, models, self.scheduling, data)
        # (labels that leave a subtask too few samples, or none turning, keep the first fit)
        usable = all(np.sum(refined == s) >= self._min_samples() and np.any(Y[refined == s, 3:])
                     for s in range(self.n_subtasks))
        if usable and np.any(refined != labels):
            policy, models = self._fit_orientations(position, refined, data)
        return self._publish_sequence(policy, position, models)

    def _min_samples(self):
        """Samples a subtask needs for its orientation system."""
        return max(self.n_components, 2)

    def _fit_orientations(self, position, labels, data):
        """Each subtask's goal orientation, orientation system and termination on ``labels``."""
        positions, quaternions, Y, starts = data
        piece, hands = subtask_pieces(labels, starts)
        log_end, _ = position.policy_.termination(positions)
        settings = orientation_params(self.get_params(deep=False), 2 * self.max_iter)
        subtasks, models, precisions = [], [], []
        last = successors(self.n_subtasks, self.topology) < 0
        for s in range(self.n_subtasks):
            rows = np.flatnonzero(labels == s)
            if len(rows) < self._min_samples():
                raise ValueError(
                    f"Subtask {s} explains {len(rows)} samples, fewer than the "
                    f"{self._min_samples()} its orientation system needs; use fewer "
                    "subtasks or components.")
            if not np.any(Y[rows, 3:]):
                raise ValueError(
                    f"Subtask {s} does not turn (its angular velocities are all zero): a "
                    "pose subtask needs orientation motion to learn; subtasks that only "
                    "translate are not supported yet.")
            ids = piece[rows]
            local = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
            ends = np.r_[local[1:], len(rows)] - 1
            # where the pieces hand over (the segmentation's ends; a piece that ends with
            # its demonstration only for a subtask that never hands over, the last of a
            # left-to-right task); no LPV-EM extrapolation as in PoseLPVRegressor: a
            # subtask that turns about one axis leaves that attractor unidentified
            # across it
            moving_on = hands[rows] & ~last[s]
            arrivals = np.flatnonzero(moving_on) if moving_on.any() else ends
            goal = rest_orientation(positions[rows], quaternions[rows], None, arrivals)
            model = fit_orientation(goal, positions[rows], quaternions[rows], Y[rows, 3:], ids,
                                    settings)
            subtasks.append(PosePolicy(position.policy_.subtasks[s], model.policy_, goal,
                                       self.scheduling))
            models.append(model)
            staying = np.ones(len(rows), dtype=bool)
            staying[ends] = False  # a piece's last sample ends it or its demonstration
            precisions.append(fit_orientation_termination(
                chart_log(subtasks[s].goal_quaternion, quaternions[rows]), -log_end[rows, s],
                moving_on, staying, np.r_[local, len(rows)], self.termination_prior,
                fit=not last[s]))
        return PoseSequencePolicy(position.policy_, subtasks, np.array(precisions)), models

    def _publish_sequence(self, policy, position, models):
        """Check every system's certificate, then set the fitted attributes together."""
        margin = policy.margin()
        if not margin >= self.eps:
            raise ValueError(f"The pose sequence's certified margin {margin:.6g} is below "
                             f"eps={self.eps}; nothing is repaired.")
        self.position_model_ = position
        self.orientation_models_ = models
        self.policy_ = policy
        self.attractors_ = policy.attractors
        self.orientation_termination_precisions_ = policy.orientation_precisions
        self.stability_margin_ = margin
        self.certified_angle_ = policy.certified_angle()
        self.startprob_ = position.startprob_
        self.transmat_ = position.transmat_
        self.n_iter_ = position.n_iter_
        self.converged_ = bool(position.converged_ and all(m.converged_ for m in models))
        self.n_features_in_ = 7
        return self

    # ------------------------------------------------------------ inference

    def _sequence_logs(self, X, sequence_ids):
        check_is_fitted(self)
        positions, quaternions = split_poses(check_features(self, X))
        _, starts = check_sequence_ids(sequence_ids, positions.shape[0])
        twists, log_b = self.policy_.evaluate(positions, quaternions)
        log_b = passes.neutral_where_unexplained(log_b)
        log_end, log_stay = self.policy_.termination(positions, quaternions)
        return twists, passes.sequence_logs(log_b, log_end, log_stay, starts, self.topology)

    def predict(self, X, sequence_ids=None):
        """Forward-filtered twist (eq. 15-16 on poses), shape (n_samples, 6).

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)
        sequence_ids : array-like of shape (n_samples,), default=None

        Returns
        -------
        ndarray of shape (n_samples, 6)
        """
        twists, logs = self._sequence_logs(X, sequence_ids)
        h = passes.filtered_weights(log_start(self.startprob_), logs, self.topology)
        return np.einsum("is,isj->ij", h, twists)

    def predict_proba(self, X, sequence_ids=None):
        """Posterior subtask probabilities given the poses, shape (n_samples, S).

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)
        sequence_ids : array-like of shape (n_samples,), default=None

        Returns
        -------
        ndarray of shape (n_samples, n_subtasks)
        """
        _, logs = self._sequence_logs(X, sequence_ids)
        return passes.smoothed_weights(log_start(self.startprob_), logs, self.topology)

    def predict_subtasks(self, X, sequence_ids=None):
        """Most likely subtask of every pose (Viterbi), shape (n_samples,).

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)
        sequence_ids : array-like of shape (n_samples,), default=None

        Returns
        -------
        ndarray of shape (n_samples,) of int
        """
        _, logs = self._sequence_logs(X, sequence_ids)
        return passes.viterbi_labels(log_start(self.startprob_), logs, self.topology)

    def score(self, X, y, sequence_ids=None, sample_weight=None):
        """R^2 of the forward-filtered twists, averaged over the 6 components.

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)
        y : array-like of shape (n_samples, 6)
        sequence_ids : array-like of shape (n_samples,), default=None
        sample_weight : array-like of shape (n_samples,), default=None

        Returns
        -------
        float
        """
        from sklearn.metrics import r2_score

        y_pred = self.predict(X, sequence_ids)
        with sklearn_lock():
            return r2_score(y, y_pred, sample_weight=sample_weight)

    # ------------------------------------------------------------ rollouts

    def simulate(self, x0, *, dt=None, n_steps=None, min_rate=None, switch_tol=HAND_OVER_TOL):
        """Generate pose motions through the task sequence (eq. 15-19 on poses).

        Parameters
        ----------
        x0 : array-like of shape (7,) or (n_starts, 7)
            Start poses (quaternions normalized here); each starts in the
            subtask that best explains its position.
        dt : float
            Euler step (``p + dt v``, ``Exp(dt omega) q``).
        n_steps : int
        min_rate : float or None, default=None
            The stall trigger of the stabilizing input (see
            :meth:`HMMLPVSequencer.simulate`); None means ``0.1 * eps_corr``.
        switch_tol : float, default=0.5
            The next subtask takes over when its filter weight is
            ``>= 1 - switch_tol`` (eq. 17's ``h_next = 1``; HMMLPVSequencer's
            default is ``1e-3``). Where the next subtask explains the
            hand-over poses much less well than the current one, its weight
            stays near the termination probability, so ``1e-3`` waits until
            the pose is within a small fraction of the termination region,
            which an exponentially converging subtask reaches late; half the
            weight hands over where the termination is as likely as not. Any
            value in ``(0, 1)`` keeps the convergence through the sequence.

        Returns
        -------
        trajectory : ndarray of shape (n_starts, n_steps + 1, 7)
        subtasks : ndarray of shape (n_starts, n_steps + 1) of int
        corrected : ndarray of shape (n_starts, n_steps, 2) of bool
            Stabilizing input active on the position / on the orientation.
        """
        dt, n_steps = check_rollout_args(dt, n_steps, "euler", type(self).__name__)
        check_is_fitted(self)
        positions, quaternions = check_poses(np.atleast_2d(x0), name="x0")
        min_rate = check_hand_over_args(switch_tol, min_rate, self.eps_corr)
        dt_max = self.max_stable_step()
        check_step(dt, dt_max, "euler")
        log_b = self.policy_.position.log_alpha_densities(positions)
        first = np.argmax(log_start(self.startprob_) + log_b, axis=1)
        with np.errstate(all="ignore"):  # a divergence raises below
            out = simulate_pose_sequence(
                self.policy_, first, np.hstack([positions, quaternions]), dt=dt,
                n_steps=n_steps, eps_corr=self.eps_corr, min_rate=min_rate,
                switch_tol=switch_tol)
        raise_if_diverged(out[0][..., :3], dt, dt_max, self.attractors_[:, :3])
        return out

    def max_stable_step(self):
        """The Euler step above which ``simulate`` is unstable (both parts, eq. 19).

        Returns
        -------
        float
        """
        check_is_fitted(self)
        return min([self.position_model_.max_stable_step()]
                   + [m.max_stable_step("euler") for m in self.orientation_models_])

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False
        tags.regressor_tags.poor_score = True
        return tags
