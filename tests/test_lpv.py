"""StableLPVRegressor: recovery, LASA, invariances, sklearn integration.

LPV-EM itself, the paper's model (``warp=None``); the default's warp search is
tested in ``test_warp.py`` (and the default estimator in ``test_sklearn_checks.py``).
"""

import pickle
import warnings

import joblib
import numpy as np
import pytest
import sklearn
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.pipeline import make_pipeline

from lpv_estimators import StableLPVRegressor
from lpv_estimators.datasets import load_lasa

from .conftest import integrate_quasi_lpv


def generalized_margins(A, P):
    """min eigenvalue of (A_c^T P + P A_c, P) per component, by scipy's eigh."""
    import scipy.linalg

    return np.array([scipy.linalg.eigh(Ac.T @ P + P @ Ac, P, eigvals_only=True)[0]
                     for Ac in A])


def assert_certified(model):
    P = model.lyapunov_matrix_
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P)[0] >= 1.0 - 1e-9  # the normalisation
    if model.lyapunov == "identity":
        np.testing.assert_array_equal(P, np.eye(len(P)))
    # the margin is dimensionless: per the fit's time scale (position scale /
    # velocity scale), so that it does not depend on the data's units
    margins = generalized_margins(model.A_, P) * model.time_scale_
    assert np.all(margins >= model.eps * (1 - 1e-9))
    assert model.stability_margin_ == pytest.approx(margins.min(), rel=1e-7)
    assert model.stability_margin_ >= model.eps


@pytest.fixture(scope="module")
def small_2d():
    rng = np.random.default_rng(3)
    attractor = np.array([0.5, -1.0])
    A = np.array([[[3.0, 2.0], [-2.0, 1.0]], [[1.0, -1.0], [1.0, 2.0]]])
    centers = attractor + np.array([[2.0, 2.0], [-2.0, -1.0]])
    X, V = [], []
    for _ in range(4):
        x, v = integrate_quasi_lpv(A, attractor, centers, 1.5, attractor + rng.uniform(-4, 4, 2),
                                   0.01, 120)
        X.append(x)
        V.append(v + 0.01 * rng.standard_normal(v.shape))
    return np.vstack(X), np.vstack(V), attractor


def test_recovers_known_3d_system(known_system_3d):
    d = known_system_3d
    model = StableLPVRegressor(warp=None, n_components=2, random_state=0).fit(d["X"], d["y"])
    assert_certified(model)
    assert np.linalg.norm(model.attractor_ - d["attractor"]) < 0.05
    # held-out trajectories of the same system
    rng = np.random.default_rng(7)
    x, v = integrate_quasi_lpv(d["A"], d["attractor"], d["centers"], 2.5,
                               d["attractor"] + rng.uniform(-5, 5, 3), 0.01, 300)
    err = np.linalg.norm(model.predict(x) - v, axis=1).mean()
    # the gating is a GMM posterior, not the true system's softmax: ~5% error
    assert err < 0.08 * np.linalg.norm(v, axis=1).mean()
    assert model.score(x, v) > 0.99


def test_fixed_attractor_is_kept(known_system_3d):
    d = known_system_3d
    model = StableLPVRegressor(warp=None, n_components=2, attractor=d["attractor"], random_state=0)
    model.fit(d["X"], d["y"])
    np.testing.assert_allclose(model.attractor_, d["attractor"], atol=1e-12)
    assert_certified(model)


def test_far_starts_converge_to_attractor(small_2d):
    X, y, _ = small_2d
    model = StableLPVRegressor(warp=None, n_components=3, random_state=0).fit(X, y)
    rng = np.random.default_rng(0)
    starts = model.attractor_ + 50.0 * rng.standard_normal((20, 2))
    paths = model.simulate(starts, dt=0.01, n_steps=20000)
    dist = np.linalg.norm(paths - model.attractor_, axis=2)
    assert np.all(dist[:, -1] < 1e-3 * dist[:, 0])
    # V = d^T P d never increases along the continuous flow (Euler: tiny dt)
    d = paths - model.attractor_
    V = np.einsum("ijk,kl,ijl->ij", d, model.lyapunov_matrix_, d)
    assert np.all(np.diff(V, axis=1) <= 1e-9 * V[:, :1])


def test_lyapunov_derivative_is_negative(small_2d):
    X, y, _ = small_2d
    model = StableLPVRegressor(warp=None, n_components=3, random_state=0).fit(X, y)
    pts = model.attractor_ + np.random.default_rng(1).uniform(-100, 100, (5000, 2))
    d = pts - model.attractor_
    Pd = d @ model.lyapunov_matrix_
    # dV/dt = 2 d^T P xi_dot <= -(eps / time_scale) V: V decays at least as
    # exp(-eps t / time_scale)
    vdot = 2 * np.sum(Pd * model.predict(pts), axis=1)
    rate = model.eps / model.time_scale_
    assert np.all(vdot <= -rate * np.sum(Pd * d, axis=1) * (1 - 1e-9))


@pytest.mark.parametrize("shape", ["Angle", "Sshape", "Leaf_1", "CShape"])
def test_lasa_unknown_attractor(shape):
    lasa = load_lasa(shape, subsample=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # converges, and the solver stays quiet
        model = StableLPVRegressor(warp=None, n_components=7, random_state=0).fit(
            lasa.data, lasa.target)
    assert_certified(model)
    assert np.linalg.norm(model.attractor_ - lasa.attractor) < 1.0  # mm
    starts = lasa.data[np.searchsorted(lasa.sequence_ids, np.arange(7))]
    far = model.attractor_ + np.array([[150.0, 0.0], [0.0, -150.0], [-100.0, 100.0]])
    paths = model.simulate(np.vstack([starts, far]), dt=0.02, n_steps=5000, method="rk4")
    assert np.all(np.linalg.norm(paths[:, -1] - model.attractor_, axis=1) < 0.5)
    assert model.score(lasa.data, lasa.target) > 0.5


def _with_slow_starts(lasa, fraction=0.3, speed=0.01):
    """The demonstrations, each after a creep towards its start: ``fraction`` as many samples
    again, at ``speed`` times the RMS speed, along its first velocity."""
    rms = np.sqrt(np.mean(np.sum(lasa.target ** 2, axis=1)))
    X, y, ids = [], [], []
    for k in np.unique(lasa.sequence_ids):
        rows = lasa.sequence_ids == k
        x, v = lasa.data[rows], lasa.target[rows]
        n = int(fraction * len(x))
        creep = speed * rms * v[0] / np.linalg.norm(v[0])
        X += [x[0] - creep * lasa.dt * np.arange(n, 0, -1)[:, None], x]
        y += [np.repeat(creep[None], n, axis=0), v]
        ids.append(np.full(n + len(x), k))
    return np.vstack(X), np.vstack(y), np.concatenate(ids)


@pytest.mark.parametrize("shape, warp", [("Angle", "auto"), ("CShape", None)])
def test_an_attractor_the_demonstrations_head_away_from_is_not_kept(shape, warp):
    # the creeps' slow samples pull LPV-EM's attractor back towards the starts (25 mm from
    # Angle's goal with or without the warp, 42 mm from CShape's without it, before the
    # check), where the demonstrations head away from it: the mean end is the attractor
    lasa = load_lasa(shape, subsample=4)
    X, y, ids = _with_slow_starts(lasa)
    with pytest.warns(UserWarning, match="The attractor LPV-EM learned, .* is not kept"):
        model = StableLPVRegressor(warp=warp, random_state=0).fit(X, y, ids)
    assert_certified(model)
    assert np.linalg.norm(model.attractor_ - lasa.attractor) < 1.0  # mm


def test_the_heading_check_reads_its_fraction_at_every_call():
    from lpv_estimators.lpv import heading

    lasa = load_lasa("Angle", subsample=4)
    X, y, ids = _with_slow_starts(lasa)
    before = heading.ATTRACTOR_APPROACH_FRACTION
    heading.ATTRACTOR_APPROACH_FRACTION = -np.inf  # every learned attractor kept
    try:
        model = StableLPVRegressor(warp=None, random_state=0).fit(X, y, ids)
    finally:
        heading.ATTRACTOR_APPROACH_FRACTION = before
    assert np.linalg.norm(model.attractor_ - lasa.attractor) > 10.0  # mm: the failure


def test_no_check_where_the_demonstrations_end_apart():
    # recordings of a slow system cut long before it settles end as far apart as they start:
    # their mean end is no goal, and the attractor LPV-EM learned is kept
    from types import SimpleNamespace

    from lpv_estimators.lpv.heading import ends_together, unheaded_attractor

    t = np.linspace(0.0, 1.0, 50)[:, None]
    starts = np.array([[10.0, 0.0], [0.0, 10.0], [-10.0, 0.0]])
    ends_apart = [s + t * np.array([3.0, 3.0]) for s in starts]  # all drift the same way
    z = np.vstack(ends_apart)
    u = np.tile(np.array([3.0, 3.0]), (len(z), 1))
    ends = np.array([49, 99, 149])
    fit = (SimpleNamespace(params=SimpleNamespace(attractor=np.array([-50.0, -50.0]))), None)
    assert not ends_together(z[[0, 50, 100]], z[ends])
    assert unheaded_attractor(fit, z, u, ends) is None
    # the same velocities ending together (at the mean end): the learned one is refused
    together = np.vstack([s + t * (np.array([3.0, 3.0]) - s) for s in starts])
    u = np.vstack([np.tile(np.array([3.0, 3.0]) - s, (50, 1)) for s in starts])
    end, learned, to_learned, to_end = unheaded_attractor(fit, together, u, ends)
    np.testing.assert_allclose(end, [3.0, 3.0])
    assert to_learned < 0.5 * to_end


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(1e-3, 1e3), st.floats(-10, 10))
def test_approach_is_a_speed_weighted_cosine(seed, scale, shift):
    from lpv_estimators.lpv.heading import approach

    rng = np.random.default_rng(seed)
    x, v, goal = rng.normal(size=(20, 3)), rng.normal(size=(20, 3)), rng.normal(size=3)
    a = approach(goal, x, v)
    assert -1.0 <= a <= 1.0
    assert approach(goal, x, -v) == pytest.approx(-a, abs=1e-12)
    # in other units, and with samples that do not move added
    assert approach(scale * goal + shift, scale * x + shift, scale * v) == pytest.approx(
        a, abs=1e-9)
    still = np.vstack([v, np.zeros((5, 3))])
    assert approach(goal, np.vstack([x, rng.normal(size=(5, 3))]), still) == pytest.approx(a)
    assert approach(goal, x, np.zeros_like(v)) == 0.0


def test_lower_bound_matches_score_samples(small_2d):
    X, y, _ = small_2d
    model = StableLPVRegressor(n_components=2, random_state=0).fit(X, y)
    assert model.lower_bound_ == pytest.approx(model.score_samples(X, y).mean(), rel=1e-8)
    n = len(X)
    assert model.bic(X, y) > model.aic(X, y) - 1e-9 or n < 8


def test_predict_helpers_agree(small_2d):
    X, y, _ = small_2d
    model = StableLPVRegressor(warp=None, n_components=3, random_state=0).fit(X, y)
    proba = model.predict_proba(X)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    pred = model.predict(X)
    fast = np.array([model.velocity_at(x) for x in X[:50]])
    np.testing.assert_allclose(fast, pred[:50], rtol=1e-10, atol=1e-12)
    perm = np.random.default_rng(0).permutation(len(X))
    np.testing.assert_allclose(model.predict(X[perm]), pred[perm], rtol=1e-12)
    np.testing.assert_allclose(model.predict(X[:7]), pred[:7], rtol=1e-12)


def test_velocity_at_follows_changed_arrays_and_pickles(small_2d):
    # velocity_at keeps its prepared arrays on the policy: they are rebuilt when
    # an array is replaced, and travel through pickle (then are rebuilt)
    X, y, _ = small_2d
    model = StableLPVRegressor(warp=None, n_components=3, random_state=0).fit(X, y)
    before = model.velocity_at(X[0])
    clone = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(clone.velocity_at(X[0]), before)
    model.policy_.A = 2.0 * model.policy_.A
    np.testing.assert_allclose(model.velocity_at(X[0]), 2.0 * before, rtol=1e-12)
    np.testing.assert_allclose(model.velocity_at(X[0]), model.predict(X[:1])[0], rtol=1e-10)


def test_standard_lpv_with_external_scheduling():
    rng = np.random.default_rng(0)
    state = rng.uniform(-2, 2, (600, 2))
    alpha = rng.uniform(-1, 1, (600, 1))
    slow, fast = np.diag([0.5, 0.5]), np.array([[3.0, 1.0], [-1.0, 3.0]])
    A = np.where(alpha[:, :, None] > 0, fast, slow)
    y = -np.einsum("ijk,ik->ij", A, state) + 0.01 * rng.standard_normal((600, 2))
    X = np.hstack([state, alpha])
    model = StableLPVRegressor(warp=None, n_components=2, random_state=0).fit(X, y)
    assert_certified(model)
    assert model.means_.shape == (2, 1)
    assert np.linalg.norm(model.attractor_) < 0.05
    assert model.score(X, y) > 0.97
    with pytest.raises(ValueError, match="quasi-LPV"):
        model.simulate([1.0, 1.0], dt=0.01, n_steps=3)


@settings(max_examples=8, deadline=None)
@given(shift=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
       k=st.floats(1e-2, 1e2))
def test_translation_and_scale_equivariance(small_2d, shift, k):
    X, y, _ = small_2d
    base = StableLPVRegressor(warp=None, n_components=2, random_state=0).fit(X, y)
    moved = StableLPVRegressor(warp=None, n_components=2, random_state=0).fit(k * X + shift, k * y)
    np.testing.assert_allclose(moved.attractor_, k * base.attractor_ + shift,
                               atol=1e-6 * (k + np.abs(shift).max()))
    np.testing.assert_allclose(moved.predict(k * X + shift), k * base.predict(X),
                               rtol=1e-5, atol=1e-6 * k)
    np.testing.assert_allclose(moved.A_, base.A_, rtol=1e-5, atol=1e-7)


def test_pickle_and_joblib_round_trip(small_2d, tmp_path):
    X, y, _ = small_2d
    model = StableLPVRegressor(warp=None, n_components=2, random_state=0).fit(X, y)
    again = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(again.predict(X), model.predict(X))
    joblib.dump(model, tmp_path / "m.joblib")
    np.testing.assert_array_equal(joblib.load(tmp_path / "m.joblib").predict(X), model.predict(X))


def test_random_state_determinism_and_parallel_restarts(small_2d):
    X, y, _ = small_2d
    a = StableLPVRegressor(warp=None, n_components=3, n_init=2, random_state=5).fit(X, y)
    b = StableLPVRegressor(warp=None, n_components=3, n_init=2, random_state=5, n_jobs=2).fit(X, y)
    np.testing.assert_array_equal(a.A_, b.A_)
    np.testing.assert_array_equal(a.attractor_, b.attractor_)
    assert a.lower_bound_ == b.lower_bound_


def test_n_init_keeps_best(small_2d):
    X, y, _ = small_2d
    bounds = [StableLPVRegressor(warp=None, n_components=3, random_state=s).fit(X, y).lower_bound_
              for s in range(3)]
    best = StableLPVRegressor(warp=None, n_components=3, n_init=3, random_state=0).fit(X, y)
    assert best.lower_bound_ >= min(bounds) - 1e-9


def test_warm_start_continues(small_2d):
    X, y, _ = small_2d
    model = StableLPVRegressor(warp=None, n_components=2, max_iter=2, warm_start=True,
                               random_state=0)
    with pytest.warns(ConvergenceWarning):
        model.fit(X, y)
    first = model.lower_bound_
    model.set_params(max_iter=100)
    model.fit(X, y)
    assert model.lower_bound_ >= first - 1e-3
    assert_certified(model)


def test_random_init_and_other_estimators(small_2d):
    X, y, attractor = small_2d
    for est in ("inverse", "likelihood"):
        model = StableLPVRegressor(warp=None, n_components=2, attractor_estimator=est,
                                   init_params="random", random_state=0).fit(X, y)
        assert_certified(model)
        assert np.linalg.norm(model.attractor_ - attractor) < 0.5


def test_other_qp_backend_gives_same_model(small_2d):
    X, y, _ = small_2d
    a = StableLPVRegressor(warp=None, n_components=2, random_state=0).fit(X, y)
    b = StableLPVRegressor(warp=None, n_components=2, solver="clarabel", random_state=0).fit(X, y)
    np.testing.assert_allclose(a.attractor_, b.attractor_, atol=1e-3)
    assert_certified(b)


def test_grid_search_by_demonstration_in_pipeline():
    lasa = load_lasa("Sshape", subsample=10)
    pipe = make_pipeline(StableLPVRegressor(warp=None, random_state=0))
    search = GridSearchCV(pipe, {"stablelpvregressor__n_components": [2, 4]},
                          cv=GroupKFold(n_splits=3), n_jobs=2)
    search.fit(lasa.data, lasa.target, groups=lasa.sequence_ids)
    assert search.best_params_["stablelpvregressor__n_components"] in (2, 4)
    assert np.isfinite(search.cv_results_["mean_test_score"]).all()
    assert_certified(search.best_estimator_[-1])


BAD_INPUTS = [
    ("nan", lambda X, y: (np.where(np.arange(X.size).reshape(X.shape) == 3, np.nan, X), y),
     ValueError, "NaN"),
    ("inf", lambda X, y: (X, np.where(np.arange(y.size).reshape(y.shape) == 2, np.inf, y)),
     ValueError, "infinity"),
    ("3d X", lambda X, y: (X[:, :, None], y), ValueError, "dim 3"),
    ("y rows", lambda X, y: (X, y[:-1]), ValueError, "inconsistent"),
    ("y wider than X", lambda X, y: (X[:, :1], y), ValueError, "state"),
    ("too few for C", lambda X, y: (X[:2], y[:2]), ValueError, "n_components"),
    ("strings", lambda X, y: (X.astype(str).astype(object) + "x", y), ValueError, "convert"),
]


@pytest.mark.parametrize("case, make, exc, match", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input(small_2d, case, make, exc, match):
    X, y, _ = small_2d
    Xb, yb = make(X.copy(), y.copy())
    with pytest.raises(exc, match=match):
        StableLPVRegressor(warp=None, n_components=3).fit(Xb, yb)


@pytest.mark.parametrize("params, exc, match", [
    ({"attractor": [1.0, 2.0, 3.0]}, ValueError, "length 2"),
    ({"attractor": [np.nan, 1.0]}, ValueError, "NaN"),
    ({"attractor": "origin"}, TypeError, "attractor"),
    ({"n_components": 0}, ValueError, "n_components"),
    ({"eps": -1.0}, ValueError, "eps"),
    ({"attractor_estimator": "magic"}, ValueError, "attractor_estimator"),
    ({"solver": "no-such-solver"}, ValueError, "Unknown or unavailable QP solver"),
    ({"solver": 3}, ValueError, "solver"),
])
def test_bad_parameters(small_2d, params, exc, match):
    X, y, _ = small_2d
    with pytest.raises(exc, match=match):
        StableLPVRegressor(warp=None, **{"n_components": 2, **params}).fit(X, y)


def test_predict_rejects_wrong_width(small_2d):
    X, y, _ = small_2d
    model = StableLPVRegressor(warp=None, n_components=2, random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="features"):
        model.predict(np.ones((3, 3)))
    with pytest.raises(ValueError, match="shape"):
        model.score_samples(X, y[:, :1])
    with pytest.raises(ValueError, match="dt"):
        model.simulate(X[0], dt=-1.0, n_steps=3)
    with pytest.raises(ValueError, match="columns"):
        model.simulate(np.ones(3), dt=0.1, n_steps=3)


def test_convergence_warning(small_2d):
    X, y, _ = small_2d
    with pytest.warns(ConvergenceWarning):
        model = StableLPVRegressor(warp=None, n_components=2, max_iter=1, random_state=0).fit(X, y)
    assert not model.converged_
    assert model.n_iter_ == 1
    assert_certified(model)


def test_sklearn_version():
    major, minor = (int(p) for p in sklearn.__version__.split(".")[:2])
    assert (major, minor) >= (1, 8)
