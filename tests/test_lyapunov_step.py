"""The likelihood refinement of the Lyapunov matrix: its gradient, geometry and effect."""

import warnings

import numpy as np
import pytest

from lpv_estimators import StableLPVRegressor
from lpv_estimators.lpv.mstep_blocks import m_step_forward
from lpv_estimators.lpv.lyapunov_step import (
    LyapunovSearch, forward_objective, lyapunov_gradient, lyapunov_retraction, refine_lyapunov,
)
from lpv_estimators.policy.lyapunov import LyapunovConstraint

from .test_benchmarks_smoke import load_benchmark

scaling = load_benchmark("dimension_scaling.py")  # its systems of known P and the ceiling


def forward_problem(n=2, n_comp=2, seed=1):
    """Moments of a mixture of two rotating systems with noise: the LMI is active."""
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((400, n))
    resp = rng.dirichlet(np.ones(n_comp), 400)
    A_true = np.stack([np.eye(n) * 0.25 + 2.0 * np.triu(rng.standard_normal((n, n)), 1)
                       for _ in range(n_comp)])
    v = -np.einsum("ic,cjk,ik->ij", resp, A_true, d) + 0.1 * rng.standard_normal((400, n))
    moments = tuple(np.einsum("ic,ij,ik->cjk", resp, a, b) for a, b in ((d, d), (v, d), (v, v)))
    return moments, np.stack([np.eye(n)] * n_comp)


def constrained_optimum(P, moments, noise_prec, eps=0.5):
    A, _ = m_step_forward(None, None, None, np.zeros(P.shape[0]), noise_prec, eps, "osqp",
                          constraint=LyapunovConstraint(P), moments=moments[:2])
    return forward_objective(A, moments, noise_prec), A


@pytest.mark.parametrize("n", [2, 3])
def test_gradient_matches_finite_differences_of_the_constrained_optimum(n):
    """The envelope-theorem gradient against central differences of J*(P).

    To 1e-3 relative: the M-step's solution is optimal to its solver's
    tolerance (its margins sit 1e-8 inside the LMI), which leaves 1e-5-1e-4
    of the multipliers' estimate; a search direction needs far less.
    """
    moments, W = forward_problem(n)
    rng = np.random.default_rng(n)
    G = rng.standard_normal((n, n))
    P = G @ G.T + np.eye(n)
    value, A = constrained_optimum(P, moments, W)
    assert np.any(LyapunovConstraint(P).margin(A) <= 0.5 + 1e-6)  # an active LMI
    D = lyapunov_gradient(A, P, moments, W, 0.5)
    assert np.allclose(D, D.T)
    assert abs(np.sum(D * P)) <= 1e-6 * np.linalg.norm(D) * np.linalg.norm(P)  # scale-free
    for _ in range(3):
        E = rng.standard_normal((n, n))
        E = E + E.T
        h = 1e-4
        fd = (constrained_optimum(P + h * E, moments, W)[0]
              - constrained_optimum(P - h * E, moments, W)[0]) / (2 * h)
        assert fd == pytest.approx(np.sum(D * E), rel=1e-3, abs=1e-6 * np.linalg.norm(D))


def test_gradient_vanishes_where_no_lmi_is_active():
    moments, W = forward_problem()
    P = np.eye(2)
    _, A = constrained_optimum(P, moments, W, eps=-50.0)  # every free optimum allowed
    assert np.allclose(lyapunov_gradient(A, P, moments, W, -50.0), 0.0, atol=1e-8)


@pytest.mark.parametrize("step", [1e-3, 0.3, 1.0, 5.0])
def test_retraction_stays_positive_definite_and_moves_log_p_by_the_step(step):
    rng = np.random.default_rng(2)
    G = rng.standard_normal((4, 4))
    P = G @ G.T + 1e-3 * np.eye(4)  # badly conditioned
    P = P / np.linalg.eigvalsh(P)[0]
    D = rng.standard_normal((4, 4))
    moved = lyapunov_retraction(P, D + D.T, step)
    w = np.linalg.eigvalsh(moved)
    assert np.allclose(moved, moved.T) and w[0] == pytest.approx(1.0)
    # the affine-invariant distance log-eigenvalues of P^-1/2 moved P^-1/2: at most step
    # (plus the rescaling to lambda_min = 1, a common shift)
    rel = np.log(np.linalg.eigvals(np.linalg.solve(P, moved)).real)
    assert np.ptp(rel) <= 2 * step + 1e-9


def test_refinement_never_raises_the_objective():
    """Every accepted step lowers J*; a refused one returns the point it was given."""
    moments, W = forward_problem(3, 3, seed=5)
    evaluate = lambda P: constrained_optimum(P, moments, W)  # noqa: E731
    gradient = lambda P, A: lyapunov_gradient(A, P, moments, W, 0.5)  # noqa: E731
    P, search = np.eye(3), LyapunovSearch()
    value, A = evaluate(P)
    values = [value]
    for _ in range(15):
        P, value, A = refine_lyapunov(P, value, A, evaluate, gradient, search, tol=1e-9)
        values.append(value)
        assert value == pytest.approx(evaluate(P)[0], rel=1e-9)
    assert np.all(np.diff(values) <= 0)
    assert values[-1] < 0.99 * values[0] + 0.01 * abs(values[0])  # it does move
    assert search.n_steps >= 1


@pytest.mark.parametrize("kind", ["quadratic", "conditioned"])
def test_fit_reaches_the_same_gates_ceiling_where_only_a_learned_p_certifies(kind):
    """3-D systems certified by P of condition 10 and 100 (not by I): R^2 within 0.02 of the
    unconstrained least squares under the fitted gates, and certified."""
    X, y, ids = scaling.make_system(3, kind)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = StableLPVRegressor(warp=None, lyapunov="likelihood", random_state=0).fit(
            X, y, sequence_ids=ids)
    assert model.score(X, y) >= scaling.same_gates_ceiling(model, X, y) - 0.02
    assert model.stability_margin_ >= model.eps
    assert np.all(LyapunovConstraint(model.lyapunov_matrix_).margin(
        model.A_ * model.time_scale_) >= model.eps)
    assert model.solver_info_["n_lyapunov_steps"] >= 1


def test_learned_form_takes_no_likelihood_step():
    """``lyapunov="learned"``: ``P`` from the demonstrations' descent alone."""
    X, y, ids = scaling.make_system(2, "quadratic")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = StableLPVRegressor(warp=None, lyapunov="learned", random_state=0).fit(
            X, y, sequence_ids=ids)
    assert model.solver_info_["n_lyapunov_steps"] == 0
    assert model.stability_margin_ >= model.eps


def test_likelihood_fits_are_deterministic_and_survive_export_and_pickle():
    import pickle

    from lpv_estimators.export import from_dict, to_dict

    X, y, ids = scaling.make_system(3, "conditioned", n_samples=200)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        first = StableLPVRegressor(warp=None, lyapunov="likelihood", random_state=3).fit(
            X, y, sequence_ids=ids)
        second = StableLPVRegressor(warp=None, lyapunov="likelihood", random_state=3).fit(
            X, y, sequence_ids=ids)
    np.testing.assert_array_equal(first.lyapunov_matrix_, second.lyapunov_matrix_)
    np.testing.assert_array_equal(first.A_, second.A_)
    for copy in (from_dict(to_dict(first)), pickle.loads(pickle.dumps(first))):
        np.testing.assert_allclose(copy.predict(X), first.predict(X), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(copy.lyapunov_matrix_, first.lyapunov_matrix_)


def test_hmm_subtasks_accept_the_likelihood_form():
    from lpv_estimators import HMMLPVSequencer

    X, y, ids = scaling.make_system(2, "quadratic", n_demos=3, n_samples=150)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = HMMLPVSequencer(n_subtasks=2, n_components=2, lyapunov="likelihood",
                                random_state=0).fit(X, y, sequence_ids=ids)
    for s in range(2):
        P = model.lyapunov_matrices_[s]
        assert np.all(LyapunovConstraint(P).margin(model.A_[s] * model.time_scale_) >= model.eps)


def test_refinement_refuses_a_lyapunov_matrix_beyond_the_condition_cap():
    """An objective that wants log P_00 = 20 (condition number 5e8) ends at the cap."""
    from lpv_estimators.lpv.lyapunov_step import LYAPUNOV_MAX_CONDITION, LyapunovSearch

    def evaluate(P):
        return (np.log(P[0, 0]) - 20.0) ** 2, None

    def gradient(P, _):
        return np.diag([2 * (np.log(P[0, 0]) - 20.0) / P[0, 0], 0.0])

    P, search = np.eye(2), LyapunovSearch()
    for _ in range(200):
        P, _, _ = refine_lyapunov(P, *evaluate(P), evaluate, gradient, search, tol=1e-12)
    assert np.linalg.cond(P) <= LYAPUNOV_MAX_CONDITION * (1 + 1e-9)
    assert np.linalg.cond(P) > 0.5 * LYAPUNOV_MAX_CONDITION  # it went as far as allowed
    assert search.settled and search.n_refused >= 1


def test_likelihood_fit_on_receding_demonstrations_is_certified():
    """Demonstrations that move away from where they end: the likelihood step drove P to a
    condition number of 3e13, where the certificate's repair failed (StabilityRepairError)."""
    from scipy.linalg import expm

    from lpv_estimators.lpv.lyapunov_step import LYAPUNOV_MAX_CONDITION

    A = np.array([[3.0, 1.0], [-1.0, 3.0]])
    rng = np.random.default_rng(14)
    X = np.vstack([[expm(-A * t) @ s for t in np.arange(20) * 0.05]
                   for s in rng.uniform(-3, 3, (3, 2))])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = StableLPVRegressor(n_components=1, warp=None, lyapunov="likelihood",
                                   random_state=0).fit(X, X @ A.T,
                                                       sequence_ids=np.repeat([0, 1, 2], 20))
    assert np.linalg.cond(model.lyapunov_matrix_) <= LYAPUNOV_MAX_CONDITION * (1 + 1e-6)
    assert model.stability_margin_ >= model.eps
    assert np.all(LyapunovConstraint(model.lyapunov_matrix_).margin(
        model.A_ * model.time_scale_) >= model.eps * (1 - 1e-9))
