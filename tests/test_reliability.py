"""No silent wrong model: units, row order, pauses, demonstrations, failed fits."""

import functools
import warnings

import numpy as np
import pytest
import sklearn
from sklearn.exceptions import NotFittedError
from sklearn.model_selection import GridSearchCV, GroupKFold

from lpv_estimators import HMMLPVSequencer, QPSolverError, SEDSRegressor, StableLPVRegressor
from lpv_estimators.lpv import em as _lpv_em
from lpv_estimators.lpv.sink import sink_point
from lpv_estimators.datasets import load_lasa


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle", subsample=4)


def with_pauses(lasa, length=0.1):
    """Every demonstration stops half-way for ``length`` of its samples."""
    X, Y, ids = [], [], []
    for k in np.unique(lasa.sequence_ids):
        m = lasa.sequence_ids == k
        x, v = lasa.data[m], lasa.target[m]
        h, n_pause = len(x) // 2, int(length * len(x))
        X.append(np.vstack([x[:h], np.repeat(x[h:h + 1], n_pause, 0), x[h:]]))
        Y.append(np.vstack([v[:h], np.zeros((n_pause, 2)), v[h:]]))
        ids.append(np.full(len(X[-1]), k))
    return np.vstack(X), np.vstack(Y), np.concatenate(ids)


# ---------------------------------------------------------------- units and order

_BASE_FITS = {}


@pytest.mark.parametrize("estimator", [
    StableLPVRegressor(n_components=5, random_state=0),
    StableLPVRegressor(warp=None, n_components=5, lyapunov="identity", random_state=0),
    SEDSRegressor(n_components=3, max_iter=100, random_state=0),
])
@pytest.mark.parametrize("length, time", [(1.0, 1e-3), (1e-3, 1.0), (1e-3, 1e-3)])
def test_model_does_not_depend_on_units(angle, estimator, length, time):
    """Seconds vs milliseconds, metres vs millimetres: the same model."""
    key = repr(estimator)
    if key not in _BASE_FITS:  # the fit in the recorded units, once per estimator
        _BASE_FITS[key] = sklearn.clone(estimator).fit(angle.data, angle.target)
    base = _BASE_FITS[key]
    X, y = angle.data * length, angle.target * length / time
    other = sklearn.clone(estimator).fit(X, y)
    np.testing.assert_allclose(other.attractor_, length * base.attractor_,
                               atol=1e-9 * length * np.abs(angle.data).max())
    # the interior-point M-step fixes A and P to its duality gap (1e-7 of what the LMI costs):
    # along directions the data barely determine, that is 1e-5 of an entry
    np.testing.assert_allclose(other.A_, base.A_ / time, rtol=1e-4,
                               atol=1e-9 * np.abs(base.A_).max() / time)
    np.testing.assert_allclose(other.lyapunov_matrix_, base.lyapunov_matrix_, rtol=1e-5,
                               atol=1e-9)
    assert other.stability_margin_ == pytest.approx(base.stability_margin_, rel=1e-7)
    assert other.score(X, y) == pytest.approx(base.score(angle.data, angle.target), rel=1e-7)


def test_tiny_position_spread_is_still_standardized(angle):
    # the standardization of LPV-EM's data (the warp's units: test_model_does_not_depend_on_units)
    base = StableLPVRegressor(n_components=5, warp=None, random_state=0).fit(
        angle.data, angle.target)
    tiny = StableLPVRegressor(n_components=5, warp=None, random_state=0).fit(
        angle.data * 1e-15, angle.target * 1e-15)
    np.testing.assert_allclose(tiny.attractor_ * 1e15, base.attractor_, atol=1e-6)


def test_sink_point_does_not_depend_on_row_order():
    # 100 demonstrations of 100 samples in demo order: with every 5th row as a
    # candidate (the old rule) no demonstration's end would be a candidate
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 100)[:, None]
    starts = rng.uniform(-1, 1, (100, 2)) * 10
    state = np.vstack([s * (1 - t) ** 2 for s in starts])
    velocity = np.vstack([-2 * s * (1 - t) for s in starts])
    perm = rng.permutation(len(state))
    ordered = sink_point(state, velocity)
    shuffled = sink_point(state[perm], velocity[perm])
    np.testing.assert_array_equal(ordered, shuffled)
    assert np.linalg.norm(ordered) < 1e-3 * np.abs(state).max()


def test_sink_point_does_not_depend_on_row_order_where_samples_repeat():
    # a sensor of 0.1 resolution: exact repeats near the goal, so neighbours tie at the
    # k-th distance, which the row order must not decide
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 80)[:, None]
    for _ in range(40):
        starts = rng.normal(size=(5, 2)) * 3
        state = np.round(np.vstack([s * (1 - t) ** 2 for s in starts]), 1)
        velocity = np.vstack([-2 * s * (1 - t) for s in starts])
        ends = np.arange(79, 400, 80)
        perm = rng.permutation(len(state))
        np.testing.assert_array_equal(
            sink_point(state, velocity, ends=ends),
            sink_point(state[perm], velocity[perm], ends=np.argsort(perm)[ends]))


@pytest.mark.parametrize("n_state", [2, 3, 7])
def test_sink_point_is_the_best_scored_sample(n_state):
    """Against the score spelled out with brute-force neighbours: every sample a candidate
    (at most 2,000), its k = max(5, 1%) nearest others, ``sum v . u / sum |v|``."""
    rng = np.random.default_rng(n_state)
    goal = rng.normal(size=n_state)
    starts = goal + rng.normal(size=(6, n_state)) * 3
    t = np.linspace(0, 1, 120)[:, None]
    state = np.vstack([goal + (s - goal) * (1 - t) ** 2 for s in starts])
    state += 1e-3 * rng.normal(size=state.shape)
    velocity = np.vstack([-2 * (s - goal) * (1 - t) for s in starts])
    k = max(5, len(state) // 100)
    gaps = np.linalg.norm(state[:, None] - state[None], axis=2)
    neighbours = np.argsort(gaps, axis=1, kind="stable")[:, 1:k + 1]
    towards = state[:, None] - state[neighbours]
    v = velocity[neighbours]
    along = np.sum(towards * v, axis=2) / np.linalg.norm(towards, axis=2)
    score = along.sum(axis=1) / np.linalg.norm(v, axis=2).sum(axis=1)
    np.testing.assert_array_equal(sink_point(state, velocity), state[np.argmax(score)])
    assert np.linalg.norm(sink_point(state, velocity) - goal) < 0.05


def test_states_that_do_not_vary_raise():
    X = np.ones((20, 2))
    y = np.random.default_rng(0).normal(size=(20, 2))
    with pytest.raises(ValueError, match="do not vary"):
        StableLPVRegressor(n_components=2).fit(X, y)


# ---------------------------------------------------------------- demonstrations

@pytest.mark.parametrize("cls", [StableLPVRegressor, SEDSRegressor])
def test_sequence_ids_are_accepted_and_routed(angle, cls):
    # LPV-EM itself: the routing, not the warp search (tested in test_warp.py)
    cls = functools.partial(cls, warp=None) if cls is StableLPVRegressor else cls
    model = cls(n_components=3, random_state=0)
    model.fit(angle.data, angle.target, sequence_ids=angle.sequence_ids)
    assert np.linalg.norm(model.attractor_ - angle.attractor) < 15.0
    with pytest.raises(ValueError, match="one label per sample"):
        cls(n_components=3).fit(angle.data, angle.target, sequence_ids=[0, 1])
    with sklearn.config_context(enable_metadata_routing=True):
        est = cls(n_components=3, random_state=0).set_fit_request(sequence_ids="groups")
        grid = GridSearchCV(est, {"n_components": [2, 3]}, cv=GroupKFold(n_splits=3))
        grid.fit(angle.data, angle.target, groups=angle.sequence_ids)
    assert np.isfinite(grid.best_score_)


def test_demo_ends_are_attractor_candidates():
    lasa = load_lasa("Sshape", subsample=2)
    model = StableLPVRegressor(n_components=7, random_state=0)
    model.fit(lasa.data, lasa.target, sequence_ids=lasa.sequence_ids)
    assert np.linalg.norm(model.attractor_ - lasa.attractor) < 1.0  # mm


@pytest.mark.parametrize("shape", ["Angle", "CShape"])
def test_pauses_do_not_move_the_attractor(shape):
    lasa = load_lasa(shape, subsample=2)
    X, Y, ids = with_pauses(lasa, 0.1)
    with pytest.warns(UserWarning, match="zero velocity"):
        model = StableLPVRegressor(n_components=7, random_state=0).fit(X, Y)
    # measured: 40 mm off before pauses were left out; ~0.45 mm now
    assert np.linalg.norm(model.attractor_ - lasa.attractor) < 2.0


def test_all_zero_velocities_raise(angle):
    with pytest.raises(ValueError, match="zero"):
        StableLPVRegressor(n_components=2).fit(angle.data, np.zeros_like(angle.target))


# ---------------------------------------------------------------- failed fits

def _failing(*args, **kwargs):
    raise QPSolverError("injected solver failure")


@pytest.mark.parametrize("error", [QPSolverError, KeyboardInterrupt])
def test_failed_fit_leaves_a_fresh_estimator_unfitted(angle, monkeypatch, error):
    def fail(*args, **kwargs):
        raise error("injected")

    monkeypatch.setattr(_lpv_em, "m_step", fail)
    model = StableLPVRegressor(n_components=3)
    with pytest.raises(error):
        model.fit(angle.data, angle.target)
    assert not hasattr(model, "n_features_in_")
    with pytest.raises(NotFittedError):
        model.predict(angle.data)


def test_failed_refit_keeps_the_previous_model(angle, monkeypatch):
    model = StableLPVRegressor(n_components=3, random_state=0).fit(angle.data, angle.target)
    before = model.predict(angle.data)
    monkeypatch.setattr(_lpv_em, "m_step", _failing)
    wider = np.hstack([angle.data, np.random.default_rng(0).normal(size=(len(angle.data), 1))])
    with pytest.raises(QPSolverError):
        model.fit(wider, angle.target)
    assert model.n_features_in_ == 2
    np.testing.assert_array_equal(model.predict(angle.data), before)


def test_failed_sequencer_fit_leaves_it_unfitted(angle, monkeypatch):
    from lpv_estimators.hmm import em as _hmm_em

    monkeypatch.setattr(_hmm_em, "m_step", _failing)
    model = HMMLPVSequencer(n_subtasks=2, n_components=2)
    with pytest.raises(QPSolverError):
        model.fit(angle.data, angle.target, sequence_ids=angle.sequence_ids)
    with pytest.raises(NotFittedError):
        model.predict(angle.data)


def test_warm_start_with_changed_components_refits_cleanly(angle):
    model = StableLPVRegressor(warp=None, n_components=3, warm_start=True, random_state=0)
    model.fit(angle.data, angle.target)
    model.set_params(n_components=5)
    with pytest.warns(UserWarning, match="warm_start"):
        model.fit(angle.data, angle.target)
    assert model.A_.shape[0] == 5
    fresh = StableLPVRegressor(warp=None, n_components=5, random_state=0).fit(
        angle.data, angle.target)
    np.testing.assert_allclose(model.predict(angle.data), fresh.predict(angle.data))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a compatible warm start is silent
        model.fit(angle.data, angle.target)


# ---------------------------------------------------------------- integration and small ones

@pytest.fixture(scope="module")
def fitted(angle):
    return StableLPVRegressor(n_components=5, random_state=0).fit(angle.data, angle.target)


def test_too_large_step_warns_and_a_divergence_raises(fitted, angle):
    dt_max = fitted.max_stable_step()
    assert 0 < dt_max < np.inf
    with pytest.warns(UserWarning, match="stable step"), \
            pytest.raises(ValueError, match="diverged"):
        fitted.simulate(angle.data[:2], dt=10.0, n_steps=2000)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fitted.simulate(angle.data[:2], dt=0.5 * dt_max, n_steps=10)


def test_sequencer_too_large_step(angle):
    model = HMMLPVSequencer(n_subtasks=2, n_components=2, random_state=0)
    model.fit(angle.data, angle.target, sequence_ids=angle.sequence_ids)
    assert model.max_stable_step() <= 1.0 / model.eps_corr
    with pytest.warns(UserWarning, match="stable step"), \
            pytest.raises(ValueError, match="diverged"):
        model.simulate(angle.data[:2], dt=5.0, n_steps=2000)


@pytest.mark.parametrize("far", [1e154, 1e200, 1e300])
def test_predictions_far_away_are_finite(fitted, far):
    x = np.array([[far, -far], [-far, 0.5 * far]])
    v = fitted.predict(x)
    assert np.all(np.isfinite(v))
    h = fitted.predict_proba(x)
    np.testing.assert_allclose(h.sum(axis=1), 1.0)
    np.testing.assert_allclose(fitted.velocity_at(x[0]), v[0])


def test_velocity_at_checks_the_model_and_converts_input(fitted, angle):
    np.testing.assert_allclose(fitted.velocity_at(list(angle.data[3])),
                               fitted.predict(angle.data[3:4])[0])
    X = np.hstack([angle.data, angle.time[:, None]])
    model = StableLPVRegressor(n_components=2, random_state=0).fit(X, angle.target)
    with pytest.raises(ValueError, match="quasi-LPV"):
        model.velocity_at(angle.data[0])


def test_nan_perturbation_is_named(angle):
    model = HMMLPVSequencer(n_subtasks=2, n_components=2, random_state=0)
    model.fit(angle.data, angle.target, sequence_ids=angle.sequence_ids)  # converges in 13
    push = np.zeros((5, 2))
    push[2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.simulate(angle.data[0], dt=0.01, n_steps=5, perturbation=push)


def test_pickles_carry_the_package_version(fitted):
    import pickle

    import lpv_estimators
    from lpv_estimators._core.base import InconsistentVersionWarning

    state = fitted.__getstate__()
    assert state["_lpv_estimators_version"] == lpv_estimators.__version__
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pickle.loads(pickle.dumps(fitted))
    blob = pickle.dumps(fitted).replace(lpv_estimators.__version__.encode(), b"0.0.9")
    with pytest.warns(InconsistentVersionWarning, match="0.0.9"):
        pickle.loads(blob)


def test_simulate_without_step_names_the_estimator(fitted):
    with pytest.raises(TypeError, match=r"StableLPVRegressor.simulate\(\) needs .*'dt'"):
        fitted.simulate([0.0, 0.0], n_steps=3)
    with pytest.raises(TypeError, match="'n_steps'"):
        fitted.simulate([0.0, 0.0], dt=0.1)


# ---------------------------------------------------------------- edges (issue 21)

def _sequencer(angle):
    return HMMLPVSequencer(n_subtasks=2, n_components=2, random_state=0).fit(
        angle.data, angle.target, sequence_ids=angle.sequence_ids)


@pytest.mark.parametrize("make", [
    lambda: StableLPVRegressor(n_components=2, random_state=0),
    lambda: SEDSRegressor(n_components=2, max_iter=20, random_state=0),
    lambda: HMMLPVSequencer(n_subtasks=2, n_components=2, random_state=0),
])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_is_named_before_anything_else(angle, make, bad):
    # y mostly at rest: a check of the motion must not speak before the NaN check
    y = np.zeros_like(angle.target)
    y[:3] = 1.0
    X = angle.data.copy()
    X[5, 0] = bad
    with pytest.raises(ValueError, match="NaN|infinity"):
        make().fit(X, y)
    y[7, 1] = bad
    with pytest.raises(ValueError, match="NaN|infinity"):
        make().fit(angle.data, y)
    model = make().fit(angle.data, angle.target)
    for method in ("predict", "predict_proba"):
        with pytest.raises(ValueError, match="NaN|infinity"):
            getattr(model, method)(X)
    with pytest.raises(ValueError, match="NaN|infinity"):
        model.simulate(X[5], dt=0.01, n_steps=2)


def test_data_too_large_to_standardize_is_named(angle):
    X = angle.data.copy()
    X[0, 0] = 1e300
    with pytest.raises(ValueError, match="too large to standardize"):
        StableLPVRegressor(n_components=2).fit(X, angle.target)


@pytest.mark.parametrize("estimator", [StableLPVRegressor(n_components=2), SEDSRegressor()])
def test_velocity_at_edges(angle, estimator):
    with pytest.raises(NotFittedError):
        estimator.velocity_at(angle.data[0])
    model = sklearn.clone(estimator).set_params(random_state=0).fit(angle.data, angle.target)
    for state in (angle.data[:3], angle.data[0, :1], [[1.0, 2.0]]):
        with pytest.raises(ValueError, match="one state of shape \\(2,\\)"):
            model.velocity_at(state)
    with pytest.raises(ValueError, match="NaN"):
        model.velocity_at([np.nan, 0.0])


def test_rollouts_too_large_to_allocate_state_their_size(fitted, angle):
    for model in (fitted, _sequencer(angle)):
        with pytest.raises(ValueError, match=r"1000000000001.*GiB"):
            model.simulate(angle.data[0], dt=0.01, n_steps=10**12)


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_too_large_step_raises_alike_for_every_integrator(fitted, angle, method):
    # 20 steps: the states grow enormous but stay finite; both integrators raise
    with pytest.warns(UserWarning, match="stable step"), \
            pytest.raises(ValueError, match="diverged.*stable step"):
        fitted.simulate(angle.data[:2], dt=10.0, n_steps=20, method=method)


def test_far_states_have_finite_sequencer_predictions(angle):
    model = _sequencer(angle)
    X = np.vstack([angle.data[:5], [[1e154, 1e154], [1e300, -1e300]]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.all(np.isfinite(model.predict(X)))
        np.testing.assert_allclose(model.predict_proba(X).sum(axis=1), 1.0)
