"""Information criteria of the fitted models: their free parameters, BIC and AIC.

One home for the count of a Gaussian-mixture LPV system's free parameters
(the gates, the local systems, their noise) and for the two criteria, which
:class:`~lpv_estimators.StableLPVRegressor` and
:class:`~lpv_estimators.HMMLPVSequencer` (per subtask) both use to choose
``n_components`` and ``n_subtasks``.
"""

import numpy as np

__all__ = ["aic", "bic", "lpv_mixture_parameters", "lyapunov_parameters"]


def lpv_mixture_parameters(n_components, n_alpha, n_state):
    """Free parameters of ``C`` gates on ``alpha`` and their local systems (eq. 3-6).

    ``C - 1`` weights, ``C`` means and full covariances of ``alpha``,
    ``C`` matrices ``A_c`` and full velocity-noise covariances; the
    attractor and the Lyapunov matrix are counted by the caller.
    """
    C, m, n = n_components, n_alpha, n_state
    return (C - 1) + C * m + C * m * (m + 1) // 2 + C * n * n + C * n * (n + 1) // 2


def lyapunov_parameters(n_state):
    """Free entries of a learned ``P``: symmetric, normalised to ``lambda_min(P) = 1``."""
    return n_state * (n_state + 1) // 2 - 1


def bic(total_log_likelihood, n_samples, n_parameters):
    """Bayesian information criterion ``-2 log L + k log n`` (lower is better)."""
    return -2 * total_log_likelihood + n_parameters * np.log(n_samples)


def aic(total_log_likelihood, n_parameters):
    """Akaike information criterion ``-2 log L + 2 k`` (lower is better)."""
    return -2 * total_log_likelihood + 2 * n_parameters
