"""The jointly optimized warp: its parametrization, closed-form derivatives and fit."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lpv_estimators.lpv.em import LPVParams
from lpv_estimators.lpv.warp_joint import (
    JOINT_STEP_FRACTION, blank_warp, optimize_warp, pack, unpack, velocity_residuals,
    warp_tangents, warped_policy,
)
from lpv_estimators.policy.gaussian import cholesky_precisions
from lpv_estimators.policy.mixture import velocity, velocity_jacobian
from lpv_estimators.policy.warp import STEP_BOUND, TranslationWarp


def random_warp(rng, n, n_steps, fraction=0.8):
    centers = rng.normal(size=(n_steps, n))
    widths = rng.uniform(0.3, 3.0, n_steps)
    directions = rng.normal(size=(n_steps, n))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    lengths = fraction * rng.uniform(0.2, 1.0, n_steps) * STEP_BOUND / widths
    return TranslationWarp(centers, widths, directions * lengths[:, None])


def random_params(rng, n, C=3):
    """A quasi-LPV mixture in ``n`` dimensions (components spread, A_c not symmetric)."""
    A = np.array([np.eye(n) + 0.3 * rng.normal(size=(n, n)) for _ in range(C)])
    covariances = np.array([np.eye(n) * rng.uniform(0.3, 1.0) for _ in range(C)])
    return LPVParams(rng.dirichlet(np.ones(C)), rng.normal(size=(C, n)), covariances,
                     0.1 * rng.normal(size=n), A, None, None)


def central_differences(fun, theta, h=1e-6):
    return np.stack([(fun(theta + h * e) - fun(theta - h * e)) / (2 * h)
                     for e in np.eye(theta.size)], axis=-1)


@settings(max_examples=30, deadline=None)
@given(theta=st.lists(st.floats(-30, 30), min_size=5, max_size=5 * 6), n_steps=st.integers(1, 6))
def test_every_parameter_vector_is_an_invertible_warp(theta, n_steps):
    theta = np.resize(np.asarray(theta, dtype=float), n_steps * 5)  # 2-D steps
    warp = unpack(theta, 2)
    # rho |v| = BOUND tanh(|w|): never at or past the bound, whatever theta holds
    assert np.all(warp.slack() >= 1.0 - JOINT_STEP_FRACTION - 1e-12)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_pack_inverts_unpack(n):
    rng = np.random.default_rng(n)
    warp = random_warp(rng, n, 5)
    back = unpack(pack(warp), n)
    for name in ("centers", "widths", "displacements"):
        assert np.allclose(getattr(back, name), getattr(warp, name), rtol=1e-12, atol=1e-14)


def test_pack_shortens_a_step_beyond_the_joint_bound():
    warp = TranslationWarp([[0.0, 0.0]], [2.0], [[0.99 * STEP_BOUND / 2.0, 0.0]])
    back = unpack(pack(warp), 2)
    assert 0 < back.slack()[0] < 1.0 - JOINT_STEP_FRACTION + 1e-3
    assert np.allclose(back.displacements[0, 1], 0.0)


@pytest.mark.parametrize("n_steps", [1, 4, 9])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_tangents_are_the_warp_and_its_derivatives(n, n_steps):
    rng = np.random.default_rng(10 + n + n_steps)
    theta = pack(random_warp(rng, n, n_steps)) + 0.1 * rng.normal(size=n_steps * (2 * n + 1))
    x, vector = rng.normal(size=(7, n)), rng.normal(size=(7, n))
    z, pushed, dz, dpushed = warp_tangents(theta, x, vector)
    # the values are the warp's own passes (its one home)
    z_ref, pushed_ref = unpack(theta, n).push_forward(x, vector)
    assert np.allclose(z, z_ref, rtol=0, atol=1e-13)
    assert np.allclose(pushed, pushed_ref, rtol=0, atol=1e-13)
    numeric_z = central_differences(lambda t: unpack(t, n).push_forward(x, vector)[0], theta)
    numeric_p = central_differences(lambda t: unpack(t, n).push_forward(x, vector)[1], theta)
    assert np.allclose(dz, numeric_z, rtol=1e-6, atol=1e-7)
    assert np.allclose(dpushed, numeric_p, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("n", [2, 3])
def test_residual_jacobian_is_the_derivative_of_the_residuals(n):
    rng = np.random.default_rng(20 + n)
    params = random_params(rng, n)
    theta = pack(random_warp(rng, n, 3))
    x, u, pin = rng.normal(size=(6, n)), rng.normal(size=(6, n)), rng.normal(size=n)
    residuals, jacobian = velocity_residuals(theta, params, x, u, pin, 6.0)
    only = velocity_residuals(theta, params, x, u, pin, 6.0, jacobian=False)
    assert np.array_equal(residuals, only)
    # the policy at theta handed over (as the joint fit does) changes nothing
    policy = warped_policy(theta, params, x)
    given = velocity_residuals(theta, params, x, u, pin, 6.0, policy=policy)
    assert np.array_equal(given[0], residuals) and np.array_equal(given[1], jacobian)
    warp = unpack(theta, n)
    assert np.allclose(policy.velocity, warp.pull_back(x, lambda z: velocity(
        z, z, params.attractor, params.A, params.weights, params.means,
        policy.precisions_chol))[1], rtol=1e-10, atol=1e-12)
    numeric = central_differences(
        lambda t: velocity_residuals(t, params, x, u, pin, 6.0, jacobian=False), theta)
    assert np.allclose(jacobian, numeric, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("n", [1, 2, 4])
def test_velocity_jacobian_is_eq6_and_its_derivative(n):
    rng = np.random.default_rng(30 + n)
    p = random_params(rng, n, C=4)
    chol = cholesky_precisions(p.covariances)
    x = 2.0 * rng.normal(size=(9, n))
    f, J = velocity_jacobian(x, p.attractor, p.A, p.weights, p.means, chol)
    assert np.allclose(f, velocity(x, x, p.attractor, p.A, p.weights, p.means, chol),
                       rtol=0, atol=1e-12)
    h = 1e-6
    numeric = np.stack([
        (velocity(x + h * e, x + h * e, p.attractor, p.A, p.weights, p.means, chol)
         - velocity(x - h * e, x - h * e, p.attractor, p.A, p.weights, p.means, chol)) / (2 * h)
        for e in np.eye(n)], axis=2)
    assert np.allclose(J, numeric, rtol=1e-6, atol=1e-7)


def _warped_field(rng, n):
    """A known warped system: ``x_dot = J^{-1}(x) f(Phi(x))``, f a stable mixture."""
    params = random_params(rng, n)
    skew = rng.normal(size=(3, n, n))
    params.A[:] = np.eye(n) + 0.2 * (skew - np.swapaxes(skew, 1, 2))
    truth = random_warp(rng, n, 4, fraction=0.7)
    x = 1.5 * rng.normal(size=(600, n))
    rows = lambda z: velocity(z, z, params.attractor, params.A, params.weights, params.means,
                              cholesky_precisions(params.covariances))
    _, x_dot = truth.pull_back(x, rows)
    return params, truth, x, x_dot, truth.inverse(params.attractor[None])[0]


@pytest.mark.parametrize("n", [2, 3])
def test_joint_fit_recovers_a_known_warped_field(n):
    """From a start with every displacement halved and the centres moved, the joint fit
    brings the policy's velocities onto the known field's (at fresh states too) and keeps
    x* = Phi^{-1}(z*). Gauss-Newton is local: of six random systems, at least five are
    recovered exactly (without the centres' ridge, which holds them near the start), and
    every fit lowers the error."""
    recovered = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        params, truth, x, x_dot, attractor = _warped_field(rng, n)
        start = TranslationWarp(truth.centers + 0.1 * rng.normal(size=truth.centers.shape),
                                truth.widths, 0.5 * truth.displacements)
        fitted = optimize_warp(params, start, x, x_dot, attractor, max_samples=600,
                               max_evaluations=100, center_ridge=0.0)
        assert fitted is not None
        assert fitted.slack().min() >= 1.0 - JOINT_STEP_FRACTION - 1e-12
        rows = lambda z: velocity(z, z, params.attractor, params.A, params.weights,
                                  params.means, cholesky_precisions(params.covariances))
        fresh = 1.5 * rng.normal(size=(300, n))
        _, expected = truth.pull_back(fresh, rows)
        error_start = np.linalg.norm(start.pull_back(fresh, rows)[1] - expected)
        error_fitted = np.linalg.norm(fitted.pull_back(fresh, rows)[1] - expected)
        assert error_fitted < error_start
        if error_fitted < 1e-6 * error_start:
            recovered += 1
            attractor_moved = fitted.transform(attractor[None])[0] - params.attractor
            assert np.linalg.norm(attractor_moved) < 1e-8
    assert recovered >= 5


def test_the_centres_ridge_keeps_bumps_near_the_start_and_still_fits():
    """With the default ridge the centres move less than without it, and the velocity
    error still falls several-fold from the start."""
    rng = np.random.default_rng(3)
    params, truth, x, x_dot, attractor = _warped_field(rng, 2)
    start = TranslationWarp(truth.centers + 0.3 * rng.normal(size=truth.centers.shape),
                            truth.widths, 0.5 * truth.displacements)
    free = optimize_warp(params, start, x, x_dot, attractor, max_samples=600, center_ridge=0.0)
    held = optimize_warp(params, start, x, x_dot, attractor, max_samples=600)
    moved = [np.linalg.norm(w.centers - start.centers, axis=1).max() for w in (free, held)]
    assert moved[1] < moved[0]
    error = [np.sum(velocity_residuals(pack(w), params, x, x_dot, attractor, 600.0,
                                       jacobian=False) ** 2) for w in (start, held)]
    assert error[1] < 0.3 * error[0]  # measured: 94 -> 20


def test_joint_fit_reports_a_start_it_cannot_improve():
    """At the known warp itself nothing is lower: None, not a copy that claims a gain."""
    rng = np.random.default_rng(7)
    params, truth, x, x_dot, attractor = _warped_field(rng, 2)
    assert optimize_warp(params, truth, x, x_dot, attractor, max_samples=600) is None


def test_joint_fit_survives_a_latent_system_that_overflows():
    """A start whose residuals are not finite is refused, not optimized."""
    rng = np.random.default_rng(8)
    params, truth, x, x_dot, attractor = _warped_field(rng, 2)
    x_dot = x_dot.copy()
    x_dot[0] = np.inf
    assert optimize_warp(params, truth, x, x_dot, attractor) is None


def test_a_step_the_fit_narrows_to_nothing_is_dropped_not_the_whole_fit():
    """A bump narrower than 1e-3 of the spread moves nothing the data see: the fit keeps
    the other steps (it used to refuse the whole warp), each inside its bound."""
    rng = np.random.default_rng(3)
    params, truth, x, x_dot, attractor = _warped_field(rng, 2)
    half = TranslationWarp(truth.centers, truth.widths, 0.5 * truth.displacements)
    start = TranslationWarp(np.vstack([half.centers, x[:1]]), np.r_[half.widths, 5e3],
                            np.vstack([half.displacements, [[1e-5, 0.0]]]))
    fitted = optimize_warp(params, start, x, x_dot, attractor, max_samples=600)
    assert fitted is not None and fitted.n_steps == half.n_steps
    assert np.all(fitted.widths < 1e3) and fitted.slack().min() > 0
    error = [np.sum(velocity_residuals(pack(w), params, x, x_dot, attractor, 600.0,
                                       jacobian=False) ** 2) for w in (half, fitted)]
    assert error[1] < 0.5 * error[0]


@pytest.mark.parametrize("n, n_samples, n_steps", [(2, 300, 12), (3, 300, 24), (2, 9, 12)])
def test_the_blank_start_moves_nothing(n, n_samples, n_steps):
    """Its transform and Jacobian are the identity's exactly, it is deterministic, has at
    most half as many steps as samples, and the joint fit from it lowers a warped
    field's error (its gradient is not zero there)."""
    rng = np.random.default_rng(n_samples)
    x = rng.normal(size=(n_samples, n))
    warp = blank_warp(x, n_steps)
    assert warp.n_steps == min(n_steps, n_samples // 2)
    assert np.array_equal(warp.transform(x), x) and warp.slack().min() == 1.0
    z, J = warp.transform_jacobian(x[:5])
    assert np.array_equal(z, x[:5]) and np.array_equal(J, np.broadcast_to(np.eye(n), (5, n, n)))
    again = blank_warp(x, n_steps)
    assert np.array_equal(again.centers, warp.centers)
    assert np.array_equal(again.widths, warp.widths)
    params, truth, x, x_dot, attractor = _warped_field(np.random.default_rng(3), 2)
    start = blank_warp(x, 12)
    fitted = optimize_warp(params, start, x, x_dot, attractor, max_samples=600)
    assert fitted is not None and fitted.slack().min() > 0
    error = [np.sum(velocity_residuals(pack(w), params, x, x_dot, attractor, 600.0,
                                       jacobian=False) ** 2) for w in (start, fitted)]
    assert error[1] < 0.5 * error[0]
