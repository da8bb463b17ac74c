"""Fitted-policy objects: the arrays of a fitted model and the equations it evaluates.

* :class:`MixturePolicy` -- one stable Gaussian-mixture LPV system, eq. 6
  (:mod:`.mixture`):
  ``xi_dot = -sum_c h_c(alpha) A_c (xi - xi*)`` with the activations
  ``h_c(alpha) = pi_c N(alpha | mu_c, Sigma_c) / sum_j pi_j N(alpha | mu_j, Sigma_j)``,
  certified by ``A_c^T P + P A_c >= eps P``.
* :class:`SequencePolicy` -- an HMM-LPV task sequence: its subtasks (each a
  :class:`MixturePolicy`), the termination of eq. 14
  ``P(b=1 | s, xi) = exp(-(xi - mu_b,s)^T Sigma_b,s^{-1} (xi - mu_b,s))`` and the
  topology rules (the successor of each subtask, the transition matrix; :mod:`.sequence`).

The estimators hold their policy as ``policy_`` and expose its arrays as their
``*_`` attributes; export and plotting work from it. The equations themselves
are pure functions in :mod:`.mixture` and :mod:`.sequence`, which the reference
evaluator of exported files (:mod:`.evaluator`) calls too.
"""

import numpy as np

from . import mixture
from .gaussian import cholesky_precisions, logsumexp_rows
from .lyapunov import LyapunovConstraint, lyapunov_value
from .sequence import log_termination, successors, transition_matrix

__all__ = [
    "SCHEDULING_MODES", "MixturePolicy", "SequencePolicy", "log_termination",
    "scheduling_mode", "successors", "transition_matrix",
]

# what alpha is: the state (quasi-LPV), the columns after the state, or every column
SCHEDULING_MODES = ("state", "extra_columns", "all_columns")
_OPTIONAL = ("noise_covariances", "inverse_covariances", "joint_means", "joint_covariances")


def scheduling_mode(scheduling, n_features, n_state):
    """The policy's word for an estimator's ``scheduling`` parameter and data width.

    ``"all"`` on data with no column beyond the state is the quasi-LPV case.
    """
    if scheduling == "all" and n_features > n_state:
        return "all_columns"
    if scheduling == "auto" and n_features > n_state:
        return "extra_columns"
    return "state"


class MixturePolicy:
    """A fitted stable mixture of linear systems (paper eq. 6), in data units.

    Parameters
    ----------
    attractor : array-like of shape (n,)
    A : array-like of shape (C, n, n)
    weights : array-like of shape (C,)
    means : array-like of shape (C, m)
    covariances : array-like of shape (C, m, m)
    lyapunov_matrix : array-like of shape (n, n), optional
        ``P`` of the certificate; default the identity.
    scheduling : {"state", "extra_columns", "all_columns"}, default="state"
        What ``alpha`` is (see :data:`SCHEDULING_MODES`).
    output_1d : bool, default=False
        The model was fitted on a 1-D ``y`` (predictions are 1-D).
    time_scale : float, default=1.0
        The unit of time in which the margin is dimensionless (the fit's
        position scale / velocity scale, in the data's time unit): the
        certified margin is ``time_scale * min_c lambda_min``, so it does not
        change with the data's units.
    **optional : array-like
        ``noise_covariances``, ``inverse_covariances`` (likelihood of LPV-EM),
        ``joint_means``, ``joint_covariances`` (SEDS).

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.policy.fitted import MixturePolicy
    >>> policy = MixturePolicy(np.zeros(2), np.eye(2)[None], [1.0], np.zeros((1, 2)),
    ...                        np.eye(2)[None])
    >>> policy.velocity(np.array([[1.0, 2.0]]), np.array([[1.0, 2.0]]))
    array([[-1., -2.]])
    """

    def __init__(self, attractor, A, weights, means, covariances, *, lyapunov_matrix=None,
                 scheduling="state", output_1d=False, time_scale=1.0, **optional):
        unknown = set(optional) - set(_OPTIONAL)
        if unknown:
            raise TypeError(f"Unknown policy arrays {sorted(unknown)}.")
        self.attractor = np.asarray(attractor, dtype=float)
        self.A = np.asarray(A, dtype=float)
        self.weights = np.asarray(weights, dtype=float)
        self.means = np.asarray(means, dtype=float)
        self.covariances = np.asarray(covariances, dtype=float)
        n = self.attractor.shape[0]
        self.lyapunov_matrix = (np.eye(n) if lyapunov_matrix is None
                                else np.asarray(lyapunov_matrix, dtype=float))
        if scheduling not in SCHEDULING_MODES:
            raise ValueError(f"scheduling must be one of {SCHEDULING_MODES}, got "
                             f"{scheduling!r}.")
        self.scheduling = scheduling
        self.output_1d = bool(output_1d)
        self.time_scale = float(time_scale)
        self.optional = {k: np.asarray(v, dtype=float) for k, v in optional.items()
                         if v is not None}
        # derived caches of the activations
        self.precisions_chol = cholesky_precisions(self.covariances)

    @property
    def n_state(self):
        return self.attractor.shape[0]

    @property
    def n_components(self):
        return self.weights.shape[0]

    @property
    def constraint(self):
        """The stability LMI ``A_c^T P + P A_c >= eps P`` of this policy."""
        return LyapunovConstraint(self.lyapunov_matrix)

    def margin(self):
        """Dimensionless certified margin: ``time_scale`` times ``min_c`` of the
        smallest generalized eigenvalue of ``(A_c^T P + P A_c, P)``."""
        return float(self.constraint.margin(self.A).min()) * self.time_scale

    @property
    def is_quasi_lpv(self):
        """``alpha`` is the state: the policy is a closed-loop vector field."""
        return self.scheduling == "state"

    def split(self, X):
        """State and scheduling parameters ``alpha`` of validated feature rows."""
        state = X[:, :self.n_state]
        if self.scheduling == "all_columns":
            return state, X
        if self.scheduling == "extra_columns":
            return state, X[:, self.n_state:]
        return state, state

    def _gaussians(self):
        return self.weights, self.means, self.precisions_chol

    def log_weighted_densities(self, alpha):
        """``log pi_c N(alpha | mu_c, Sigma_c)``, shape (n_samples, C)."""
        return mixture.log_weighted_densities(alpha, *self._gaussians())

    def log_density(self, alpha):
        """``log sum_c pi_c N(alpha | mu_c, Sigma_c)``, shape (n_samples,)."""
        return logsumexp_rows(self.log_weighted_densities(alpha))

    def log_activations(self, alpha):
        """``log h_c(alpha)``, shape (n_samples, C)."""
        log_p = mixture.activation_logs(alpha, *self._gaussians())
        return log_p - logsumexp_rows(log_p)[:, None]

    def activations(self, alpha):
        """``h_c(alpha)``, shape (n_samples, C); rows sum to one."""
        return mixture.activations(alpha, *self._gaussians())

    def velocity(self, state, alpha, chunk=4096):
        """Eq. 6 at every row, evaluated in cache-sized chunks."""
        return mixture.velocity(state, alpha, self.attractor, self.A, *self._gaussians(),
                                chunk=chunk)

    def evaluate(self, state, alpha):
        """Eq. 6 and ``log P(alpha)`` in one pass (the sequence generator's need)."""
        return mixture.velocity_and_log_density(state, alpha, self.attractor, self.A,
                                                *self._gaussians())

    def velocity_at(self, state, alpha=None):
        """Eq. 6 at one state, without validation (control loops).

        ``alpha`` None for a quasi-LPV policy; the scheduling parameters of
        the state otherwise.
        """
        return mixture.velocity_one(state, self._prepared(), alpha)

    def evaluate_at(self, state, alpha=None):
        """:meth:`evaluate` at one state: ``(velocity (n,), log P(alpha))`` (control loops)."""
        return mixture.velocity_and_log_density_one(state, self._prepared(), alpha)

    def _prepared(self):
        """:func:`~.mixture.prepare_one` of the mixture, made once (again if it changed)."""
        arrays = (self.attractor, self.A, self.weights, self.means, self.precisions_chol)
        prepared = self.__dict__.get("_prepared_one")
        if prepared is None or any(a is not b for a, b in zip(prepared[-1], arrays)):
            prepared = self._prepared_one = mixture.prepare_one(
                *arrays, quasi_lpv=self.is_quasi_lpv)
        return prepared

    def lyapunov_value(self, state):
        """``V(x) = (x - x*)^T P (x - x*)`` of rows ``state``, the certificate."""
        return lyapunov_value(state - self.attractor, self.lyapunov_matrix)

    def fitted_arrays(self):
        """The estimator's ``*_`` attributes (names without the underscore)."""
        return dict(attractor=self.attractor, A=self.A, weights=self.weights,
                    means=self.means, covariances=self.covariances,
                    lyapunov_matrix=self.lyapunov_matrix, **self.optional)

    def to_dict(self):
        """The arrays as nested lists (the mixture block of the export schema)."""
        out = {"attractor": self.attractor.tolist(), "A": self.A.tolist(),
               "weights": self.weights.tolist(), "means": self.means.tolist(),
               "covariances": self.covariances.tolist()}
        out.update({k: v.tolist() for k, v in self.optional.items()})
        out["lyapunov_matrix"] = self.lyapunov_matrix.tolist()
        out["time_scale"] = self.time_scale
        return out

    @classmethod
    def from_dict(cls, block, *, scheduling="state", output_1d=False):
        """Inverse of :meth:`to_dict` (the caller validates untrusted input)."""
        optional = {k: block[k] for k in _OPTIONAL if k in block}
        return cls(block["attractor"], block["A"], block["weights"], block["means"],
                   block["covariances"], lyapunov_matrix=block.get("lyapunov_matrix"),
                   scheduling=scheduling, output_1d=output_1d,
                   time_scale=block.get("time_scale", 1.0), **optional)


class SequencePolicy:
    """A fitted HMM-LPV task sequence (paper section 3), in data units.

    Parameters
    ----------
    subtasks : list of MixturePolicy
        Quasi-LPV subtask policies, all of one state dimension.
    termination_means, termination_covariances : array-like
        ``mu_b,s`` (S, n) and ``Sigma_b,s`` (S, n, n) of eq. 14.
    startprob : array-like of shape (S,)
    topology : {"left-to-right", "periodic"}
    scheduling : {"state", "extra_columns"}, default="state"
    output_1d : bool, default=False
    """

    def __init__(self, subtasks, termination_means, termination_covariances, startprob,
                 topology, *, scheduling="state", output_1d=False):
        self.subtasks = list(subtasks)
        # stacked arrays (S, ...) whose rows the subtask policies share
        for name in ("attractor", "A", "weights", "means", "covariances", "lyapunov_matrix"):
            stacked = np.array([getattr(p, name) for p in self.subtasks])
            setattr(self, "stacked_" + name, stacked)
            for k, p in enumerate(self.subtasks):
                setattr(p, name, stacked[k])
        self.stacked_optional = {}
        for name in _OPTIONAL:
            if self.subtasks and all(name in p.optional for p in self.subtasks):
                stacked = np.array([p.optional[name] for p in self.subtasks])
                self.stacked_optional[name] = stacked
                for k, p in enumerate(self.subtasks):
                    p.optional[name] = stacked[k]
        self.termination_means = np.asarray(termination_means, dtype=float)
        self.termination_covariances = np.asarray(termination_covariances, dtype=float)
        self.startprob = np.asarray(startprob, dtype=float)
        if topology not in ("left-to-right", "periodic"):
            raise ValueError(f"Unknown topology {topology!r}.")
        self.topology = topology
        self.scheduling = scheduling
        self.output_1d = bool(output_1d)
        self.termination_precisions = np.linalg.inv(self.termination_covariances)

    @property
    def n_subtasks(self):
        return len(self.subtasks)

    @property
    def n_state(self):
        return self.termination_means.shape[1]

    @property
    def attractors(self):
        return self.stacked_attractor

    @property
    def lyapunov_matrices(self):
        return self.stacked_lyapunov_matrix

    @property
    def transmat(self):
        return transition_matrix(self.n_subtasks, self.topology)

    @property
    def is_quasi_lpv(self):
        return self.scheduling == "state"

    @property
    def time_scale(self):
        return self.subtasks[0].time_scale

    def successors(self):
        """The next subtask of each subtask (-1 for the last of a left-to-right task)."""
        return successors(self.n_subtasks, self.topology)

    def margin(self):
        """The smallest certified margin over the subtasks."""
        return min(p.margin() for p in self.subtasks)

    def split(self, X):
        state = X[:, :self.n_state]
        if self.scheduling == "extra_columns":
            return state, X[:, self.n_state:]
        return state, state

    def evaluate(self, state, alpha):
        """Each subtask's eq. 6 (N, S, n) and ``log P(alpha | s)`` (N, S)."""
        out = np.empty((state.shape[0], self.n_subtasks, self.n_state))
        log_p = np.empty((state.shape[0], self.n_subtasks))
        for s, p in enumerate(self.subtasks):
            out[:, s], log_p[:, s] = p.evaluate(state, alpha)
        return out, log_p

    def log_alpha_densities(self, alpha):
        """``log P(alpha | s)`` of every subtask, shape (N, S)."""
        return np.column_stack([p.log_density(alpha) for p in self.subtasks])

    def termination(self, state):
        """``(log P(b=1 | s, xi), log P(b=0 | s, xi))`` of eq. 14, each (N, S)."""
        return log_termination(state, self.termination_means, self.termination_precisions)

    def fitted_arrays(self):
        """The sequencer's ``*_`` attributes (names without the underscore)."""
        return dict(attractors=self.stacked_attractor, A=self.stacked_A,
                    weights=self.stacked_weights, means=self.stacked_means,
                    covariances=self.stacked_covariances,
                    lyapunov_matrices=self.stacked_lyapunov_matrix, **self.stacked_optional,
                    termination_means=self.termination_means,
                    termination_covariances=self.termination_covariances,
                    startprob=self.startprob, transmat=self.transmat)

    def to_dict(self):
        return {
            "topology": self.topology,
            "subtasks": [p.to_dict() for p in self.subtasks],
            "termination_means": self.termination_means.tolist(),
            "termination_covariances": self.termination_covariances.tolist(),
            "startprob": self.startprob.tolist(),
            "transmat": self.transmat.tolist(),
        }

    @classmethod
    def from_dict(cls, block, *, scheduling="state", output_1d=False):
        subtasks = [MixturePolicy.from_dict(b, scheduling=scheduling) for b in block["subtasks"]]
        return cls(subtasks, block["termination_means"], block["termination_covariances"],
                   block["startprob"], block["topology"], scheduling=scheduling,
                   output_1d=output_1d)
