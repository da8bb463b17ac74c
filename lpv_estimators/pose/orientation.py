"""The orientation part of a pose policy: its goal, its stable LPV system and its termination.

Shared by :class:`~lpv_estimators.PoseLPVRegressor` (one goal pose) and
:class:`~lpv_estimators.PoseHMMSequencer` (one goal pose per subtask, each
orientation system in the tangent chart at its own goal orientation).
"""

import numpy as np

from ..hmm.termination import (
    TERMINATION_FRACTION, clip_eigenvalues, fit_termination_precision, step_lengths,
    termination_cap,
)
from ..lpv.estimator import StableLPVRegressor
from ..policy.pose import chart_log, chart_velocity, orientation_alpha
from ..policy.rotations import left_jacobian_inverse, quaternion_multiply, rotation_exp
from .goal import rest_orientation
from .validation import check_goal_pose

#: the prior's smallest termination radius on orientation (radians)
TERMINATION_ANGLE = np.radians(1.0)
#: what each part's attractor is, in the warning that LPV-EM's is not kept
POSITION_LABEL = "goal position"
ORIENTATION_LABEL = ("goal orientation (in the chart at the demonstrations' mean end "
                     "orientation, radians)")

__all__ = ["as_part", "fit_orientation", "fit_orientation_termination",
           "learn_goal_orientation", "orientation_log_likelihood"]


def as_part(estimator, label, report=True):
    """``estimator`` (a :class:`~lpv_estimators.StableLPVRegressor`) set up as a part of a
    pose policy: its attractor called ``label`` in the warning that LPV-EM's is not kept,
    its pauses not warned about (each part drops its own rest samples: a pause of one part
    is motion of the other; the pose policy warns about the pauses of both), and, where
    not ``report`` (an intermediate fit, the final one reports), no ConvergenceWarnings.
    Per-instance switches, unlike a warnings filter safe in concurrent fits."""
    estimator._attractor_label = label
    estimator._warn_pauses = False
    estimator._warn_convergence = report
    return estimator


def position_params(pose_params):
    """The position system's :class:`~lpv_estimators.StableLPVRegressor` parameters.

    From a pose estimator's own (``get_params()``): the shared settings, its
    ``lyapunov`` and ``warp``, and the position of a given goal pose
    (``attractor``, validated) or None. Fitting and loading a pose policy build
    the position estimator from the same dictionary.
    """
    p = pose_params
    goal = None if p["attractor"] is None else check_goal_pose(p["attractor"])[0]
    return dict(n_components=p["n_components"], eps=p["eps"],
                dynamics_prior=p["dynamics_prior"], max_iter=p["max_iter"],
                tol=p["tol"], n_init=p["n_init"], solver=p["solver"],
                random_state=p["random_state"], lyapunov=p["lyapunov"], warp=p["warp"],
                attractor=goal)


def orientation_params(pose_params, max_iter):
    """The orientation system's :class:`~lpv_estimators.StableLPVRegressor` parameters.

    From a pose estimator's own (``get_params()``: ``n_components``, ``eps``,
    ``dynamics_prior``, ``tol``, ``n_init``, ``solver``, ``random_state``,
    ``orientation_lyapunov``, ``scheduling``; a pose sequencer has no
    ``dynamics_prior``: its subtasks keep the paper's step, 0) and the
    orientation fit's ``max_iter``; the attractor is the chart's origin ``u = 0``
    and there is no warp. Fitting and loading a pose policy build the orientation
    estimator from the same dictionary.
    """
    p = pose_params
    return dict(n_components=p["n_components"], eps=p["eps"],
                dynamics_prior=p.get("dynamics_prior", 0.0), max_iter=max_iter, tol=p["tol"],
                n_init=p["n_init"], solver=p["solver"], random_state=p["random_state"],
                lyapunov=p["orientation_lyapunov"],
                scheduling="auto" if p["scheduling"] == "position" else "all",
                attractor=np.zeros(3), warp=None)


def fit_orientation(goal, positions, quaternions, omega, sequence_ids, settings, *,
                    learn_goal=False, warm_start=None, report=True):
    """LPV-EM of ``u_dot`` in the chart around ``goal``, scheduled on the position.

    Parameters
    ----------
    goal : ndarray of shape (4,)
        The chart's centre ``q*`` (unit, scalar-last).
    positions, quaternions, omega : ndarrays of shape (n, 3), (n, 4), (n, 3)
    sequence_ids : array-like of shape (n,) or None
    settings : dict
        :class:`~lpv_estimators.StableLPVRegressor` parameters
        (:func:`orientation_params`).
    learn_goal : bool, default=False
        Learn the attractor in the chart (else it is ``u = 0``, the goal).
    warm_start : StableLPVRegressor, optional
        A fitted orientation system to start from.
    report : bool, default=True
        Issue the fit's ConvergenceWarnings (False: an intermediate fit).

    Returns
    -------
    StableLPVRegressor
        Fitted on ``([u, p], u_dot)``.
    """
    u = chart_log(goal, quaternions)
    u_dot = chart_velocity(goal, u, omega)
    if not np.any(np.linalg.norm(u_dot, axis=1) > 0):
        raise ValueError("The angular velocities in y are all zero: there is no "
                         "orientation motion to learn; fit StableLPVRegressor on the "
                         "positions.")
    settings = dict(settings, attractor=None if learn_goal else np.zeros(3), warp=None)
    if warm_start is None:
        orientation = StableLPVRegressor(**settings)
    else:
        orientation = warm_start.set_params(warm_start=True, **settings)
    as_part(orientation, ORIENTATION_LABEL, report)
    orientation.fit(np.hstack([u, positions]), u_dot, sequence_ids)
    return orientation.set_params(warm_start=False)


def orientation_log_likelihood(model, goal, scheduling, positions, quaternions, omega):
    """``log P(omega | p, q)`` under an orientation system fitted in the chart at ``goal``.

    The system's ``log P(alpha, u_dot | u)`` (``score_samples``) less its
    ``log P(alpha)``, plus ``log |det J_l(u)^-1|``: the density of the angular
    velocity ``omega`` itself (``u_dot = J_l(u)^-1 R(q*)^T omega``), so systems
    in different charts compare. Shape (n_samples,).
    """
    u = chart_log(goal, quaternions)
    joint = model.score_samples(np.hstack([u, positions]), chart_velocity(goal, u, omega))
    alpha = orientation_alpha(scheduling, positions, u)
    log_det = np.linalg.slogdet(left_jacobian_inverse(u))[1]
    return joint - model.policy_.log_density(alpha) + log_det


def learn_goal_orientation(positions, quaternions, omega, sequence_ids, ends, goal_position,
                           settings):
    """The goal orientation where the demonstrations come to rest and their rotations lead.

    First the mean orientation where the demonstrations end
    (:func:`~lpv_estimators.pose.goal.rest_orientation`; ``ends`` their last
    samples, or None: the samples nearest ``goal_position``), then LPV-EM's
    attractor of the orientation system fitted in the chart around it, so
    demonstrations that stop short of the goal orientation do not bias it.

    Where the demonstrated rotations do not head for LPV-EM's attractor
    (an orientation held still for part of the motion can pull it back to
    the start, see :mod:`~lpv_estimators.lpv.heading`) the orientation
    system falls back to the mean end, and so does the goal.

    Returns
    -------
    goal : ndarray of shape (4,)
    first : StableLPVRegressor
        The fit with the learned attractor, the final fit's warm start.
    """
    rest = rest_orientation(positions, quaternions, goal_position, ends)
    first = fit_orientation(rest, positions, quaternions, omega, sequence_ids, settings,
                            learn_goal=True, report=False)
    return quaternion_multiply(rest, rotation_exp(first.attractor_)), first


def fit_orientation_termination(u, position_form, moving_on, staying, starts, prior_weight,
                                fit=True):
    """The precision ``T`` of a pose subtask's termination on orientation.

    The subtask ends with ``P(b=1 | s, p, q) = exp(-q_p(p) - u^T T u)``, ``u``
    the rotation vector from its goal orientation and ``q_p`` its termination's
    (fixed) position term, so it is 1 at the goal pose (eq. 18). ``T``
    maximizes the Bernoulli log-likelihood of the subtask's pieces handing
    over where they do (``moving_on``, events of weight 1) and staying at
    their other samples (``staying``), with the weak prior of the position's
    termination (:func:`~lpv_estimators.hmm.termination.fit_termination_precision`):
    centred on ``TERMINATION_FRACTION**2`` times the spread of ``u`` plus
    ``TERMINATION_ANGLE**2`` (1 degree: a direction the demonstrations never
    turn in does not ask for a sharper arrival), its eigenvalues capped where
    the samples stop resolving the arrival.

    Parameters
    ----------
    u : ndarray of shape (n, 3)
        The subtask's samples in its chart (radians), pieces in time order.
    position_form : ndarray of shape (n,)
        ``q_p`` at the samples.
    moving_on, staying : ndarrays of shape (n,) of bool
        The hand-over samples, and the samples followed by one of the same
        piece (a piece's last sample is neither when its demonstration ends).
    starts : ndarray of int
        First sample of each piece, then ``n``.
    prior_weight : float
    fit : bool, default=True
        False: the initial precision (a subtask that never ends).

    Returns
    -------
    ndarray of shape (3, 3)
        ``T`` in 1 / rad^2.
    """
    cov = TERMINATION_FRACTION ** 2 * np.atleast_2d(np.cov(u.T)) \
        + TERMINATION_ANGLE ** 2 * np.eye(3)
    piece_end = np.zeros(len(u), dtype=bool)
    piece_end[starts[1:] - 1] = True
    cap = termination_cap(step_lengths(u, starts), piece_end, np.ones(len(u), dtype=bool), 3)
    P0 = clip_eigenvalues(np.linalg.inv(cov), cap)
    if not fit or not moving_on.any():
        return P0
    return fit_termination_precision(u, moving_on.astype(float), staying.astype(float), P0,
                                     cov, prior_weight, max_eig=cap, offset=position_form)
