"""Each equation's reference function against its fast variants (docs/architecture.rst).

Random mixtures and states, near the components and far from them (where
densities underflow and the variants fall back on the reference); the
variants must agree to 1e-12 relative.
"""

import numpy as np
import pytest
from scipy.special import logsumexp, softmax
from scipy.stats import multivariate_normal

from lpv_estimators.policy import gaussian, mixture

TOL = 1e-12


def _mixture(rng, C, n):
    """A random quasi-LPV mixture: stable-ish A_c, SPD covariances, positive weights."""
    A = np.stack([np.eye(n) + 0.3 * rng.standard_normal((n, n)) for _ in range(C)])
    L = rng.standard_normal((C, n, n))
    covariances = L @ np.swapaxes(L, 1, 2) + 0.5 * np.eye(n)
    weights = rng.dirichlet(np.ones(C))
    means = 3.0 * rng.standard_normal((C, n))
    return rng.standard_normal(n), A, weights, means, gaussian.cholesky_precisions(covariances)


def _states(rng, n):
    near = 3.0 * rng.standard_normal((40, n))
    far = 1e3 * rng.standard_normal((6, n))  # every density underflows there
    return np.vstack([near, far])


def _close(a, b):
    scale = np.maximum(np.abs(b), 1.0)
    np.testing.assert_array_less(np.abs(a - b), TOL * scale * 10)


@pytest.mark.parametrize("seed", range(3))
def test_gaussian_log_density_and_log_det(seed):
    rng = np.random.default_rng(seed)
    n, C = 3, 4
    _, _, _, means, chol = _mixture(rng, C, n)
    X = rng.standard_normal((25, n))
    covariances = np.linalg.inv(chol @ np.swapaxes(chol, 1, 2))
    expected = np.column_stack([multivariate_normal(m, c).logpdf(X)
                                for m, c in zip(means, covariances)])
    np.testing.assert_allclose(gaussian.log_gaussian(X, means, chol), expected, rtol=1e-10)
    # the component-specific form (residuals per component) equals the shared one
    stacked = np.broadcast_to(X, (C, *X.shape))
    np.testing.assert_allclose(gaussian.log_gaussian(stacked, means, chol),
                               gaussian.log_gaussian(X, means, chol), rtol=TOL, atol=TOL)
    np.testing.assert_allclose(2 * gaussian.cholesky_log_det(chol),
                               -np.linalg.slogdet(covariances)[1], rtol=1e-10)


def test_log_sum_exp_and_normalized_rows_equal_scipy():
    rng = np.random.default_rng(0)
    a = np.vstack([rng.standard_normal((20, 5)) * 30, rng.standard_normal((3, 5)) - 800])
    lse, post = gaussian.normalized_rows(a)
    _close(lse, logsumexp(a, axis=1))
    _close(gaussian.logsumexp_rows(a), logsumexp(a, axis=1))
    np.testing.assert_allclose(post, softmax(a, axis=1), rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, rtol=TOL)
    row = np.full((1, 3), -np.inf)
    assert gaussian.logsumexp_rows(row)[0] == -np.inf


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("seed", range(2))
def test_mixture_velocity_variants_equal_the_reference(n, seed):
    """Eq. 6: ``velocity`` (chunked), ``velocity_and_log_density`` (and its one-state form),
    ``velocity_one`` (the planar Python-float path for n = 2) and ``prepared_velocity``,
    near and far."""
    rng = np.random.default_rng(seed)
    attractor, A, weights, means, chol = _mixture(rng, 4, n)
    x = _states(rng, n)
    h = mixture.activations(x, weights, means, chol)
    reference = -np.einsum("ic,icj->ij", h, np.einsum("cjk,ik->icj", A, x - attractor))
    _close(mixture.velocity(x, x, attractor, A, weights, means, chol, chunk=7), reference)
    v, _ = mixture.velocity_and_log_density(x, x, attractor, A, weights, means, chol)
    _close(v, reference)
    _, log_density = mixture.velocity_and_log_density(x, x, attractor, A, weights, means, chol)
    prepared = mixture.prepare_one(attractor, A, weights, means, chol)
    _close(np.array([mixture.velocity_one(row, prepared) for row in x]), reference)
    one = [mixture.velocity_and_log_density_one(row, prepared) for row in x]
    _close(np.array([v for v, _ in one]), reference)
    _close(np.array([d for _, d in one]), log_density)
    _close(mixture.prepared_velocity(attractor, A, weights, means, chol)(x), reference)


def test_activations_far_away_are_the_nearest_component():
    rng = np.random.default_rng(1)
    _, _, weights, means, chol = _mixture(rng, 3, 2)
    x = np.array([[1e200, -1e200], [3e5, 2e5]])
    h = mixture.activations(x, weights, means, chol)
    assert np.all(np.isfinite(h)) and np.all(h.sum(axis=1) == 1.0)
    assert np.all(np.sort(h, axis=1)[:, -1] == 1.0)


def _warp(rng, n, K=6):
    """A random warp of K steps, each at 80% of its invertibility bound."""
    from lpv_estimators.policy.warp import STEP_BOUND, TranslationWarp

    centers = 2.0 * rng.standard_normal((K, n))
    widths = rng.uniform(0.3, 1.5, K)
    directions = rng.standard_normal((K, n))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return TranslationWarp(centers, widths, (0.8 * STEP_BOUND / widths)[:, None] * directions)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_warp_passes_equal_the_jacobian_and_each_other(n):
    """The warp step psi_j composed: transform, push_forward, pull_back (the planar rows'
    forward Jacobian for n = 2, the stored-gradient backward pass otherwise),
    pull_back_one (Python floats) and inverse, against J_Phi from transform_jacobian."""
    rng = np.random.default_rng(n)
    warp = _warp(rng, n)
    x = np.vstack([2.0 * rng.standard_normal((30, n)), 1e3 * rng.standard_normal((4, n))])
    u = rng.standard_normal(x.shape)
    z, J = warp.transform_jacobian(x)
    _close(warp.transform(x), z)
    zp, up = warp.push_forward(x, u)
    _close(zp, z)
    _close(up, np.einsum("ijk,ik->ij", J, u))
    zb, ub = warp.pull_back(x, lambda rows: u)
    _close(zb, z)
    _close(ub, np.linalg.solve(J, u[:, :, None])[:, :, 0])
    for i in range(len(x)):
        z1, u1 = warp.pull_back_one(x[i], lambda row: u[i])
        _close(z1, z[i])
        _close(u1, ub[i])
    np.testing.assert_allclose(warp.inverse(z), x, rtol=1e-10, atol=1e-10)


def test_controller_pair_filter_is_the_predictive_filter_of_its_pair():
    """Eq. 16 for control: the rollouts' filter over ``{s_curr, s_next}`` is the batch
    predictive filter of the two-subtask chain whose second subtask is absorbing."""
    from lpv_estimators.hmm.passes import predictive
    from lpv_estimators.policy.sequence import pair_filter, termination_logs

    rng = np.random.default_rng(0)
    m = 50
    log_h = np.log(rng.dirichlet([1.0, 1.0], size=m))
    e_curr, e_next = rng.normal(-3, 4, m), rng.normal(-3, 4, m)
    log_end, log_stay = termination_logs(rng.exponential(2.0, m))
    fast = pair_filter(log_h, e_curr, e_next, log_end, log_stay, np.ones(m, bool))
    ends = np.column_stack([log_end, np.zeros(m)])
    stays = np.column_stack([log_stay, np.zeros(m)])
    batch = predictive(log_h + np.column_stack([e_curr, e_next]), ends, stays,
                       "left-to-right")
    _close(fast, batch)
