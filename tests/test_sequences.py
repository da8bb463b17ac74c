"""Tests of make_lasa_sequence (chained LASA task sequences)."""

import numpy as np
import pytest

from lpv_estimators.datasets import make_lasa_sequence


@pytest.mark.parametrize("periodic", [False, True])
def test_segments_chain_attractors(periodic):
    shapes = ["Line", "Worm", "GShape"]
    seq = make_lasa_sequence(shapes, periodic=periodic, subsample=10, random_state=1)
    n = len(seq.data)
    assert seq.data.shape == seq.target.shape == (n, 2)
    assert seq.sequence_ids.shape == seq.subtasks.shape == seq.time.shape == (n,)
    assert seq.attractors.shape == (3, 2)
    assert len(np.unique(seq.sequence_ids)) == 7
    for d in np.unique(seq.sequence_ids):
        rows = seq.sequence_ids == d
        lab, X = seq.subtasks[rows], seq.data[rows]
        assert lab[0] == 0
        ends = np.flatnonzero(np.r_[lab[1:] != lab[:-1], True])
        for e in ends:  # every segment ends exactly at its own attractor
            np.testing.assert_allclose(X[e], seq.attractors[lab[e]], atol=1e-9)
        for e in ends[:-1]:  # ... and the next one starts there
            np.testing.assert_allclose(X[e + 1], X[e], atol=1e-9)
            assert lab[e + 1] == (lab[e] + 1) % 3
        assert np.all(np.diff(seq.time[rows]) >= 0)
        if not periodic:
            assert lab[-1] == 2 and np.all(np.diff(lab) >= 0)
        else:
            assert len(ends) == 2 * 3


def test_velocities_follow_positions():
    seq = make_lasa_sequence(["Line", "Worm"], subsample=1, random_state=0)
    rows = (seq.sequence_ids == 0) & (seq.subtasks == 1)
    X, V, t = seq.data[rows], seq.target[rows], seq.time[rows]
    fd = np.diff(X, axis=0) / np.diff(t)[:, None]
    # the mapped velocities match finite differences of the mapped positions
    rel = np.linalg.norm(fd - V[:-1], axis=1).mean() / np.linalg.norm(V, axis=1).mean()
    assert rel < 0.1


def test_deterministic_and_errors():
    a = make_lasa_sequence(["Line", "Worm"], random_state=0)
    b = make_lasa_sequence(["Line", "Worm"], random_state=0)
    np.testing.assert_array_equal(a.data, b.data)
    with pytest.raises(ValueError, match="Unknown LASA shape"):
        make_lasa_sequence(["Line", "NoSuchShape"])
    with pytest.raises(ValueError, match="subsample"):
        make_lasa_sequence(["Line"], subsample=0)
    with pytest.raises(ValueError, match="shapes"):
        make_lasa_sequence("Line")
