"""HMM-LPV (paper section 3): :class:`~lpv_estimators.HMMLPVSequencer`
(``estimator``) over Baum-Welch (``em``, reusing LPV-EM's M-step), the forward /
backward / Viterbi passes (``passes``) and the hand-over finder (``handovers``,
``stops``: :func:`~lpv_estimators.estimate_n_subtasks`)."""
