"""What a fitted :class:`~lpv_estimators.HMMLPVSequencer` infers from sequences.

The forward-filtered velocity (eq. 15-16), the subtask posteriors and the
Viterbi path, the sequence likelihood (eq. 13) and the information criteria:
all from the fitted :class:`~lpv_estimators.policy.fitted.SequencePolicy`
and the passes of :mod:`~lpv_estimators.hmm.passes`, as methods of
:class:`SequenceInferenceMixin`.
"""

import numpy as np
from sklearn.utils.validation import check_is_fitted

from . import passes
from .._core.criteria import aic, bic, lpv_mixture_parameters, lyapunov_parameters
from .._core.validation import check_features, check_sequence_ids, check_velocities
from .em import emission_logs, log_start
from ..lpv.em import LPVParams

__all__ = ["SequenceInferenceMixin"]


class SequenceInferenceMixin:
    """``predict``, ``predict_proba``, ``predict_subtasks``, ``score``, ``bic`` and ``aic``
    of a fitted HMM-LPV model (``policy_``, ``startprob_``, ``topology``)."""

    def _params(self):
        return [LPVParams.from_policy(p) for p in self.policy_.subtasks]

    def _check_X(self, X, sequence_ids):
        check_is_fitted(self)
        X = check_features(self, X)
        _, starts = check_sequence_ids(sequence_ids, X.shape[0])
        state, alpha = self.policy_.split(X)
        return state, alpha, starts

    def _log_emissions(self, state, alpha, Y):
        if Y is None:
            return passes.neutral_where_unexplained(self.policy_.log_alpha_densities(alpha))
        return emission_logs(alpha, state, Y, self._params())[0]

    def _sequence_logs(self, state, log_b, starts):
        log_end, log_stay = self.policy_.termination(state)
        return passes.sequence_logs(log_b, log_end, log_stay, starts, self.topology)

    def predict(self, X, sequence_ids=None):
        """Forward-filtered expected velocity (eq. 15-16).

        At sample ``i`` of each sequence, the subtasks' dynamics (eq. 6) are
        mixed with ``P(s_{i+1} | alpha_1..alpha_i)`` (eq. 16), which uses the
        samples up to ``i`` only, as a controller would.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        sequence_ids : array-like of shape (n_samples,), default=None
            Demonstration label of each sample (contiguous, in time order);
            None: one sequence.

        Returns
        -------
        velocities : ndarray of shape (n_samples, n_state_) or (n_samples,)
            Forward-filtered expected velocities; 1-D when the model was
            fitted on a 1-D ``y``.
        """
        state, alpha, starts = self._check_X(X, sequence_ids)
        logs = self._sequence_logs(state, self._log_emissions(state, alpha, None), starts)
        h = passes.filtered_weights(log_start(self.startprob_), logs, self.topology)
        v = np.einsum("is,isj->ij", h, self.policy_.evaluate(state, alpha)[0])
        return v[:, 0] if self.policy_.output_1d else v

    def predict_proba(self, X, sequence_ids=None, *, y=None):
        """Posterior subtask probabilities ``P(s_i | whole sequence)``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        sequence_ids : array-like of shape (n_samples,), default=None
        y : array-like of shape (n_samples, n_state), default=None
            Velocities; when given, the full emission of training is used,
            otherwise the alpha-marginal ``P(alpha | s)``.

        Returns
        -------
        ndarray of shape (n_samples, n_subtasks)
        """
        state, alpha, starts = self._check_X(X, sequence_ids)
        Y = None if y is None else check_velocities(y, state)
        logs = self._sequence_logs(state, self._log_emissions(state, alpha, Y), starts)
        return passes.smoothed_weights(log_start(self.startprob_), logs, self.topology)

    def predict_subtasks(self, X, sequence_ids=None, *, y=None):
        """Most likely subtask of every sample (Viterbi).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        sequence_ids : array-like of shape (n_samples,), default=None
            Demonstration label of each sample (contiguous, in time order);
            None: one sequence.
        y : array-like of shape (n_samples, n_state), default=None
            Velocities; when given, the full emission of training is used,
            otherwise the alpha-marginal ``P(alpha | s)``.

        Returns
        -------
        ndarray of shape (n_samples,) of int
        """
        state, alpha, starts = self._check_X(X, sequence_ids)
        Y = None if y is None else check_velocities(y, state)
        logs = self._sequence_logs(state, self._log_emissions(state, alpha, Y), starts)
        return passes.viterbi_labels(log_start(self.startprob_), logs, self.topology)

    def _sequence_log_likelihood(self, X, y, sequence_ids):
        state, alpha, starts = self._check_X(X, sequence_ids)
        Y = check_velocities(y, state)
        Lb, _, _, a_stay, a_move, _ = self._sequence_logs(
            state, self._log_emissions(state, alpha, Y), starts)
        _, ll = passes.forward(log_start(self.startprob_), Lb, a_stay, a_move,
                               self.topology)
        return ll, state.shape[0]

    def score(self, X, y, sequence_ids=None, sample_weight=None):
        """Mean per-sample log-likelihood ``sum_d log P(Xi_d) / n_samples`` (eq. 13).

        Parameters
        ----------
        X, y, sequence_ids : as in :meth:`fit`.
        sample_weight : None
            Accepted for meta-estimators (``Pipeline.score`` routing); only
            None is supported, a sequence log-likelihood has no per-sample
            weighting.

        Returns
        -------
        float
        """
        if sample_weight is not None:
            raise ValueError("HMMLPVSequencer.score does not support sample_weight.")
        ll, n = self._sequence_log_likelihood(X, y, sequence_ids)
        return float(ll.sum() / n)

    def _n_parameters(self):
        S, C, n = self.A_.shape[:3]
        per_subtask = lpv_mixture_parameters(C, self.means_.shape[2], n) + n
        if self.lyapunov in ("learned", "likelihood"):
            per_subtask += lyapunov_parameters(n)
        n_term = S - 1 if self.topology == "left-to-right" else S
        return S * per_subtask + n_term * n * (n + 1) // 2 + (S - 1)

    def bic(self, X, y, sequence_ids=None):
        """Bayesian information criterion (lower is better).

        Parameters
        ----------
        X, y, sequence_ids : as in :meth:`fit`.

        Returns
        -------
        float
        """
        ll, n = self._sequence_log_likelihood(X, y, sequence_ids)
        return float(bic(ll.sum(), n, self._n_parameters()))

    def aic(self, X, y, sequence_ids=None):
        """Akaike information criterion (lower is better); parameters as :meth:`bic`.

        Returns
        -------
        float
        """
        ll, _ = self._sequence_log_likelihood(X, y, sequence_ids)
        return float(aic(ll.sum(), self._n_parameters()))
