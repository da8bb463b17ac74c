"""scikit-learn's own estimator checks, for the three estimators.

Each expected failure is a deliberate API choice of the design contract, with
its reason; the property behind it is tested directly elsewhere.
"""

import warnings

from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.estimator_checks import parametrize_with_checks

from lpv_estimators import (
    HMMLPVSequencer, PoseHMMSequencer, PoseLPVRegressor, SEDSRegressor, StableLPVRegressor,
)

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
QUASI_LPV_ONLY = (
    "SEDS is quasi-LPV (the GMM is over [xi; xi_dot]): X must hold exactly the "
    "y.shape[1] state columns, and a clear ValueError is raised otherwise; this "
    "check fits a 1-D y on a multi-column X. The same property is tested on "
    "valid data in test_seds.py (pickling, idempotence, dtypes, NaN, n_features_in_)."
)
SEQUENCE_MODEL = (
    "predict / predict_proba filter the samples as one time-ordered sequence "
    "(eq. 15-16), so permuting or splitting the rows changes the result by design."
)
PREDICT_PROBA_IS_SUBTASKS = (
    "predict_proba returns the subtask posteriors of the HMM (part of the "
    "public contract), not class probabilities."
)
TOO_FEW_SAMPLES = (
    "the check fits on 10-11 samples, fewer than this configuration needs (n_components "
    "moving samples and more for LPV-EM, n_subtasks * n_components for HMM-LPV): the fit "
    "refuses with a ValueError that says how many it needs; the same check passes with "
    "the smaller configurations above."
)
POSE_DATA = (
    "The pose estimators learn poses: X must have 7 columns (a position and a unit "
    "quaternion) and y 6 (a twist); the check's random X of other widths is refused with "
    "a ValueError that says so. The same property is tested on pose data in test_pose.py "
    "and test_pose_sequence.py (fit returns self, n_features_in_, dtypes, read-only "
    "input, idempotence, pickling, NaN, parameters left unchanged, GridSearchCV)."
)
_SEDS_MULTI_COLUMN_CHECKS = [
    "check_fit_score_takes_y", "check_estimators_overwrite_params",
    "check_dont_overwrite_parameters", "check_estimators_fit_returns_self",
    "check_readonly_memmap_input", "check_n_features_in_after_fitting",
    "check_positive_only_tag_during_fit", "check_estimators_dtypes", "check_dtype_object",
    "check_pipeline_consistency", "check_estimators_nan_inf", "check_estimators_pickle",
    "check_f_contiguous_array_estimator", "check_regressors_train",
    "check_regressor_data_not_an_array", "check_regressor_multioutput",
    "check_supervised_y_2d", "check_regressors_int", "check_non_transformer_estimators_n_iter",
    "check_methods_sample_order_invariance", "check_methods_subset_invariance",
    "check_dict_unchanged", "check_fit_idempotent", "check_fit_check_is_fitted",
    "check_n_features_in", "check_fit2d_predict1d",
]


def _expected_failed_checks(estimator):
    if isinstance(estimator, (PoseLPVRegressor, PoseHMMSequencer)):
        return dict.fromkeys(_SEDS_MULTI_COLUMN_CHECKS + [
            "check_regressors_no_decision_function", "check_positive_only_tag_during_fit",
            "check_regressor_multioutput"], POSE_DATA)
    if isinstance(estimator, SEDSRegressor):
        failed = dict.fromkeys(_SEDS_MULTI_COLUMN_CHECKS, QUASI_LPV_ONLY)
        failed["check_regressors_no_decision_function"] = (
            QUASI_LPV_ONLY + " Also: " + PREDICT_PROBA_IS_ACTIVATIONS)
        return failed
    if isinstance(estimator, HMMLPVSequencer):
        failed = {
            "check_methods_sample_order_invariance": SEQUENCE_MODEL,
            "check_methods_subset_invariance": SEQUENCE_MODEL,
            "check_regressors_no_decision_function": PREDICT_PROBA_IS_SUBTASKS,
        }
        needed = estimator.n_subtasks * estimator.n_components
        if needed > 10:  # check_estimators_nan_inf fits on 10 samples
            failed["check_estimators_nan_inf"] = TOO_FEW_SAMPLES
            failed["check_regressors_no_decision_function"] += " Also: " + TOO_FEW_SAMPLES
        if needed > 11:  # check_regressor_multioutput fits on 11
            failed["check_regressor_multioutput"] = TOO_FEW_SAMPLES
        return failed
    failed = {
        "check_methods_sample_order_invariance": SCORE_SAMPLES_NEEDS_Y,
        "check_methods_subset_invariance": SCORE_SAMPLES_NEEDS_Y,
        "check_regressors_no_decision_function": PREDICT_PROBA_IS_ACTIVATIONS,
    }
    if isinstance(estimator, StableLPVRegressor) and estimator.n_components > 5:
        # 5 of the check's 10 samples move; LPV-EM needs n_components of them
        failed["check_estimators_nan_inf"] = TOO_FEW_SAMPLES
    return failed


@parametrize_with_checks(
    [
        # the defaults (warp="auto"), and the configurations users construct
        StableLPVRegressor(),
        StableLPVRegressor(lyapunov="identity"),
        StableLPVRegressor(lyapunov="likelihood", random_state=0),
        StableLPVRegressor(warp=None),
        StableLPVRegressor(n_init=2, random_state=0),
        SEDSRegressor(),
        HMMLPVSequencer(),
        HMMLPVSequencer(topology="periodic", random_state=0),
        PoseLPVRegressor(),
        PoseHMMSequencer(),
        # small enough for every check's data (10-11 samples)
        StableLPVRegressor(n_components=2, max_iter=20, random_state=0),
        SEDSRegressor(n_components=2, max_iter=20, random_state=0),
        HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=5, random_state=0),
        HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=5, topology="periodic",
                        random_state=0),
    ],
    expected_failed_checks=_expected_failed_checks,
)
def test_sklearn_compatible(estimator, check):
    with warnings.catch_warnings():
        # the checks' random data are not stable dynamics: short, unconverged fits
        warnings.simplefilter("ignore", ConvergenceWarning)
        # their integer targets (y in {0, 1, 2}, rounded X) have zero rows, dropped as
        # pauses with a warning (tested in test_reliability.py)
        warnings.filterwarnings("ignore", message=r".*\(near\) zero velocity",
                                category=UserWarning)
        check(estimator)
