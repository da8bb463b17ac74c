"""PoseLPVRegressor: a certified pose policy (position and orientation) with the goal learned."""

import warnings
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, _fit_context
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from .._core.base import (
    FittedPolicyMixin, check_rollout_args, keep_state_on_failure, moving_samples,
)
from .._core.threads import fitting_on_one_thread, sklearn_lock
from .._core.validation import check_features, check_sequence_ids
from ..lpv.em import LYAPUNOV_FORMS
from ..lpv.estimator import StableLPVRegressor
from ..policy.pose import ORIENTATION_SCHEDULING, PosePolicy
from ..policy.rollout import check_step, raise_if_diverged
from .orientation import (
    POSITION_LABEL, as_part, fit_orientation, learn_goal_orientation, orientation_params,
    position_params,
)
from .validation import (
    check_goal_pose, check_pose_data, check_position_motion, check_poses, split_poses,
)

__all__ = ["PoseLPVRegressor"]


def _warn_if_paused(Y):
    """Warn about samples at rest in both position and orientation (pauses).

    Each part leaves out its own samples at rest (``|y| <= 1e-3`` x its RMS
    speed): a position at rest while the tool turns is motion of the
    orientation, and the other way round. Samples at rest in both are a pause,
    which a stable time-invariant policy has only at its goal.
    """
    rest = ~moving_samples(Y[:, :3]) & ~moving_samples(Y[:, 3:])
    if rest.any():
        warnings.warn(
            f"{int(rest.sum())} of {len(Y)} samples have (near) zero linear and angular "
            "velocity (pauses) and were left out of the fit: a stable policy rests only at "
            "its goal pose.", UserWarning)


class PoseLPVRegressor(FittedPolicyMixin, RegressorMixin, BaseEstimator):
    """Stable pose policy: LPV-EM for the position, a stable LPV system for the orientation.

    The position follows ``p_dot = -sum_c h_c(p) A_c (p - p*)`` (a
    :class:`StableLPVRegressor`, certified by ``V_p``). The orientation is
    represented by the rotation vector from the goal orientation, ``u =
    Log(q*^-1 q)`` (the same for ``q`` and ``-q``: a policy on rotations, not on
    quaternions), and follows ``u_dot = -sum_c h_c(alpha) B_c u`` with ``B_c^T
    Q + Q B_c >= eps Q``, activations of the position (or the pose); the
    angular velocity is ``omega = R(q*) J_l(u) u_dot`` (world frame, ``J_l`` the
    left Jacobian of SO(3)). ``V = V_p(p) + u^T Q u`` then decreases along every
    trajectory, so every start in the certified region converges to the goal
    pose ``(p*, q*)``: with ``orientation_lyapunov="identity"`` (``Q = I``)
    every orientation but the rotations by exactly ``pi`` from the goal, where
    the chart ends (``certified_angle_``). ``p*`` is learned by LPV-EM; ``q*``
    is where the demonstrated rotations lead: LPV-EM's attractor of the
    orientation system fitted in the chart around the mean orientation (on the
    rotation group) where the demonstrations end, so demonstrations that stop
    short of the goal orientation do not bias it. Or both are given.

    Parameters
    ----------
    n_components : int, default=7
        Local linear systems of each part.
    attractor : array-like of shape (7,) or None, default=None
        None learns the goal pose; a pose ``[p*, q*]`` (``q*`` a unit
        quaternion, scalar-last) fixes it.
    lyapunov : {"learned", "likelihood", "identity"}, default="learned"
        The position's Lyapunov form (see :class:`StableLPVRegressor`).
    orientation_lyapunov : {"identity", "learned", "likelihood"}, default="identity"
        The orientation's: ``"identity"`` (``Q = I``) certifies the whole
        chart; a learned ``Q`` fits curved rotation paths better but
        certifies only the rotations by less than
        ``pi sqrt(lambda_min(Q) / lambda_max(Q))`` (``certified_angle_``).
    scheduling : {"position", "pose"}, default="position"
        The orientation system's activations: of the position ``p`` or of
        ``[u, p]``.
    eps : float, default=0.05
        Dimensionless stability margin of both parts.
    dynamics_prior : "auto" or float, default="auto"
        Weight of both parts' prior on their local systems (see
        :class:`StableLPVRegressor`; ``"auto"``: 0.003, both parts are 3-D);
        ``0``: maximum likelihood.
    warp : None, "auto" or int, default=None
        The position part's warp (see :class:`StableLPVRegressor`).
    max_iter : int, default=100
    tol : float, default=1e-3
    n_init : int, default=1
    solver : str, default="osqp"
    random_state : int, RandomState instance or None, default=None

    Attributes
    ----------
    attractor_ : ndarray of shape (7,)
        The goal pose ``[p*, q*]``, ``q*`` scalar-last with ``w >= 0``.
    position_model_ : StableLPVRegressor
        The position part, fitted on ``(p, v)``.
    orientation_model_ : StableLPVRegressor
        The orientation part, fitted on ``([u, p], u_dot)`` with attractor 0:
        its state ``u`` and scheduling parameters ``p`` (``scheduling="auto"``),
        or ``[u, p]`` (``scheduling="all"``, for ``scheduling="pose"`` here).
    lyapunov_matrix_ : ndarray of shape (3, 3)
        ``P`` of ``V_p`` (latent with a warp, see :class:`StableLPVRegressor`).
    orientation_lyapunov_matrix_ : ndarray of shape (3, 3)
        ``Q`` of ``u^T Q u``.
    stability_margin_ : float
        The smaller of the parts' certified dimensionless margins, ``>= eps``.
    certified_angle_ : float
        Every start closer than this angle (radians) to the goal orientation
        converges to the goal pose; ``pi`` for ``Q = I``.
    n_iter_ : int
        EM iterations of the longer of the two fits.
    converged_ : bool
        Both fits converged.
    n_features_in_ : int
        7.
    policy_ : PosePolicy
        What ``predict`` and ``simulate`` evaluate.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import PoseLPVRegressor, pose_velocities
    >>> from scipy.spatial.transform import Rotation
    >>> t = np.linspace(0, 1, 100)[:, None]
    >>> rng = np.random.default_rng(0)
    >>> demos = []
    >>> for start in ([0.3, 0.1, -0.2], [-0.2, 0.3, 0.1]):
    ...     p = np.exp(-4 * t) * start + 1e-4 * rng.standard_normal((100, 3))   # to the origin
    ...     q = Rotation.from_rotvec(np.exp(-4 * t) * [0.0, 0.0, 1.2]).as_quat()
    ...     demos.append(np.hstack([p, q]))
    >>> X = np.vstack(demos)
    >>> ids = np.repeat([0, 1], 100)
    >>> y = pose_velocities(X, 0.01, ids)
    >>> model = PoseLPVRegressor(n_components=2, random_state=0).fit(X, y, ids)
    >>> np.round(model.attractor_, 2) + 0.0              # the goal pose: origin, identity
    array([0., 0., 0., 0., 0., 0., 1.])
    >>> bool(model.stability_margin_ >= model.eps)
    True
    """

    _parameter_constraints = {
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "attractor": [None, "array-like"],
        "lyapunov": [StrOptions(set(LYAPUNOV_FORMS))],
        "orientation_lyapunov": [StrOptions(set(LYAPUNOV_FORMS))],
        "scheduling": [StrOptions(set(ORIENTATION_SCHEDULING))],
        "eps": [Interval(Real, 0, None, closed="neither")],
        "dynamics_prior": [StrOptions({"auto"}), Interval(Real, 0, None, closed="left")],
        "warp": [None, StrOptions({"auto"}), Interval(Integral, 0, None, closed="left")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="left")],
        "n_init": [Interval(Integral, 1, None, closed="left")],
        "solver": [str],
        "random_state": ["random_state"],
    }

    def __init__(self, n_components=7, *, attractor=None, lyapunov="learned",
                 orientation_lyapunov="identity", scheduling="position", eps=0.05,
                 dynamics_prior="auto", warp=None, max_iter=100, tol=1e-3, n_init=1,
                 solver="osqp", random_state=None):
        self.n_components = n_components
        self.attractor = attractor
        self.lyapunov = lyapunov
        self.orientation_lyapunov = orientation_lyapunov
        self.scheduling = scheduling
        self.eps = eps
        self.dynamics_prior = dynamics_prior
        self.warp = warp
        self.max_iter = max_iter
        self.tol = tol
        self.n_init = n_init
        self.solver = solver
        self.random_state = random_state

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sequence_ids=None):
        """Fit the pose policy to poses ``X`` and twists ``y``.

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)
            Position, then a unit quaternion scalar-last ``(x, y, z, w)`` (as
            ``scipy.spatial.transform.Rotation.as_quat()``).
        y : array-like of shape (n_samples, 6)
            Linear velocity, then angular velocity in the world frame
            (radians per time unit), e.g. from :func:`pose_velocities`.
        sequence_ids : array-like of shape (n_samples,), default=None
            Demonstration label of each sample (contiguous, in time order).
            With them the goal orientation's first estimate is the mean of
            the demonstrations' last orientations; without, of the
            orientations nearest the learned goal position.

        Returns
        -------
        self
        """
        with keep_state_on_failure(self), fitting_on_one_thread():
            return self._fit(X, y, sequence_ids)

    def _fit(self, X, y, sequence_ids):
        positions, quaternions, Y = check_pose_data(self, X, y)
        _, starts = check_sequence_ids(sequence_ids, len(positions))
        goal_quaternion = None if self.attractor is None else check_goal_pose(self.attractor)[1]
        check_position_motion(Y)
        _warn_if_paused(Y)
        position = as_part(StableLPVRegressor(**position_params(self.get_params(deep=False))),
                           POSITION_LABEL)
        position.fit(positions, Y[:, :3], sequence_ids)
        settings = orientation_params(self.get_params(deep=False), self.max_iter)
        first = None
        if goal_quaternion is None:
            ends = None if sequence_ids is None else starts[1:] - 1
            goal_quaternion, first = learn_goal_orientation(
                positions, quaternions, Y[:, 3:], sequence_ids, ends, position.attractor_,
                settings)
        # the final fit starts from the first one's responsibilities (the chart moved
        # by the small rotation between the two goals)
        orientation = fit_orientation(goal_quaternion, positions, quaternions, Y[:, 3:],
                                      sequence_ids, settings, warm_start=first)
        policy = PosePolicy(position.policy_, orientation.policy_, goal_quaternion,
                            self.scheduling)
        return self._publish_pose(policy, position, orientation,
                                  n_iter=max(position.n_iter_, orientation.n_iter_),
                                  converged=position.converged_ and orientation.converged_)

    def _publish_pose(self, policy, position, orientation, *, n_iter, converged):
        """Check the pair's certificate, then set every fitted attribute together."""
        margin = policy.margin()
        if not margin >= self.eps:  # each part checked its own; this keeps the pair honest
            raise ValueError(f"The pose policy's certified margin {margin:.6g} is below "
                             f"eps={self.eps}; nothing is repaired.")
        self.position_model_ = position
        self.orientation_model_ = orientation
        self.policy_ = policy
        self.attractor_ = policy.attractor
        self.lyapunov_matrix_ = position.lyapunov_matrix_
        self.orientation_lyapunov_matrix_ = orientation.lyapunov_matrix_
        self.stability_margin_ = margin
        self.certified_angle_ = policy.certified_angle()
        self.n_iter_ = int(n_iter)
        self.converged_ = bool(converged)
        self.n_features_in_ = 7
        return self

    def _poses(self, X):
        check_is_fitted(self)
        return split_poses(check_features(self, X))

    def predict(self, X):
        """The twist ``[v, omega]`` (world frame) at every pose.

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)

        Returns
        -------
        ndarray of shape (n_samples, 6)
        """
        positions, quaternions = self._poses(X)
        return self.policy_.twist(positions, quaternions)

    def score(self, X, y, sample_weight=None):
        """R^2 of the predicted twists, averaged uniformly over the 6 components.

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)
        y : array-like of shape (n_samples, 6)
        sample_weight : array-like of shape (n_samples,), default=None

        Returns
        -------
        float
        """
        from sklearn.metrics import r2_score

        y_pred = self.predict(X)
        with sklearn_lock():
            return r2_score(y, y_pred, sample_weight=sample_weight)

    def lyapunov_value(self, X):
        """The certificate ``V = V_p(p) + u^T Q u`` at every pose.

        Parameters
        ----------
        X : array-like of shape (n_samples, 7)

        Returns
        -------
        ndarray of shape (n_samples,)
        """
        positions, quaternions = self._poses(X)
        return self.policy_.lyapunov_value(positions, quaternions)

    def velocity_at(self, pose):
        """The twist at one pose, with only the checks a control loop can afford.

        Parameters
        ----------
        pose : array-like of shape (7,)
            Position, then a unit quaternion (scalar-last; normalized here).

        Returns
        -------
        ndarray of shape (6,)
        """
        policy = getattr(self, "policy_", None)
        if policy is None:
            check_is_fitted(self)
        pose = np.array(pose, dtype=float)
        if pose.shape != (7,):
            raise ValueError(f"velocity_at takes one pose of shape (7,), got an array of "
                             f"shape {pose.shape}; use predict for many poses.")
        norm = np.sqrt(pose[3:] @ pose[3:])
        if not (np.isfinite(pose).all() and norm > 0):
            raise ValueError("pose contains NaN or infinity, or a zero quaternion.")
        pose[3:] /= norm
        return policy.twist_at(pose)

    def simulate(self, x0, *, dt=None, n_steps=None, method="euler"):
        """Roll out the pose policy; the orientation is integrated on the rotation group.

        Parameters
        ----------
        x0 : array-like of shape (7,) or (n_starts, 7)
            Start poses (quaternions normalized here).
        dt : float
        n_steps : int
        method : {"euler", "rk4"}, default="euler"
            ``"euler"``: ``Exp(dt omega) q``; ``"rk4"``: fourth order in the
            chart around the current orientation (see
            :meth:`~lpv_estimators.policy.pose.PosePolicy.step`).

        Returns
        -------
        ndarray of shape (n_starts, n_steps + 1, 7)
            Poses; unit quaternions, each step in the previous one's hemisphere.
        """
        dt, n_steps = check_rollout_args(dt, n_steps, method, type(self).__name__)
        check_is_fitted(self)
        positions, quaternions = check_poses(np.atleast_2d(x0), name="x0")
        dt_max = min(self.position_model_.max_stable_step(method),
                     self.orientation_model_.max_stable_step(method))
        check_step(dt, dt_max, method)
        with np.errstate(all="ignore"):  # a divergence raises below
            paths = self.policy_.rollout(np.hstack([positions, quaternions]), dt, n_steps,
                                         method)
        raise_if_diverged(paths[..., :3], dt, dt_max, self.attractor_[None, :3])
        return paths

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = False
        tags.regressor_tags.poor_score = True
        return tags
