"""Periodic segmentation with defaults, the termination-attractor coupling, and S from stops."""

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from lpv_estimators import HMMLPVSequencer, estimate_n_subtasks
from lpv_estimators.hmm.termination import TERMINATION_FRACTION
from lpv_estimators.lpv.mstep_blocks import m_step_inverse
from lpv_estimators.hmm.handovers import find_stops
from lpv_estimators.datasets import make_lasa_sequence


def _cyclic_fit(labels, attractors, seq):
    S = len(seq.attractors)
    k = max(range(S), key=lambda k: np.mean((labels + k) % S == seq.subtasks))
    acc = np.mean((labels + k) % S == seq.subtasks)
    err = np.linalg.norm(np.roll(attractors, k, axis=0) - seq.attractors, axis=1)
    return acc, err


@pytest.mark.parametrize("shapes", [["Angle", "CShape", "Sshape"],
                                    ["Worm", "Line", "DoubleBendedLine"]])
def test_periodic_defaults_segment_and_place_attractors(shapes):
    """Defaults only: before the termination started small and was coupled to the
    attractor, Angle-CShape-Sshape gave accuracy 0.925 and a 20.7 mm attractor error
    (the Angle subtask took the last fifth of every Sshape segment)."""
    seq = make_lasa_sequence(shapes, periodic=True, subsample=10, random_state=0)
    model = HMMLPVSequencer(n_subtasks=3, topology="periodic", random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    acc, err = _cyclic_fit(model.predict_subtasks(seq.data, seq.sequence_ids),
                           model.attractors_, seq)
    assert acc >= 0.95          # measured 0.968 / 0.971
    assert err.max() <= 2.0     # measured 0.9 / 1.5 mm
    # the termination regions are small next to the 60 mm between attractors
    sd = np.sqrt(np.linalg.eigvalsh(model.termination_covariances_).max(axis=1))
    assert np.all(sd < 15.0)


def test_attractor_penalty_pulls_the_attractor():
    """The end-event term of eq. 21: a strong penalty pins xi* at its centre; a zero
    penalty changes nothing."""
    rng = np.random.default_rng(0)
    A = np.array([[1.0, 0.4], [-0.4, 1.5]])
    state = rng.normal(size=(300, 2))
    velocity = -(state - [0.3, -0.2]) @ A.T + 0.01 * rng.normal(size=(300, 2))
    resp = np.ones((300, 1))
    W = np.eye(2)[None]
    free, _, _ = m_step_inverse(state, velocity, resp, W, 0.1, "osqp")
    np.testing.assert_allclose(free, [0.3, -0.2], atol=0.02)
    zero, _, _ = m_step_inverse(state, velocity, resp, W, 0.1, "osqp",
                                attractor_penalty=(np.zeros((2, 2)), np.zeros(2)))
    np.testing.assert_allclose(zero, free, atol=1e-6)
    centre = np.array([1.0, 1.0])
    H = 1e6 * np.eye(2)
    pinned, _, _ = m_step_inverse(state, velocity, resp, W, 0.1, "osqp",
                                  attractor_penalty=(H, -H @ centre))
    np.testing.assert_allclose(pinned, centre, atol=1e-3)


def test_termination_fraction_is_small():
    assert 0 < TERMINATION_FRACTION <= 0.2


@pytest.mark.parametrize("shapes, periodic", [
    (["Worm", "Sine"], False),
    (["Line", "Worm", "GShape"], False),
    (["GShape", "Line", "Sine"], True),
    (["Line", "LShape", "Spoon", "JShape_2"], True),
    (["Angle", "CShape", "Sshape", "Line", "Worm"], False),
])
def test_estimate_n_subtasks_counts_the_stops(shapes, periodic):
    for seed in (0, 1):
        seq = make_lasa_sequence(shapes, periodic=periodic, subsample=10, random_state=seed)
        assert estimate_n_subtasks(seq.data, seq.target, seq.sequence_ids) == len(shapes)


def test_estimate_n_subtasks_invariances_and_single_demo():
    seq = make_lasa_sequence(["Line", "Worm", "GShape"], subsample=10, random_state=0)
    X, y, ids = seq.data, seq.target, seq.sequence_ids
    # units (m instead of mm, s instead of ms) and labels of the demonstrations
    assert estimate_n_subtasks(X / 1000, y / 1000, ids) == 3
    assert estimate_n_subtasks(X, y * 1000, np.array(["d%d" % i for i in ids])) == 3
    one = ids == 0
    assert estimate_n_subtasks(X[one], y[one]) == 3
    # a single motion without stops is one subtask
    t = np.linspace(0, 1, 200)[:, None]
    assert estimate_n_subtasks(np.hstack([t, t ** 2]), np.hstack([1 + 0 * t, 2 * t + 1])) == 1


def test_estimate_n_subtasks_errors():
    X = np.random.default_rng(0).normal(size=(50, 2))
    with pytest.raises(ValueError, match="NaN|infinity"):
        estimate_n_subtasks(np.where(X > 2, np.nan, X), X)
    with pytest.raises(ValueError, match="y must have shape"):
        estimate_n_subtasks(X, X[:10])
    with pytest.raises(ValueError, match="depth"):
        estimate_n_subtasks(X, X, depth=0)
    with pytest.raises(ValueError, match="sequence_ids"):
        estimate_n_subtasks(X, X, np.zeros(10))


def test_find_stops_keeps_one_index_per_stop():
    speed = np.ones(300)
    speed[[100, 101, 102, 200]] = [0.05, 0.0, 0.05, 0.0]
    assert sorted(find_stops(speed, gap=10)) == [101, 200]
