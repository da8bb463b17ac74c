
import numpy as np
import pytest

from lpv_estimators.datasets import _lasa, lasa_shape_names, load_lasa


def test_shape_names():
    single, multi = lasa_shape_names("single"), lasa_shape_names("multi")
    assert len(single) == 26 and len(multi) == 4
    assert sorted(single + multi) == lasa_shape_names("all")
    assert "Angle" in single and "Multi_Models_1" in multi
    with pytest.raises(ValueError, match="kind"):
        lasa_shape_names("both")


def test_load_lasa_bunch():
    lasa = load_lasa("CShape")
    assert lasa.data.shape == lasa.target.shape == (7000, 2)
    assert lasa.sequence_ids.shape == (7000,)
    np.testing.assert_array_equal(np.unique(lasa.sequence_ids), np.arange(7))
    # every demonstration ends at the goal, the origin
    ends = lasa.data[np.r_[np.flatnonzero(np.diff(lasa.sequence_ids)), 6999]]
    np.testing.assert_allclose(ends, 0.0, atol=1e-9)
    np.testing.assert_array_equal(lasa.attractor, [0.0, 0.0])
    # velocities are the forward differences of the positions
    first = lasa.sequence_ids == 0
    fd = np.diff(lasa.data[first], axis=0) / lasa.dt
    np.testing.assert_allclose(fd, lasa.target[first][:-1], atol=1e-6)
    assert lasa.name == "CShape"


def test_subsample_and_return_X_y():
    X, y = load_lasa("Angle", subsample=4, return_X_y=True)
    full = load_lasa("Angle")
    assert X.shape == (1750, 2)
    np.testing.assert_array_equal(X[:250], full.data[:1000:4])
    assert load_lasa("Angle", subsample=4).dt == pytest.approx(4 * full.dt)


def test_bad_arguments():
    with pytest.raises(ValueError, match="valid names.*Angle"):
        load_lasa("Triangle")
    with pytest.raises(TypeError):
        load_lasa(3)
    with pytest.raises(ValueError, match="subsample"):
        load_lasa("Angle", subsample=0)


def test_missing_data_package_names_the_extra(monkeypatch):
    monkeypatch.setattr(_lasa, "find_spec", lambda name: None)
    with pytest.raises(ImportError, match=r"lpv-estimators\[lasa\]"):
        lasa_shape_names()


def test_loading_prints_nothing(capsys):
    _lasa._read.cache_clear()
    load_lasa("Sine")
    assert capsys.readouterr().out == ""


def test_lasa_pose_sequence_ends_each_segment_at_its_goal_pose_with_exact_twists():
    from scipy.spatial.transform import Rotation

    from lpv_estimators import pose_velocities
    from lpv_estimators.datasets import make_lasa_pose_sequence

    seq = make_lasa_pose_sequence(["Angle", "CShape"], subsample=2, random_state=0)
    assert seq.data.shape[1] == 7 and seq.target.shape[1] == 6
    assert np.allclose(np.linalg.norm(seq.data[:, 3:], axis=1), 1.0)
    ids, labels = seq.sequence_ids, seq.subtasks
    last = np.r_[(ids[1:] != ids[:-1]) | (labels[1:] != labels[:-1]), True]
    for i in np.flatnonzero(last):
        goal = seq.attractors[labels[i]]
        assert np.linalg.norm(seq.data[i, :3] - goal[:3]) < 1e-9
        angle = (Rotation.from_quat(seq.data[i, 3:]).inv()
                 * Rotation.from_quat(goal[3:])).magnitude()
        assert angle < 1e-9
    # the angular velocities are those of the orientations (finite differences within
    # each segment agree; a segment starts where and when the one before ends)
    inside = ~last & np.r_[False, ~last[:-1]]
    omega = pose_velocities(seq.data, seq.time, np.cumsum(np.r_[True, last[:-1]]))[:, 3:]
    scale = np.abs(seq.target[:, 3:]).max()
    assert np.median(np.abs(omega - seq.target[:, 3:])[inside]) < 1e-2 * scale
    with pytest.raises(ValueError, match="goal_rotations"):
        make_lasa_pose_sequence(["Angle", "CShape"], goal_rotations=np.zeros((3, 3)))
