"""scikit-learn's own estimator checks."""

from sklearn.utils.estimator_checks import parametrize_with_checks

from lpv_estimators import StableLPVRegressor

# Deliberate API choices of the design contract, not bugs.
SCORE_SAMPLES_NEEDS_Y = (
    "score_samples(X, y) is the conditional log-likelihood of [alpha; xi_dot] "
    "given xi (paper eq. 3), so it needs the velocities y; the check calls "
    "score_samples(X)."
)
PREDICT_PROBA_IS_ACTIVATIONS = (
    "predict_proba returns the activations h_c(alpha) of the mixture "
    "components (paper eq. 6), part of the public contract, not class "
    "probabilities."
)


def _expected_failed_checks(estimator):
    return {
        "check_methods_sample_order_invariance": SCORE_SAMPLES_NEEDS_Y,
        "check_methods_subset_invariance": SCORE_SAMPLES_NEEDS_Y,
        "check_regressors_no_decision_function": PREDICT_PROBA_IS_ACTIVATIONS,
    }


@parametrize_with_checks(
    [StableLPVRegressor(n_components=2, max_iter=20, random_state=0)],
    expected_failed_checks=_expected_failed_checks,
)
def test_sklearn_compatible(estimator, check):
    check(estimator)
