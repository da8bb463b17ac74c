"""Reference evaluator of an exported policy: numpy only, no scikit-learn.

This file is the executable definition of the policy schema written by
:func:`lpv_estimators.export.to_dict` (``schema_version`` 2; it also runs
version-1 policies, whose blocks have no ``lyapunov_matrix``: ``P = I``). It imports
nothing but numpy and the standard library, so it can be copied next to a
controller, and it is short enough to be read as the specification of a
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
"""

import math

import numpy as np

__all__ = ["SequenceController", "lyapunov_matrix", "mixture_velocity", "scheduling_vector"]

_READABLE_VERSIONS = (1, 2)


def _log_gaussians(a, means, covariances):
    """``log N(a | mu_c, Sigma_c)`` for every component, shape (C,)."""
    m = means.shape[1]
    out = np.empty(means.shape[0])
    for c in range(means.shape[0]):
        L = np.linalg.cholesky(covariances[c])        # Sigma_c = L L^T
        z = np.linalg.solve(L, a - means[c])         # (L^{-1} (a - mu_c))
        log_det = 2.0 * np.sum(np.log(np.diag(L)))
        out[c] = -0.5 * (m * math.log(2.0 * math.pi) + log_det + z @ z)
    return out


def _log_sum_exp(v):
    top = np.max(v)
    if not np.isfinite(top):
        return top
    return top + math.log(np.sum(np.exp(v - top)))


def scheduling_vector(policy, features):
    """The scheduling vector ``alpha`` of one feature row (schema field ``"scheduling"``).

    ``"state"``: ``alpha = x`` (quasi-LPV); ``"extra_columns"``: the
    columns after the ``n_state`` state columns; ``"all_columns"``: the whole
    row.
    """
    features = np.asarray(features, dtype=float)
    n = policy["n_state"]
    mode = policy["scheduling"]
    if mode == "state":
        return features[:n]
    if mode == "extra_columns":
        return features[n:]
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


def _mixture_velocity_and_log_density(block, x, alpha):
    attractor, A, weights, means, covariances = _mixture(block)
    log_p = np.log(weights) + _log_gaussians(alpha, means, covariances)
    log_density = _log_sum_exp(log_p)                 # log P(alpha)
    h = np.exp(log_p - np.max(log_p))
    h = h / np.sum(h)                                 # activations h_c(alpha)
    velocity = -np.einsum("c,cij,j->i", h, A, x - attractor)
    return velocity, log_density


def mixture_velocity(block, x, alpha=None):
    """Eq. 6 for one state: ``-sum_c h_c(alpha) A_c (x - x*)``.

    Parameters
    ----------
    block : dict
        A mixture block: ``policy["policy"]`` of a mixture policy, or one
        entry of ``policy["policy"]["subtasks"]`` of a sequence policy.
    x : array-like of shape (n_state,)
    alpha : array-like of shape (n_alpha,) or None
        None means ``alpha = x`` (quasi-LPV).

    Returns
    -------
    ndarray of shape (n_state,)
    """
    x = np.asarray(x, dtype=float)
    alpha = x if alpha is None else np.asarray(alpha, dtype=float)
    return _mixture_velocity_and_log_density(block, x, alpha)[0]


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
        If ``policy`` is not an ``"HMMLPVSequencer"`` policy or its
        ``schema_version`` is not 1 or 2.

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
        if policy.get("estimator") != "HMMLPVSequencer":
            raise ValueError("SequenceController needs an exported HMMLPVSequencer.")
        version = policy.get("schema_version")
        if isinstance(version, bool) or version not in _READABLE_VERSIONS:
            raise ValueError(f"Unsupported schema_version {version!r}; SequenceController "
                             f"knows versions {_READABLE_VERSIONS}.")
        p = policy["policy"]
        self.n_state = policy["n_state"]
        self.topology = p["topology"]
        self.subtasks = p["subtasks"]
        self.attractors = np.array([s["attractor"] for s in self.subtasks], dtype=float)
        self.lyapunov_matrices = np.array(
            [lyapunov_matrix(s, self.n_state) for s in self.subtasks], dtype=float)
        self.term_means = np.asarray(p["termination_means"], dtype=float)
        self.term_precisions = np.linalg.inv(
            np.asarray(p["termination_covariances"], dtype=float))
        with np.errstate(divide="ignore"):
            self.log_start = np.log(np.asarray(p["startprob"], dtype=float))
        sim = policy["simulation"]
        self.eps_corr = float(sim["eps_corr"])
        self.min_rate = float(sim["min_rate"] if min_rate is None else min_rate)
        self.switch_tol = float(sim["switch_tol"] if switch_tol is None else switch_tol)
        self.subtask = None

    def _successor(self, s):
        S = len(self.subtasks)
        if self.topology == "periodic":
            return (s + 1) % S
        return s + 1 if s + 1 < S else None

    def _log_termination(self, s, x):
        d = x - self.term_means[s]
        q = max(float(d @ self.term_precisions[s] @ d), 1e-300)
        return -q, math.log(-math.expm1(-q))          # log P(b=1), log P(b=0)

    def _subtask(self, s, x):
        return _mixture_velocity_and_log_density(self.subtasks[s], x, x)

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
        x0 = np.asarray(x0, dtype=float)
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
        x = np.asarray(x, dtype=float)
        curr, nxt = self.subtask, self.next
        f_c, e_c = self._subtask(curr, x)
        if nxt is None:
            self.log_h = [0.0, -math.inf]
            v = f_c
        else:
            f_n, e_n = self._subtask(nxt, x)
            log_end, log_stay = self._log_termination(curr, x)
            w_curr = self.log_h[0] + e_c + log_stay
            w_next = np.logaddexp(self.log_h[0] + e_c + log_end, self.log_h[1] + e_n)
            norm = np.logaddexp(w_curr, w_next)
            if np.isfinite(norm):                     # else: keep the weights
                self.log_h = [w_curr - norm, w_next - norm]
            v = math.exp(self.log_h[0]) * f_c + math.exp(self.log_h[1]) * f_n
        # eq. 19: stabilizing input towards the current attractor, in the
        # metric of the current subtask's P (V_curr = l^T P l)
        P = self.lyapunov_matrices[curr]
        ell = self.attractors[curr] - x
        Pl = P @ ell
        proj, sq = float(Pl @ v), float(ell @ Pl)     # l^T P v, l^T P l
        speed_sq = float(v @ (P @ v))                 # v^T P v
        stalled = speed_sq < self.min_rate ** 2 * sq
        self.corrected = (proj <= 0 or stalled) and sq > 0
        if self.corrected:
            v_perp = v - (proj / sq) * ell            # P-orthogonal to l
            cap = math.sqrt(self.eps_corr * dt * sq) / dt
            norm_perp = math.sqrt(max(float(v_perp @ (P @ v_perp)), 0.0))
            shrink = cap / max(norm_perp, 1e-300) if norm_perp > cap else 1.0
            v = shrink * v_perp + self.eps_corr * ell
        # eq. 17: hand over when the next subtask holds all the weight
        if nxt is not None and self.log_h[1] >= math.log1p(-self.switch_tol):
            self.subtask = nxt
            self.next = self._successor(nxt)
            self.log_h = [0.0, -math.inf]
        return v
