"""Tests for the SEDS baseline."""

import pickle
import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning

from lpv_estimators import SEDSRegressor
from lpv_estimators.seds.opt import (
    OBJECTIVES, SEDSSpec, feasible_params, stability_constraints, unpack,
)
from lpv_estimators.datasets import load_lasa

# ---------------------------------------------------------------- helpers

A_TRUE = np.array([[2.0, 1.0], [-1.0, 1.5]])  # A + A^T = diag(4, 3) > 0
X_STAR = np.array([1.0, -2.0])


def linear_data(n_traj=6, n_steps=80, dt=0.02, noise=0.01, seed=0):
    rng = np.random.default_rng(seed)
    X, V = [], []
    for _ in range(n_traj):
        x = X_STAR + rng.uniform(-3, 3, size=2)
        for _ in range(n_steps):
            v = -A_TRUE @ (x - X_STAR)
            X.append(x)
            V.append(v + noise * rng.standard_normal(2))
            x = x + dt * v
    return np.array(X), np.array(V)


def demo_starts(lasa):
    first = np.r_[0, np.flatnonzero(np.diff(lasa.sequence_ids)) + 1]
    return lasa.data[first]


def assert_certified(model):
    sym = model.A_ + np.swapaxes(model.A_, 1, 2)
    # dimensionless margin: per the fit's time scale
    assert np.linalg.eigvalsh(sym)[:, 0].min() * model.time_scale_ >= model.eps
    assert model.stability_margin_ >= model.eps
    assert model.max_repair_ >= 0


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle", subsample=8)


@pytest.fixture(scope="module")
def lin():
    return linear_data()


# ---------------------------------------------------------------- gradients


def _central_diff(f, theta, h=1e-6):
    g = np.empty_like(theta)
    for i in range(theta.size):
        e = np.zeros_like(theta)
        e[i] = h
        g[i] = (f(theta + e) - f(theta - e)) / (2 * h)
    return g


def _random_problem(fixed, seed=0):
    rng = np.random.default_rng(seed)
    spec = SEDSSpec(3, 2, 1e-4, 1e-3, fixed)
    Z = rng.standard_normal((60, 2))
    U = rng.standard_normal((60, 2))
    theta = 0.5 * rng.standard_normal(spec.n_params)
    return spec, Z, U, theta


@pytest.mark.parametrize("objective", sorted(OBJECTIVES))
@pytest.mark.parametrize("fixed", [None, np.array([0.3, -0.2])], ids=["free", "fixed"])
def test_objective_gradient_matches_finite_differences(objective, fixed):
    spec, Z, U, theta = _random_problem(fixed)
    fun = OBJECTIVES[objective]
    grad = fun(theta, Z, U, spec)[1]
    numeric = _central_diff(lambda t: fun(t, Z, U, spec)[0], theta)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


@pytest.mark.parametrize("fixed", [None, np.array([0.3, -0.2])], ids=["free", "fixed"])
def test_constraint_jacobian_matches_finite_differences(fixed):
    spec, _, _, theta = _random_problem(fixed, seed=1)
    _, jac = stability_constraints(theta, spec)
    for row in range(jac.shape[0]):
        numeric = _central_diff(lambda t: stability_constraints(t, spec)[0][row], theta)
        np.testing.assert_allclose(jac[row], numeric, rtol=1e-5,
                                   atol=1e-6 * np.abs(numeric).max())


def test_feasible_params_keeps_position_gaussians_and_satisfies_constraint():
    spec, _, _, theta = _random_problem(None, seed=2)
    p = unpack(theta, spec)
    theta2, shift = feasible_params(p.weights, p.mu, p.Sigma, p.attractor, spec)
    q = unpack(theta2, spec)
    assert shift > 0  # the random start is infeasible
    assert np.all(stability_constraints(theta2, spec)[0] >= 0)
    np.testing.assert_allclose(q.Sigma[:, :2, :2], p.Sigma[:, :2, :2], atol=1e-10)
    np.testing.assert_allclose(q.weights, p.weights)
    np.testing.assert_allclose(q.mu, p.mu)


# ---------------------------------------------------------------- recovery


@pytest.mark.parametrize("objective", ["likelihood", "mse"])
def test_recovers_known_linear_system(lin, objective):
    X, y = lin
    model = SEDSRegressor(n_components=2, attractor=X_STAR, objective=objective,
                          random_state=0).fit(X, y)
    assert_certified(model)
    np.testing.assert_array_equal(model.attractor_, X_STAR)
    for A in model.A_:
        np.testing.assert_allclose(A, A_TRUE, atol=0.05)
    assert model.score(X, y) > 0.999


def test_known_3d_system_fits(known_system_3d):
    s = known_system_3d
    model = SEDSRegressor(n_components=2, attractor=s["attractor"], random_state=0)
    model.fit(s["X"][::4], s["y"][::4])
    assert_certified(model)
    assert model.score(s["X"], s["y"]) > 0.9


def test_unknown_attractor_of_linear_system(lin):
    X, y = lin
    model = SEDSRegressor(n_components=1, random_state=0).fit(X, y)
    assert_certified(model)
    np.testing.assert_allclose(model.attractor_, X_STAR, atol=0.02)


# ---------------------------------------------------------------- LASA


@pytest.mark.parametrize("objective", ["likelihood", "mse"])
@pytest.mark.parametrize("known", [True, False], ids=["known", "unknown"])
def test_lasa_fit_is_certified_and_convergent(angle, objective, known):
    if objective == "mse" and not known:
        pytest.skip("MSE with a free attractor: covered by the test below")
    att = angle.attractor if known else None
    model = SEDSRegressor(n_components=5, attractor=att, objective=objective,
                          random_state=0).fit(angle.data, angle.target)
    assert_certified(model)
    assert model.n_iter_ >= 1
    assert model.converged_
    if known:
        np.testing.assert_array_equal(model.attractor_, angle.attractor)
    else:
        assert np.linalg.norm(model.attractor_ - angle.attractor) < 25.0  # mm
    roll = model.simulate(demo_starts(angle), dt=0.01, n_steps=3000)
    dist = np.linalg.norm(roll[:, -1] - model.attractor_, axis=1)
    assert dist.max() < 1.0
    assert model.score(angle.data, angle.target) > 0.5


def test_lasa_mse_free_attractor_is_certified(angle):
    # The MSE objective barely constrains a free attractor (the GMR only
    # sees it through the data); SEDS's known weakness. Still certified.
    model = SEDSRegressor(n_components=5, objective="mse", random_state=0)
    model.fit(angle.data, angle.target)
    assert_certified(model)
    assert model.score(angle.data, angle.target) > 0.5
    assert np.all(np.isfinite(model.simulate(demo_starts(angle), dt=0.01, n_steps=200)))


def test_trust_constr_optimizer_runs(lin):
    X, y = lin
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = SEDSRegressor(n_components=1, attractor=X_STAR, optimizer="trust-constr",
                              max_iter=50, random_state=0).fit(X[::4], y[::4])
    assert_certified(model)
    assert model.score(X, y) > 0.9


def test_objective_decreases_from_initialization(angle):
    full = SEDSRegressor(n_components=3, random_state=0).fit(angle.data, angle.target)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        short = SEDSRegressor(n_components=3, max_iter=1, random_state=0)
        short.fit(angle.data, angle.target)
    assert full.lower_bound_ > short.lower_bound_


# ---------------------------------------------------------------- behaviour


def test_unit_invariance(lin):
    X, y = lin
    m1 = SEDSRegressor(n_components=2, random_state=0).fit(X, y)
    m2 = SEDSRegressor(n_components=2, random_state=0).fit(1000 * X, 1000 * y)
    # same problem in dimensionless units up to rounding; the optimizer's
    # stopping point may differ at the level of its tolerance
    np.testing.assert_allclose(m2.attractor_ / 1000, m1.attractor_, atol=1e-3 * np.ptp(X))
    v1 = m1.predict(X)
    np.testing.assert_allclose(m2.predict(1000 * X) / 1000, v1, atol=1e-3 * np.abs(y).max())


def test_deterministic_with_random_state(lin):
    X, y = lin
    a = SEDSRegressor(n_components=2, random_state=3).fit(X, y)
    b = SEDSRegressor(n_components=2, random_state=3).fit(X, y)
    np.testing.assert_array_equal(a.A_, b.A_)
    np.testing.assert_array_equal(a.attractor_, b.attractor_)
    np.testing.assert_array_equal(a.predict(X), b.predict(X))


def test_pickle_and_clone(lin):
    X, y = lin
    model = SEDSRegressor(n_components=2, random_state=0).fit(X, y)
    again = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(again.predict(X), model.predict(X))
    np.testing.assert_array_equal(again.velocity_at(X[0]), model.velocity_at(X[0]))
    assert clone(model).get_params() == model.get_params()
    assert not hasattr(clone(model), "A_")


def test_fit_is_idempotent_and_attributes(lin):
    X, y = lin
    model = SEDSRegressor(n_components=2, random_state=0)
    p1 = model.fit(X, y).predict(X)
    p2 = model.fit(X, y).predict(X)
    np.testing.assert_array_equal(p1, p2)
    C, n = 2, 2
    assert model.n_features_in_ == 2
    assert model.A_.shape == (C, n, n)
    assert model.means_.shape == (C, n) and model.covariances_.shape == (C, n, n)
    assert model.joint_means_.shape == (C, 2 * n)
    assert model.joint_covariances_.shape == (C, 2 * n, 2 * n)
    np.testing.assert_allclose(model.weights_.sum(), 1.0)
    np.testing.assert_allclose(model.predict_proba(X).sum(axis=1), 1.0)
    np.testing.assert_allclose(model.velocity_at(X[5]), model.predict(X[5:6])[0])
    # the joint GMM's velocity means point at the attractor
    np.testing.assert_allclose(model.joint_means_[:, 2:],
                               -np.einsum("kij,kj->ki", model.A_,
                                          model.means_ - model.attractor_), rtol=1e-8,
                               atol=1e-10)


def test_one_dimensional_state():
    rng = np.random.default_rng(0)
    X = rng.uniform(-2, 2, size=(100, 1))
    y = -1.5 * (X[:, 0] - 0.5)
    model = SEDSRegressor(n_components=1, attractor=[0.5], random_state=0).fit(X, y)
    assert model.predict(X).shape == (100,)
    np.testing.assert_allclose(model.A_[0, 0, 0], 1.5, rtol=1e-3)


def test_int_and_float32_input(lin):
    X, y = lin
    m64 = SEDSRegressor(n_components=1, random_state=0).fit(np.round(X * 100), np.round(y * 100))
    assert np.all(np.isfinite(m64.predict(X)))
    m32 = SEDSRegressor(n_components=1, random_state=0).fit(X.astype(np.float32), y)
    assert m32.predict(X.astype(np.float32)).dtype == np.float64


def test_optimizer_failure_falls_back_to_feasible_init(lin, monkeypatch):
    X, y = lin

    def broken(self, fun, theta0, Z, U, spec):
        return np.full_like(theta0, np.nan), 3, False, "broken on purpose"

    monkeypatch.setattr(SEDSRegressor, "_optimize", broken)
    with pytest.warns(ConvergenceWarning, match="falling back"):
        model = SEDSRegressor(n_components=2, random_state=0).fit(X, y)
    assert_certified(model)
    assert not model.converged_
    assert np.all(np.isfinite(model.predict(X)))


def test_a_worse_answer_reported_as_success_is_refused_with_its_reason(lin, monkeypatch):
    """scipy may report success at a point worse than the start: the warning says why the
    answer is not kept, and the model is the feasible initialization's."""
    X, y = lin
    starts = []

    def worse(self, fun, theta0, Z, U, spec):
        starts.append(theta0.copy())
        return theta0 + 0.5, 7, True, "Optimization terminated successfully"

    monkeypatch.setattr(SEDSRegressor, "_optimize", worse)
    with pytest.warns(ConvergenceWarning, match=r"above the initialization's .*falling back"):
        model = SEDSRegressor(n_components=2, random_state=0).fit(X, y)
    assert not model.converged_
    monkeypatch.setattr(SEDSRegressor, "_optimize",
                        lambda self, fun, theta0, Z, U, spec: (theta0, 0, True, "kept"))
    reference = SEDSRegressor(n_components=2, random_state=0).fit(X, y)
    np.testing.assert_array_equal(model.A_, reference.A_)
    np.testing.assert_array_equal(model.attractor_, reference.attractor_)


@pytest.mark.parametrize("attractor, n_components, objective", [
    ([1e6, 1e6], 1, "likelihood"), ([1000.0, 1000.0], 2, "mse")])
def test_attractor_far_from_the_data_fits_certified(attractor, n_components, objective):
    """A fixed attractor 500-500,000 data spreads away: the tied velocity means move so far
    that the start point's covariance is indefinite to rounding (it raised numpy's
    LinAlgError); the fit is certified and its predictions finite."""
    t = np.linspace(0, 1, 20)[:, None]
    X = np.vstack([np.exp(-3 * t) * s for s in ([1.0, 2.0], [-2.0, 1.0], [1.5, -1.0])])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = SEDSRegressor(n_components=n_components, objective=objective,
                              attractor=attractor, random_state=0).fit(
            X, -3 * X, sequence_ids=np.repeat([0, 1, 2], 20))
    assert_certified(model)
    np.testing.assert_array_equal(model.attractor_, attractor)
    assert np.all(np.isfinite(model.predict(X)))


def test_floored_cholesky_factors_a_matrix_indefinite_by_rounding():
    from lpv_estimators.seds.opt import _floored_cholesky
    delta = np.array([1e7, 1e7, 3.0])
    matrix = np.outer(delta, delta) + 1e-6 * np.eye(3)
    matrix[2, 2] -= 2e-6  # indefinite, as rounding leaves it
    L = _floored_cholesky(matrix, 1e-6)
    np.testing.assert_allclose(L @ L.T, matrix, rtol=1e-9, atol=1e-9 * np.abs(matrix).max())
    well = np.array([[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_array_equal(_floored_cholesky(well, 1e-6), np.linalg.cholesky(well))


@pytest.mark.parametrize("value, initial, violation, reason", [
    (np.nan, 1.0, 0.0, "not finite"),
    (2.0, 1.0, 0.0, "above the initialization's"),
    (1.0, 1.0, 1.0, "violates the stability constraints"),
    (0.5, 1.0, 0.0, ""),
])
def test_refusal_reasons(value, initial, violation, reason):
    from lpv_estimators.seds.estimator import _refusal
    text = _refusal(value, initial, violation)
    assert (reason in text) if reason else text == ""


# ---------------------------------------------------------------- bad input


def test_extra_columns_are_rejected(lin):
    X, y = lin
    with pytest.raises(ValueError, match="quasi-LPV"):
        SEDSRegressor(n_components=1).fit(np.hstack([X, X[:, :1]]), y)


@pytest.mark.parametrize(
    "params, error, match",
    [
        (dict(attractor=[1.0, 2.0, 3.0]), ValueError, "attractor must have length"),
        (dict(attractor="origin"), TypeError, "attractor"),
        (dict(attractor=[np.nan, 0.0]), ValueError, "NaN"),
        (dict(objective="direction"), ValueError, "objective"),
        (dict(optimizer="ipopt"), ValueError, "optimizer"),
        (dict(n_components=0), ValueError, "n_components"),
        (dict(eps=0.0), ValueError, "eps"),
        (dict(reg_covar=-1.0), ValueError, "reg_covar"),
        (dict(n_components=1000), ValueError, "n_components"),
    ],
)
def test_bad_parameters(lin, params, error, match):
    X, y = lin
    with pytest.raises(error, match=match):
        SEDSRegressor(**params).fit(X, y)


def test_bad_data(lin):
    X, y = lin
    Xn = X.copy()
    Xn[3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        SEDSRegressor(n_components=1).fit(Xn, y)
    with pytest.raises(ValueError):
        SEDSRegressor(n_components=1).fit(X, y[:-1])
    with pytest.raises(ValueError, match="columns"):
        SEDSRegressor(n_components=1).fit(X[:, :1], y)
    model = SEDSRegressor(n_components=1, random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="features"):
        model.predict(X[:, :1])
    with pytest.raises(ValueError, match="dt"):
        model.simulate(X[0], dt=-1.0, n_steps=3)
