"""lpv_estimators.metrics against hand-computed cases and a brute-force reference."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lpv_estimators.metrics import (
    attractor_error, dtw_distance, swept_error_area, velocity_rmse,
)


# ----------------------------------------------------------------- velocity_rmse

def test_velocity_rmse_is_the_mean_of_norms():
    y = np.zeros((2, 2))
    y_hat = np.array([[3.0, 4.0], [0.0, 0.0]])
    assert velocity_rmse(y, y_hat) == pytest.approx(2.5)
    # Not the root of the mean squared norm, sqrt(25 / 2) = 3.54.
    assert velocity_rmse(y, y_hat) != pytest.approx(np.sqrt(12.5))


def test_velocity_rmse_1d_and_errors():
    assert velocity_rmse([1.0, -2.0], [0.0, 0.0]) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="shapes differ"):
        velocity_rmse(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="NaN"):
        velocity_rmse([[np.nan, 0.0]], [[0.0, 0.0]])
    with pytest.raises(ValueError, match="at least one"):
        velocity_rmse(np.zeros((0, 2)), np.zeros((0, 2)))


# ---------------------------------------------------------------- attractor_error

def test_attractor_error():
    assert attractor_error([1.0, 1.0], [4.0, 5.0]) == pytest.approx(5.0)
    np.testing.assert_allclose(
        attractor_error([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]], [[0.0, 0.0, 2.0], [1.0, 2.0, 3.0]]),
        [2.0, 0.0])
    with pytest.raises(ValueError, match="shapes differ"):
        attractor_error([0.0, 0.0], [0.0, 0.0, 0.0])


@pytest.mark.parametrize("true, pred, name", [
    ([np.nan, 0.0], [0.0, 0.0], "attractor_true"),
    ([0.0, 0.0], [0.0, np.inf], "attractor_pred"),
    ([[0.0, 0.0], [1.0, 1.0]], [[0.0, 0.0], [np.nan, 1.0]], "attractor_pred"),
])
def test_attractor_error_rejects_nan_like_the_other_metrics(true, pred, name):
    with pytest.raises(ValueError, match=f"{name} contains NaN"):
        attractor_error(true, pred)
    with pytest.raises(ValueError, match="NaN"):        # the other metrics, for reference
        velocity_rmse(np.atleast_2d(true), np.atleast_2d(pred))


# ------------------------------------------------------------------- dtw_distance

def dtw_reference(a, b):
    """The textbook O(n m) double loop."""
    a = np.asarray(a, float).reshape(len(a), -1)
    b = np.asarray(b, float).reshape(len(b), -1)
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            c = np.linalg.norm(a[i - 1] - b[j - 1])
            D[i, j] = c + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return D[n, m]


def test_dtw_hand_computed():
    # cost = [[1, 3], [1, 1]]; the best path (0,0) -> (1,1) costs 1 + 1.
    assert dtw_distance([0.0, 2.0], [1.0, 3.0]) == pytest.approx(2.0)
    # One point against three: all three are aligned with it.
    assert dtw_distance([0.0], [1.0, 2.0, 3.0]) == pytest.approx(6.0)
    assert dtw_distance([0.0, 0.0, 0.0], [1.0]) == pytest.approx(3.0)
    # A repeated sample is absorbed by the warping: distance 0.
    assert dtw_distance([0.0, 1.0, 2.0], [0.0, 1.0, 1.0, 2.0]) == 0.0
    # 2-D: parallel unit-spaced segments, two aligned pairs of distance 1.
    assert dtw_distance([[0, 0], [1, 0]], [[0, 1], [1, 1]]) == pytest.approx(2.0)
    # 3-4-5 in 2-D.
    assert dtw_distance([[0, 0]], [[3, 4]]) == pytest.approx(5.0)


def test_dtw_normalize_and_errors():
    assert dtw_distance([0.0, 2.0], [1.0, 3.0], normalize=True) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="dimensions"):
        dtw_distance(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-empty"):
        dtw_distance(np.zeros((0, 2)), np.zeros((3, 2)))


@settings(max_examples=40, deadline=None)
@given(arrays(float, st.tuples(st.integers(1, 9), st.just(2)), elements=st.floats(-10, 10)),
       arrays(float, st.tuples(st.integers(1, 9), st.just(2)), elements=st.floats(-10, 10)))
def test_dtw_matches_reference_and_is_symmetric(a, b):
    d = dtw_distance(a, b)
    assert d == pytest.approx(dtw_reference(a, b), rel=1e-9, abs=1e-9)
    assert d == pytest.approx(dtw_distance(b, a), rel=1e-9, abs=1e-9)
    assert dtw_distance(a, a) == pytest.approx(0.0, abs=1e-6)


def test_dtw_is_invariant_to_time_warping():
    # b visits the points of a in order, lingering on some: a pure re-timing.
    t = np.linspace(0.0, 1.0, 200)
    a = np.column_stack([np.cos(3 * t), np.sin(5 * t)])
    idx = np.sort(np.concatenate([np.arange(200), np.random.default_rng(0).integers(0, 200, 150)]))
    assert dtw_distance(a, a[idx]) == pytest.approx(0.0, abs=1e-6)
    # A line and its copy 0.5 away: every one of the >= 200 aligned pairs is >= 0.5
    # apart, and the diagonal path achieves exactly 0.5 * 200.
    line = np.column_stack([t, np.zeros_like(t)])
    assert dtw_distance(line, line + [0.0, 0.5]) == pytest.approx(0.5 * 200)


def test_dtw_long_trajectories_match_reference():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(60, 2)), rng.normal(size=(45, 2))
    assert dtw_distance(a, b) == pytest.approx(dtw_reference(a, b))


# --------------------------------------------------------------- swept_error_area

def test_swept_area_parallel_segments():
    # A 3 x 1 rectangle swept in two steps of lengths 1 and 2.
    assert swept_error_area([[0, 0], [1, 0], [3, 0]], [[0, 1], [1, 1], [3, 1]]) == 3.0


def test_swept_area_identical_is_zero():
    x = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 1.0]])
    assert swept_error_area(x, x) == 0.0


def test_swept_area_triangle():
    # Both start at the origin; one goes right, one goes up: the unit right triangle.
    assert swept_error_area([[0, 0], [1, 0]], [[0, 0], [0, 1]]) == pytest.approx(0.5)


def test_swept_area_trajectories_cross():
    # The diagonals of the unit square cross at (0.5, 0.5): two triangles of 1/4
    # (the plain shoelace formula would give 0).
    assert swept_error_area([[0, 0], [1, 1]], [[0, 1], [1, 0]]) == pytest.approx(0.5)


def test_swept_area_rungs_cross():
    # Demo goes right along y=0, reproduction goes left along y=1: the connecting
    # rungs (1,0)-(0,1) and (1,1)-(0,0) cross at (0.5, 0.5); two triangles of 1/4.
    assert swept_error_area([[0, 0], [1, 0]], [[1, 1], [0, 1]]) == pytest.approx(0.5)


def test_swept_area_resamples_to_equal_length():
    # The 2-point demo is resampled to 3 points: a 2 x 1 rectangle.
    assert swept_error_area([[0, 0], [2, 0]], [[0, 1], [1, 1], [2, 1]]) == pytest.approx(2.0)


def test_swept_area_symmetry_translation_scale():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    s = swept_error_area(a, b)
    assert s == pytest.approx(swept_error_area(b, a))
    assert s == pytest.approx(swept_error_area(a + [5.0, -3.0], b + [5.0, -3.0]))
    assert swept_error_area(3 * a, 3 * b) == pytest.approx(9 * s)
    # Non-negative per step: reversing time does not change the area.
    assert s == pytest.approx(swept_error_area(a[::-1], b[::-1]))


def test_swept_area_errors():
    with pytest.raises(ValueError, match="2-D"):
        swept_error_area(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="two points"):
        swept_error_area([[0.0, 0.0]], [[1.0, 1.0]])
