"""The local systems' prior (``dynamics_prior``): its moments, what it leaves alone and
what it mends (motion off the demonstrations' span decaying at the bare margin)."""

import json
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from sklearn.exceptions import ConvergenceWarning

from lpv_estimators import PoseLPVRegressor, StableLPVRegressor, pose_velocities
from lpv_estimators.datasets import load_lasa
from lpv_estimators.export import from_dict, to_dict
from lpv_estimators.lpv.mstep_blocks import (
    DYNAMICS_PRIOR, dynamics_prior_for, free_systems, prior_moments,
)

from .test_lpv import assert_certified

PLANE = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix()


def _on_the_plane(name, one_demo=False):
    """LASA shape ``name`` (every 4th sample) on a tilted plane in 3-D: ``(X, y, ids, lasa)``,
    the first demonstration only with ``one_demo``. Nothing says how motion off it decays."""
    lasa = load_lasa(name, subsample=4)
    rows = lasa.sequence_ids == lasa.sequence_ids[0] if one_demo else slice(None)
    X = np.c_[lasa.data, np.zeros(len(lasa.data))][rows] @ PLANE.T
    y = np.c_[lasa.target, np.zeros(len(lasa.data))][rows] @ PLANE.T
    return X, y, lasa.sequence_ids[rows], lasa


def test_the_prior_alone_is_a_decay_at_the_data_pace():
    rng = np.random.default_rng(0)
    counts = np.array([3.0, 40.0])
    zero = np.zeros((2, 3, 3))
    sdd, svd, svv = prior_moments(zero, zero, zero, counts, 0.01)
    np.testing.assert_allclose(free_systems(sdd, svd), np.broadcast_to(np.eye(3), (2, 3, 3)))
    np.testing.assert_allclose(sdd[1], 0.4 * np.eye(3))           # strength x count samples
    # the pseudo-samples' own residuals under the prior's centre vanish: v = -d exactly
    A = free_systems(sdd, svd)
    np.testing.assert_allclose(svv + svd @ np.swapaxes(A, 1, 2) + A @ np.swapaxes(svd, 1, 2)
                               + A @ sdd @ np.swapaxes(A, 1, 2), 0.0, atol=1e-12)
    data = rng.normal(size=(2, 3, 3))
    same = prior_moments(data, data, data, counts, 0.0)
    assert all(m is data for m in same)                           # strength 0: the paper's


def test_auto_is_the_prior_from_3d_on_and_none_in_2d():
    assert dynamics_prior_for("auto", 2) == dynamics_prior_for("auto", 1) == 0.0
    assert dynamics_prior_for("auto", 3) == dynamics_prior_for("auto", 7) == DYNAMICS_PRIOR
    assert dynamics_prior_for(0.02, 2) == 0.02
    lasa = load_lasa("CShape", subsample=8)
    fits = [StableLPVRegressor(n_components=3, warp=None, dynamics_prior=p, random_state=0)
            .fit(lasa.data, lasa.target, sequence_ids=lasa.sequence_ids) for p in ("auto", 0)]
    np.testing.assert_array_equal(fits[0].A_, fits[1].A_)      # 2-D LASA: the paper's step


def test_the_prior_hardly_moves_a_system_the_data_determine():
    """A known 3-D linear system from 7 random starts: both fits recover it; the prior
    biases the fastest direction, where the samples' spread shrinks first, by ~2%."""
    rng = np.random.default_rng(1)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    A = Q @ np.diag([0.6, 1.0, 2.0]) @ Q.T + np.array([[0, 0.5, 0], [-0.5, 0, 0], [0, 0, 0]])
    goal = np.array([1.0, -2.0, 0.5])
    X, ids = [], []
    for k in range(7):
        x = goal + rng.normal(scale=3.0, size=3)
        for _ in range(200):
            X.append(x.copy())
            ids.append(k)
            x = x - 0.02 * A @ (x - goal)
    X, ids = np.array(X), np.array(ids)
    y = -(X - goal) @ A.T + 0.01 * rng.normal(size=X.shape)
    fits = [StableLPVRegressor(n_components=1, warp=None, dynamics_prior=p, random_state=0)
            .fit(X, y, sequence_ids=ids) for p in (0.0, 0.003)]
    for model, atol in zip(fits, (0.005, 0.05)):
        np.testing.assert_allclose(model.A_[0], A, atol=atol)
        assert np.linalg.norm(model.attractor_ - goal) < 0.02
        assert_certified(model)
    assert abs(fits[1].score(X, y) - fits[0].score(X, y)) < 1e-3


@pytest.fixture(scope="module")
def tilted_angle():
    """LASA's Angle on the plane, and 8 starts 50 mm off it along the first demonstration."""
    X, y, ids, lasa = _on_the_plane("Angle")
    first = ids == ids[0]
    starts = X[first][::25][:8] + 50.0 * np.resize([1.0, -1.0], 8)[:, None] * PLANE[:, 2]
    return X, y, ids, starts, lasa.time[first][-1]


@pytest.mark.parametrize("one_demo", [True, False])
def test_starts_off_the_plane_of_the_demonstrations_come_home(tilted_angle, one_demo):
    X, y, ids, starts, duration = tilted_angle
    rows = ids == ids[0] if one_demo else np.ones(len(ids), bool)
    worst = {}
    for prior in (0.0, "auto"):
        model = StableLPVRegressor(warp=None, dynamics_prior=prior, random_state=0)
        model.fit(X[rows], y[rows], sequence_ids=ids[rows])
        assert_certified(model)
        paths = model.simulate(starts, dt=duration / 250, n_steps=750, method="rk4")
        worst[prior] = np.linalg.norm(paths[:, -1] - model.attractor_, axis=1).max()
        if prior:
            assert model.score(X[rows], y[rows]) > r2_without - 0.005
        else:
            r2_without = model.score(X[rows], y[rows])
    assert worst[0.0] > 5.0            # 50 mm off the plane, 3 durations: still far away
    assert worst["auto"] < 1.0         # at the data's pace: home


def test_a_fit_with_the_prior_does_not_warn_of_a_falling_bound():
    """The MAP step's pseudo-samples follow the responsibilities: it is not a step on the
    likelihood, whose bound may fall across it (LASA GShape, one demonstration, on the
    tilted plane: by 0.0027 > tol). No ConvergenceWarning, and the fit converges."""
    X, y, _, _ = _on_the_plane("GShape", one_demo=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        model = StableLPVRegressor(warp=None, random_state=0).fit(X, y)
    assert_certified(model)
    assert model.converged_


def test_a_hinge_slack_that_rounds_to_zero_ends_the_p_step_cleanly():
    """LASA JShape, one demonstration, on the tilted plane: the descent P-step's interior
    point meets a slack that rounds to 0 (RuntimeWarnings are errors in this suite)."""
    X, y, _, _ = _on_the_plane("JShape", one_demo=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)       # a pause is left out
        model = StableLPVRegressor(warp=None, random_state=0).fit(X, y)
    assert_certified(model)


def test_the_pose_policy_hands_its_prior_to_both_parts():
    lasa = load_lasa("CShape", subsample=8)
    rows = lasa.sequence_ids < 3
    p = np.c_[lasa.data[rows], np.zeros(rows.sum())]
    turn = np.linalg.norm(p - p[-1], axis=1, keepdims=True) / 200.0
    q = Rotation.from_rotvec(turn * [0.0, 0.0, 1.0]).as_quat()
    X = np.hstack([p, q])
    y = np.vstack([pose_velocities(X[lasa.sequence_ids[rows] == k],
                                   lasa.time[rows][lasa.sequence_ids[rows] == k])
                   for k in range(3)])
    model = PoseLPVRegressor(n_components=3, dynamics_prior=0.02, random_state=0)
    model.fit(X, y, sequence_ids=lasa.sequence_ids[rows])
    assert model.position_model_.dynamics_prior == 0.02
    assert model.orientation_model_.dynamics_prior == 0.02


def test_a_file_written_before_the_prior_loads_as_fitted_without_it():
    lasa = load_lasa("CShape", subsample=8)
    model = StableLPVRegressor(n_components=3, warp=None, random_state=0)
    model.fit(lasa.data, lasa.target)
    d = json.loads(json.dumps(to_dict(model)))
    del d["hyperparameters"]["dynamics_prior"]
    copy = from_dict(d)
    assert copy.get_params()["dynamics_prior"] == 0.0
    np.testing.assert_array_equal(copy.predict(lasa.data), model.predict(lasa.data))
