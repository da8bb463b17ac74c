"""Reference evaluator of an exported policy: numpy only, no scikit-learn.

This file is the executable definition of the policy schema written by
:func:`lpv_estimators.export.to_dict` (``schema_version`` 3, whose
``StableLPVRegressor`` block may carry a ``"warp"``; it also runs version-2 and
version-1 policies, whose blocks have no ``lyapunov_matrix``: ``P = I``). It and
the modules it calls (this folder, ``lpv_estimators/policy/``) import nothing but
numpy and the standard library, so the folder can be copied next to a
controller; it is short enough to be read as the specification of a
C++ / ROS port. Every quantity it uses comes from the exported dictionary;
the test suite checks that it reproduces the estimators' ``predict`` and
``simulate`` to rounding error.

Notation (paper: Medina & Billard, CoRL 2017)::

    x      state xi, shape (n,)               alpha  scheduling vector, shape (m,)
    h_c    activation of component c:  h_c = pi_c N(alpha | mu_c, Sigma_c) / sum_j (...)
    f(x)   = -sum_c h_c(alpha) A_c (x - x*)                              (eq. 6)
    P      Lyapunov matrix of a mixture block: V(x) = (x - x*)^T P (x - x*),
           A_c^T P + P A_c >= eps P; |u|_P = sqrt(u^T P u)

Mixture policies (``"StableLPVRegressor"``, ``"SEDSRegressor"``) are ``f``.
A sequence policy (``"HMMLPVSequencer"``) holds one mixture per subtask and
a termination policy ``P(b=1 | s, x) = exp(-(x - mu_b,s)^T Sigma_b,s^{-1}
(x - mu_b,s))`` (eq. 14); :class:`SequenceController` runs it exactly as
``HMMLPVSequencer.simulate`` does (eq. 15-19).

This module evaluates the schema and calls the equations where they live, the
functions the estimators' policies call too: eq. 6 in ``mixture.py`` (with
``gaussian.py``), eq. 14-19 step by step in ``sequence.py``, the certificate's
whitened margins in ``lyapunov.py``, the warp in ``warp.py``.

A policy file is untrusted input: :func:`~.schema.check_policy` (in
:mod:`.schema`, with the schema's constants and limits) validates an exported
dictionary before anything evaluates it; :class:`SequenceController` calls it.
"""

import math

import numpy as np

from .gaussian import cholesky_precisions
from .pose import pose_twist as _pose_twist
from .mixture import velocity, velocity_and_log_density
from .json_values import _is_real, _real
from .schema import READABLE_VERSIONS, check_policy
from .sequence import (
    expected_dynamics, hands_over, log_termination, pair_filter, stabilizing_input, successors,
)
from .warp import TranslationWarp

__all__ = ["SequenceController", "lyapunov_matrix", "mixture_velocity", "pose_twist",
           "scheduling_vector"]


def scheduling_vector(policy, features):
    """The scheduling vector ``alpha`` of a feature row (schema field ``"scheduling"``).

    ``"state"``: ``alpha = x`` (quasi-LPV); ``"extra_columns"``: the
    columns after the ``n_state`` state columns; ``"all_columns"``: the whole
    row. ``features`` is one row (n_features,) or one per row (N, n_features).
    """
    features = np.asarray(features, dtype=float)
    n = policy["n_state"]
    mode = policy["scheduling"]
    if mode == "state":
        return features[..., :n]
    if mode == "extra_columns":
        return features[..., n:]
    if mode == "all_columns":
        return features
    raise ValueError(f"Unknown scheduling mode {mode!r}.")


def _mixture(block):
    """The arrays of one mixture block of the schema."""
    return (np.asarray(block["attractor"], dtype=float),
            np.asarray(block["A"], dtype=float),
            np.asarray(block["weights"], dtype=float),
            np.asarray(block["means"], dtype=float),
            np.asarray(block["covariances"], dtype=float))


def lyapunov_matrix(block, n):
    """The Lyapunov matrix ``P`` of a mixture block, shape (n, n).

    Schema version 2 stores it as ``"lyapunov_matrix"``; a version-1 block
    has none and is certified in the identity form, ``P = I``. ``P`` does not
    enter eq. 6, only the stabilizing input of a sequence (eq. 19).
    """
    if "lyapunov_matrix" not in block:
        return np.eye(n)
    return np.asarray(block["lyapunov_matrix"], dtype=float)


def _mixture_velocity_and_log_density(block, x, alpha, precisions_chol=None):
    """Eq. 6 and ``log P(alpha)`` at one state (n,) or at every row of (N, n)."""
    attractor, A, weights, means, covariances = _mixture(block)
    if precisions_chol is None:
        precisions_chol = cholesky_precisions(covariances)
    states, alphas = np.atleast_2d(x), np.atleast_2d(alpha)
    velocity, log_density = velocity_and_log_density(states, alphas, attractor, A, weights,
                                                     means, precisions_chol)
    if np.ndim(x) == 1:
        return velocity[0], float(log_density[0])
    return velocity, log_density


def mixture_velocity(block, x, alpha=None):
    """Eq. 6 for one state: ``-sum_c h_c(alpha) A_c (x - x*)``.

    Parameters
    ----------
    block : dict
        A mixture block: ``policy["policy"]`` of a mixture policy, or one
        entry of ``policy["policy"]["subtasks"]`` of a sequence policy.
    x : array-like of shape (n_state,) or (n_points, n_state)
        One state, or one state per row.
    alpha : array-like of shape (n_alpha,) or (n_points, n_alpha), or None
        None means ``alpha = x`` (quasi-LPV; with a warp, ``alpha = Phi(x)``,
        so pass None, not ``x``, for a quasi-LPV warped block).

    Returns
    -------
    ndarray of shape (n_state,) or (n_points, n_state)

    Notes
    -----
    Far from every component (``|alpha|`` from about 1e154, where the squared
    Mahalanobis distances overflow) the activations are their limit: 1 at the
    component nearest in its own metric, 0 elsewhere; a component without
    weight contributes nothing. ``predict`` of the estimators does the same,
    so the two agree everywhere.
    """
    x = np.asarray(x, dtype=float)
    if "warp" in block:
        return _warped_velocity(block, x, alpha)
    alpha = x if alpha is None else np.asarray(alpha, dtype=float)
    v = _block_velocity(block, np.atleast_2d(x), np.atleast_2d(alpha))
    return v[0] if np.ndim(x) == 1 else v


def _block_velocity(block, states, alphas):
    """Eq. 6 at every row (as ``predict`` evaluates it)."""
    attractor, A, weights, means, covariances = _mixture(block)
    return velocity(states, alphas, attractor, A, weights, means,
                    cholesky_precisions(covariances))


def _warped_velocity(block, x, alpha):
    """``J_Phi(x)^{-1} f(Phi(x))`` of a block with a warp (schema version 3)."""
    warp = block["warp"]
    if not isinstance(warp, TranslationWarp):
        warp = TranslationWarp(warp["centers"], np.reshape(warp["widths"], -1),
                               warp["displacements"])
    states = np.atleast_2d(x)
    alphas = None if alpha is None else np.atleast_2d(np.asarray(alpha, dtype=float))

    def latent(z):
        return _block_velocity(block, z, z if alphas is None else alphas)

    v = warp.pull_back(states, latent)[1]
    return v[0] if np.ndim(x) == 1 else v


def pose_twist(policy, poses):
    """The twist ``[v, omega]`` (world frame) of an exported pose policy.

    Parameters
    ----------
    policy : dict
        An exported ``"PoseLPVRegressor"`` policy (validated here).
    poses : array-like of shape (7,) or (n_points, 7)
        Position, then a unit quaternion scalar-last (normalized here).

    Returns
    -------
    ndarray of shape (6,) or (n_points, 6)
    """
    checked = check_policy(policy)
    if checked["estimator"] != "PoseLPVRegressor":
        raise ValueError("pose_twist evaluates PoseLPVRegressor policies; got "
                         f"{checked['estimator']!r}.")
    P = np.asarray(poses, dtype=float)
    rows = np.atleast_2d(P)
    if rows.ndim != 2 or rows.shape[1] != 7 or not np.all(np.isfinite(rows)):
        raise ValueError(f"poses must be finite, of shape (7,) or (n_points, 7); got "
                         f"{P.shape}.")
    norms = np.linalg.norm(rows[:, 3:], axis=1, keepdims=True)
    if not np.all(norms > 0):
        raise ValueError("poses hold a zero quaternion.")
    position, orientation = checked["blocks"]
    twist = _pose_twist(rows[:, :3], rows[:, 3:] / norms, checked["goal_quaternion"],
                        lambda p, _: mixture_velocity(position, p),
                        lambda u, alpha: mixture_velocity(orientation, u, alpha),
                        checked["scheduling"])
    return twist[0] if P.ndim == 1 else twist


class SequenceController:
    """Motion generation of an exported HMM-LPV policy (eq. 15-19), one state at a time.

    Call :meth:`reset` with the start state, then :meth:`velocity` once per
    control period ``dt`` with the measured state; integrate (or send to
    the robot) the returned velocity. :attr:`subtask` is the current
    subtask ``s_curr``, :attr:`corrected` whether the stabilizing input
    was active in the last call.

    Per call, with ``s_curr`` and its successor ``s_next`` (none for the
    last subtask of a left-to-right policy):

    1. filter (eq. 16 restricted to ``{s_curr, s_next}``)::

           w_curr = h_curr + log P(x | s_curr) + log(1 - P(b=1 | s_curr, x))
           w_next = logaddexp(h_curr + log P(x | s_curr) + log P(b=1 | s_curr, x),
                              h_next + log P(x | s_next))
           (h_curr, h_next) = (w_curr, w_next) - logaddexp(w_curr, w_next)

       with ``log P(x | s)`` the log-density of subtask ``s``'s mixture of
       ``alpha``; without a successor ``(h_curr, h_next) = (0, -inf)``;
    2. expected dynamics (eq. 15): ``v = e^h_curr f_curr(x) + e^h_next f_next(x)``;
    3. stabilizing input (eq. 19) in the metric of the current subtask's
       Lyapunov matrix ``P`` (``P = I`` when the block has no
       ``lyapunov_matrix``), ``l = x*_curr - x``, ``<u, w> = u^T P w``,
       ``|u|_P^2 = <u, u>``: if ``<l, v> <= 0`` or ``|v|_P < min_rate |l|_P``
       (and ``l != 0``), ``v <- shrink * v_perp + eps_corr * l`` with
       ``v_perp = v - (<l, v> / |l|_P^2) l`` (so ``<l, v_perp> = 0``),
       ``shrink = min(1, cap / |v_perp|_P)``, ``cap = sqrt(eps_corr dt |l|_P^2) / dt``;
    4. subtask logic (eq. 17): if ``h_next >= log(1 - switch_tol)``,
       ``s_curr <- s_next``, ``s_next <- successor``, ``(h_curr, h_next) <- (0, -inf)``.

    The first subtask is ``argmax_s log startprob_s + log P(x0 | s)``.

    Parameters
    ----------
    policy : dict
        An exported ``"HMMLPVSequencer"`` policy (see
        :func:`lpv_estimators.export.to_dict`).
    min_rate : float or None, default=None
        None: the exported ``simulation["min_rate"]``.
    switch_tol : float or None, default=None
        None: the exported ``simulation["switch_tol"]``.

    Raises
    ------
    ValueError
        If ``policy`` is not an ``"HMMLPVSequencer"`` policy, its
        ``schema_version`` is not 1 or 2, or it fails :func:`check_policy`
        (a missing or unknown key, a wrong type, shape or size, a value out
        of range, a stability certificate that does not hold), or
        ``min_rate`` / ``switch_tol`` are out of range.

    Attributes
    ----------
    subtask : int or None
        Current subtask ``s_curr`` (None before :meth:`reset`).
    corrected : bool
        Whether the stabilizing input was active in the last :meth:`velocity`.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators import HMMLPVSequencer
    >>> from lpv_estimators.datasets import make_lasa_sequence
    >>> from lpv_estimators.export import SequenceController, to_dict
    >>> seq = make_lasa_sequence(["Angle", "CShape"], subsample=20, random_state=0)
    >>> model = HMMLPVSequencer(n_subtasks=2, n_components=3, random_state=0)
    >>> model = model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    >>> controller = SequenceController(to_dict(model))
    >>> x = seq.data[0]
    >>> controller.reset(x)
    0
    >>> for _ in range(2000):                  # 20 s at 100 Hz
    ...     x = x + 0.01 * controller.velocity(x, 0.01)
    >>> controller.subtask, bool(np.linalg.norm(x - model.attractors_[-1]) < 1e-3)
    (1, True)
    """

    def __init__(self, policy, *, min_rate=None, switch_tol=None):
        if not isinstance(policy, dict) or policy.get("estimator") != "HMMLPVSequencer":
            raise ValueError("SequenceController needs an exported HMMLPVSequencer.")
        version = policy.get("schema_version")
        if isinstance(version, bool) or version not in READABLE_VERSIONS:
            raise ValueError(f"Unsupported schema_version {version!r}; SequenceController "
                             f"knows versions {READABLE_VERSIONS}.")
        checked = check_policy(policy)              # untrusted input: ValueError, no repair
        seq, sim = checked["sequence"], checked["simulation"]
        self.n_state = checked["n_state"]
        self.topology = seq["topology"]
        self.subtasks = checked["blocks"]            # validated float arrays per subtask
        self.attractors = np.array([s["attractor"] for s in self.subtasks], dtype=float)
        self.lyapunov_matrices = np.array(
            [lyapunov_matrix(s, self.n_state) for s in self.subtasks], dtype=float)
        self.term_means = seq["termination_means"]
        self.term_precisions = np.linalg.inv(seq["termination_covariances"])
        with np.errstate(divide="ignore"):
            self.log_start = np.log(seq["startprob"])
        self.eps_corr = sim["eps_corr"]
        self.min_rate = (sim["min_rate"] if min_rate is None
                         else _real(min_rate, "min_rate", low=0.0))
        self.switch_tol = (sim["switch_tol"] if switch_tol is None
                           else _real(switch_tol, "switch_tol", low=0.0, high=1.0,
                                      closed=False))
        self.precisions_chol = [cholesky_precisions(s["covariances"]) for s in self.subtasks]
        self.subtask = None

    def _state(self, x, name):
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_state,):
            raise ValueError(f"{name} must have shape ({self.n_state},), got {x.shape}.")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} must be finite.")
        return x

    def _successor(self, s):
        nxt = int(successors(len(self.subtasks), self.topology)[s])
        return None if nxt < 0 else nxt

    def _subtask(self, s, x):
        return _mixture_velocity_and_log_density(self.subtasks[s], x, x, self.precisions_chol[s])

    def reset(self, x0):
        """Start a new motion at ``x0``.

        Parameters
        ----------
        x0 : array-like of shape (n_state,)

        Returns
        -------
        int
            The first subtask, ``argmax_s log startprob_s + log P(x0 | s)``.
        """
        x0 = self._state(x0, "x0")
        scores = [self.log_start[s] + self._subtask(s, x0)[1]
                  for s in range(len(self.subtasks))]
        self.subtask = int(np.argmax(scores))
        self.next = self._successor(self.subtask)
        self.log_h = [0.0, -math.inf]
        self.corrected = False
        return self.subtask

    def velocity(self, x, dt):
        """Commanded velocity at the measured state ``x`` (one control period).

        Updates the filter, :attr:`corrected` and (eq. 17) :attr:`subtask`.

        Parameters
        ----------
        x : array-like of shape (n_state,)
        dt : float
            Control period; it enters the discrete-time safeguard of the
            stabilizing input.

        Returns
        -------
        ndarray of shape (n_state,)
        """
        if self.subtask is None:
            raise RuntimeError("Call reset(x0) first.")
        x = self._state(x, "x")
        if not (_is_real(dt) and dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}.")
        curr, nxt = self.subtask, self.next
        has_next = np.array([nxt is not None])
        f_c, e_c = self._subtask(curr, x)
        f_n, e_n = (f_c, e_c) if nxt is None else self._subtask(nxt, x)
        log_end, log_stay = log_termination(x[None], self.term_means[curr:curr + 1],
                                            self.term_precisions[curr:curr + 1])
        log_h = pair_filter(np.array([self.log_h]), e_c, e_n, log_end[:, 0], log_stay[:, 0],
                            has_next)
        v = expected_dynamics(log_h, f_c[None], f_n[None])
        # eq. 19: stabilizing input towards the current attractor, in the
        # metric of the current subtask's P (V_curr = l^T P l)
        v, corrected = stabilizing_input(
            v, (self.attractors[curr] - x)[None], self.lyapunov_matrices[curr][None],
            eps_corr=self.eps_corr, min_rate=self.min_rate, dt=dt)
        self.corrected = bool(corrected[0])
        self.log_h = [float(log_h[0, 0]), float(log_h[0, 1])]
        # eq. 17: hand over when the next subtask holds all the weight
        if hands_over(log_h, has_next, self.switch_tol)[0]:
            self.subtask = nxt
            self.next = self._successor(nxt)
            self.log_h = [0.0, -math.inf]
        v = v[0]
        return v
