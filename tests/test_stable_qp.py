"""The shared least-squares-under-LMI helper."""

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from lpv_estimators import QPSolverError
from lpv_estimators._core import qp_backend as _qp_backend
from lpv_estimators._core import stable_qp as _stable_qp
from lpv_estimators._core.qp_backend import check_solver
from lpv_estimators._core.stable_qp import (
    make_symmetric_part_definite, solve_stable_lsq, symmetric_margin,
)


def random_problem(rng, n_blocks, n):
    size = n_blocks * n * n
    F = rng.standard_normal((3 * size, size))
    P = F.T @ F
    target = rng.standard_normal(size) * 2
    return P, -P @ target, [(k * n * n, n) for k in range(n_blocks)]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 4), n_blocks=st.integers(1, 3),
       eps=st.floats(1e-4, 2.0))
def test_certificate_is_exact(seed, n, n_blocks, eps):
    P, q, blocks = random_problem(np.random.default_rng(seed), n_blocks, n)
    res = solve_stable_lsq(P, q, blocks, eps=eps)
    for start, m in blocks:
        assert symmetric_margin(res.x[start:start + m * m].reshape(m, m)) >= eps


def test_matches_interior_point_reference():
    rng = np.random.default_rng(1)
    P, q, blocks = random_problem(rng, 2, 2)
    res = solve_stable_lsq(P, q, blocks, eps=0.5)
    # brute-force reference: a dense fan of cuts solved by an interior-point solver
    angles = np.linspace(0, np.pi, 721)[:-1]
    rows = []
    for start, n in blocks:
        for a in angles:
            v = np.array([np.cos(a), np.sin(a)])
            g = np.zeros(len(q))
            g[start:start + 4] = -2 * np.outer(v, v).ravel()
            rows.append(g)
    G = np.array(rows)
    # clarabel takes CSC matrices (dense ones are converted with a SparseConversionWarning)
    ref = qpsolvers.solve_qp(sp.csc_matrix(P), q, sp.csc_matrix(G), np.full(len(G), -0.5),
                             solver="clarabel")
    obj = lambda x: 0.5 * x @ P @ x + q @ x  # noqa: E731
    assert obj(res.x) == pytest.approx(obj(ref), rel=1e-3, abs=1e-6)
    np.testing.assert_allclose(res.x, ref, atol=5e-2 * np.abs(ref).max())


def test_feasible_unconstrained_optimum_needs_no_solver():
    target = np.array([[2.0, 1.0], [-1.0, 3.0]])
    res = solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)
    assert res.n_solves == 0
    np.testing.assert_allclose(res.x, target.ravel(), atol=1e-8)


def test_unconstrained_blocks_and_warm_start_cuts():
    rng = np.random.default_rng(2)
    P, q, blocks = random_problem(rng, 2, 2)
    cold = solve_stable_lsq(P, q, blocks, eps=1.0)
    warm = solve_stable_lsq(P, q, blocks, eps=1.0, cuts=cold.cuts)
    assert warm.n_solves <= cold.n_solves
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-3)


def test_a_warm_start_carried_into_an_all_zero_hessian_is_refused():
    """The dual of a warm start is carried in the problem's scale; a problem whose
    Hessian is all zero (a component without samples) has the scale floor 1e-300, where
    the carried dual overflows. The interior point (4-D blocks) starts cold there, without
    warnings."""
    import warnings
    P, q, blocks = random_problem(np.random.default_rng(4), 2, 4)
    first = solve_stable_lsq(P, q, blocks, eps=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = solve_stable_lsq(np.zeros_like(P), np.zeros_like(q), blocks, eps=1.0,
                               cuts=first.cuts)
    for start, n in blocks:
        assert symmetric_margin(res.x[start:start + n * n].reshape(n, n)) >= 1.0


def test_repair_keeps_antisymmetric_part():
    M = np.array([[-1.0, 4.0], [-2.0, 0.5]])
    R, shift = make_symmetric_part_definite(M, 0.3)
    assert shift > 0
    assert symmetric_margin(R) >= 0.3
    np.testing.assert_allclose(R - R.T, M - M.T)


@pytest.fixture
def no_closed_form(monkeypatch):
    """The closed form of 2 x 2 blocks declines: the cutting planes and the barrier answer."""
    monkeypatch.setattr(_stable_qp, "solve_2x2_blocks", lambda *args: None)


@pytest.fixture
def unconverged_barrier(monkeypatch, no_closed_form):
    """The barrier method stops short of its gap: the QP then answers, strictly."""
    real = _stable_qp.barrier_stable_lsq

    def short(*args, **kwargs):
        point = real(*args, **kwargs)
        point.converged = False
        return point

    monkeypatch.setattr(_stable_qp, "barrier_stable_lsq", short)


def test_failing_cut_qp_leaves_the_answer_to_the_interior_point(monkeypatch, no_closed_form):
    calls = []

    def failing(problem, solver, **kwargs):
        calls.append(solver)
        return qpsolvers.Solution(problem)  # found is None: a failure

    monkeypatch.setattr(_qp_backend.qpsolvers, "solve_problem", failing)
    target = np.array([[1.0, 3.0], [-1.0, -0.5]])
    res = solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)
    # one attempt at the cutting-plane QP (no retries, no fallbacks): the
    # converged interior point is the answer, without a polishing QP
    assert calls == ["osqp"]
    assert res.barrier_chosen and res.n_failed == 1 and res.n_solves == 0
    assert symmetric_margin(res.x.reshape(2, 2)) >= 0.1
    # and it is the constrained optimum: the same as with a working QP solver
    monkeypatch.undo()
    np.testing.assert_allclose(
        res.x, solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1).x, atol=1e-5)


def test_solver_failure_falls_back(monkeypatch, unconverged_barrier):
    real = qpsolvers.solve_problem
    calls = []

    def flaky(problem, solver, **kwargs):
        calls.append(solver)
        if solver == "osqp":
            return qpsolvers.Solution(problem)  # found is None: a failure
        return real(problem, solver=solver, **kwargs)

    monkeypatch.setattr(_qp_backend.qpsolvers, "solve_problem", flaky)
    target = np.array([[1.0, 3.0], [-1.0, -0.5]])
    res = solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)
    assert calls[:2] == ["osqp", "osqp"]  # retried with other settings first
    assert res.solver != "osqp"
    assert symmetric_margin(res.x.reshape(2, 2)) >= 0.1


def test_all_solvers_failing_raises(monkeypatch, unconverged_barrier):
    monkeypatch.setattr(_qp_backend.qpsolvers, "solve_problem",
                        lambda problem, solver, **kw: qpsolvers.Solution(problem))
    target = np.array([[1.0, 3.0], [-1.0, -0.5]])
    with pytest.raises(QPSolverError, match="No QP solver returned a solution"):
        solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)


def test_check_solver():
    assert check_solver("osqp") == "osqp"
    with pytest.raises(ValueError, match="installed qpsolvers backends"):
        check_solver("gurobi-but-not-installed")
    with pytest.raises(TypeError):
        check_solver(None)


def test_backend_returning_none_falls_back(monkeypatch, unconverged_barrier):
    real = qpsolvers.solve_problem

    def none_for_osqp(problem, solver, **kwargs):
        return None if solver == "osqp" else real(problem, solver=solver, **kwargs)

    monkeypatch.setattr(_qp_backend.qpsolvers, "solve_problem", none_for_osqp)
    target = np.array([[1.0, 3.0], [-1.0, -0.5]])
    res = solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)
    assert res.solver != "osqp" and res.n_fallbacks == res.n_solves > 0
    assert symmetric_margin(res.x.reshape(2, 2)) >= 0.1


def test_fallbacks_reach_the_fitted_estimator(monkeypatch, capsys, unconverged_barrier):
    from lpv_estimators import StableLPVRegressor
    from lpv_estimators.datasets import load_lasa

    real = qpsolvers.solve_problem
    monkeypatch.setattr(
        _qp_backend.qpsolvers, "solve_problem",
        lambda problem, solver, **kw: (qpsolvers.Solution(problem) if solver == "osqp"
                                       else real(problem, solver=solver, **kw)))
    lasa = load_lasa("CShape", subsample=8)
    model = StableLPVRegressor(warp=None, n_components=4, random_state=0, verbose=1)
    model.fit(lasa.data, lasa.target)
    info = model.solver_info_
    assert info["solver"] == "osqp" and "osqp" not in info["solvers_used"]
    assert info["n_fallbacks"] == info["n_solves"] > 0
    assert "answered by a fallback backend" in capsys.readouterr().out
    assert model.stability_margin_ >= model.eps


def _sdp_reference(H, q, starts, n, eps, P_lyap):
    """The same problem as an SDP, solved by cvxpy with Clarabel (interior point)."""
    cp = pytest.importorskip("cvxpy")
    z = cp.Variable(len(q))
    R = np.linalg.cholesky(P_lyap).T
    R_inv = np.linalg.inv(R)
    cons = []
    for s in starts:
        N = R @ cp.reshape(z[s:s + n * n], (n, n), order="C") @ R_inv
        cons.append(0.5 * (N + N.T) >> (eps / 2) * np.eye(n))
    L = np.linalg.cholesky(H)
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(L.T @ z) + q @ z), cons)
    problem.solve(solver="CLARABEL")
    return problem.value


@pytest.mark.parametrize("n", [2, 3, 4, 6, 8, 10])
@pytest.mark.parametrize("lyapunov", ["identity", "learned"])
def test_matches_sdp_reference_in_any_dimension(n, lyapunov):
    """Same optimum as an interior-point SDP solver, feasible and certified, 2-10 D,
    with a badly conditioned Hessian (nearly one-dimensional local data)."""
    from lpv_estimators.policy.lyapunov import LyapunovConstraint
    rng = np.random.default_rng(n)
    n_blocks = 2
    size = n_blocks * n * n
    F = rng.standard_normal((size, size)) * np.geomspace(1.0, 1e-4, size)
    H = F @ F.T + 1e-8 * np.eye(size)
    target = rng.standard_normal(size) * 3
    q = -H @ target
    U = np.linalg.qr(rng.standard_normal((n, n)))[0]
    P_lyap = np.eye(n) if lyapunov == "identity" else U @ np.diag(np.geomspace(1, 5, n)) @ U.T
    constraint = LyapunovConstraint(n) if lyapunov == "identity" else LyapunovConstraint(P_lyap)
    starts = [k * n * n for k in range(n_blocks)]
    res = solve_stable_lsq(H, q, [(s, n) for s in starts], eps=0.3, constraint=constraint)
    for s in starts:
        assert constraint.margin(res.x[s:s + n * n].reshape(n, n)) >= 0.3
    ours = 0.5 * res.x @ H @ res.x + q @ res.x
    free = -0.5 * q @ np.linalg.solve(H, q)
    ref = _sdp_reference(H, q, starts, n, 0.3, P_lyap)
    # ours is certified feasible, so it can only be below the reference by the
    # reference's own accuracy (Clarabel: ~1e-8 of |objective|); above it by at most
    # 1e-4 of what the constraint costs (ref - free)
    slack = 1e-7 * abs(ref)
    assert ours - ref <= 1e-4 * (ref - free) + slack
    assert ours - ref >= -slack


def _block_problem(rng, n, n_blocks, free):
    """``n_blocks`` constrained ``n x n`` blocks after ``free`` free variables, each
    block coupled with the free variables only, through a badly conditioned ``H``."""
    size = n * n
    n_var = free + n_blocks * size
    H = np.zeros((n_var, n_var))
    for k in range(n_blocks):
        rows = np.r_[0:free, free + k * size:free + (k + 1) * size]
        F = rng.standard_normal((len(rows), len(rows))) * np.geomspace(1.0, 1e-3, len(rows))
        H[np.ix_(rows, rows)] += F @ F.T
    H += 1e-8 * np.eye(n_var)
    q = -H @ (3 * rng.standard_normal(n_var))
    return H, q, [free + k * size for k in range(n_blocks)]


@pytest.mark.parametrize("n", [4, 6])
def test_blocks_coupled_through_free_variables_match_sdp_reference(n):
    """The inverse M-step's structure -- free variables (the attractor) first, then
    blocks coupled with them but not with each other -- solved by eliminating the
    blocks: the same optimum as the SDP, and as the dense Newton solve."""
    from lpv_estimators._core import lmi_barrier as _lmi_barrier
    from lpv_estimators.policy.lyapunov import LyapunovConstraint
    H, q, starts = _block_problem(np.random.default_rng(10 + n), n, 3, free=n)
    size = n * n
    res = solve_stable_lsq(H, q, [(s, n) for s in starts], eps=0.3)
    for s in starts:
        assert symmetric_margin(res.x[s:s + size].reshape(n, n)) >= 0.3
    assert res.n_solves == 0 and res.barrier_chosen  # from 4-D the interior point answers
    ours = 0.5 * res.x @ H @ res.x + q @ res.x
    free = -0.5 * q @ np.linalg.solve(H, q)
    ref = _sdp_reference(H, q, starts, n, 0.3, np.eye(n))
    slack = 1e-7 * abs(ref)
    assert ours - ref <= 1e-4 * (ref - free) + slack
    assert ours - ref >= -slack
    # eliminating the blocks gives the dense Newton solve's answer
    scale = np.abs(H).max()
    x0 = np.linalg.solve(H, -q)
    args = (H / scale, q / scale, starts, n, 0.3, LyapunovConstraint(n))
    eliminated = _lmi_barrier.barrier_stable_lsq(*args, x0=x0)
    dense_problem = _lmi_barrier._Problem

    class Dense(dense_problem):
        def __init__(self, *a, **k):
            super().__init__(*a[:6], coupled=True)

    _lmi_barrier._Problem = Dense
    try:
        dense = _lmi_barrier.barrier_stable_lsq(*args, x0=x0)
    finally:
        _lmi_barrier._Problem = dense_problem
    assert eliminated.converged and dense.converged
    np.testing.assert_allclose(eliminated.x, dense.x, rtol=1e-5, atol=1e-6 * np.abs(dense.x).max())


def test_tiny_degenerate_fit_does_bounded_solver_work():
    """11 samples, a 5-D state and 5 scheduling columns (scikit-learn's multi-output
    check): every constrained problem ends in a few QP solves and without large repairs."""
    import warnings
    from lpv_estimators import StableLPVRegressor

    rng = np.random.RandomState(0)
    X, y = rng.rand(11, 10), rng.rand(11, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = StableLPVRegressor(warp=None, lyapunov="identity").fit(X, y)
    info = model.solver_info_
    assert info["n_solves"] <= 8 * info["n_calls"]  # the cutting-plane loop allowed 50
    assert info["n_newton"] <= 60 * info["n_calls"]  # the log-barrier path took up to 150
    assert info["max_repair"] <= 1e-3
    assert model.stability_margin_ >= model.eps


def test_underdetermined_data_warns_and_supported_data_does_not():
    """Fewer velocity equations than dynamics entries: a warning, and still a
    certified fit; a well-sampled system: no such warning."""
    import warnings
    from lpv_estimators import StableLPVRegressor

    rng = np.random.RandomState(0)
    X, y = rng.rand(11, 10), rng.rand(11, 5)
    with pytest.warns(UserWarning, match="cannot determine the model"):
        model = StableLPVRegressor(warp=None, n_components=3, max_iter=5).fit(X, y)
    assert model.stability_margin_ >= model.eps
    t = np.linspace(0, 3, 200)[:, None]
    X = np.hstack([np.exp(-t) * 2.0, np.exp(-2 * t) * -1.0])
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*cannot determine the model")
        StableLPVRegressor(warp=None, n_components=3, max_iter=5).fit(X, -X * [1.0, 2.0])


@pytest.mark.parametrize("seed", range(40))
def test_closed_form_of_2x2_blocks_is_the_lmi_optimum(seed):
    """The 2 x 2 closed form against the interior point, over every kind of optimum:
    a rank-one boundary, the apex ``sym(N) = eps / 2 I`` (negative definite targets),
    identity and non-identity Lyapunov matrices, badly conditioned Hessians."""
    from lpv_estimators._core.lmi_2x2 import solve_2x2_blocks
    from lpv_estimators._core.lmi_barrier import barrier_stable_lsq
    from lpv_estimators.policy.lyapunov import LyapunovConstraint

    rng = np.random.default_rng(seed)
    n_blocks = 1 + seed % 3
    F = rng.standard_normal((12, 4)) * np.exp(rng.uniform(-3, 3, 4))
    H = np.kron(np.eye(n_blocks), F.T @ F)
    H /= np.abs(H).max()
    target = rng.standard_normal((n_blocks, 2, 2)) * 2
    if seed % 4 == 1:  # negative definite symmetric part, no skew part
        target = -np.abs(target) - np.swapaxes(np.abs(target), 1, 2) - 3 * np.eye(2)
    q = -H @ target.ravel()
    P_lyap = np.eye(2) if seed % 2 else (lambda G: G @ G.T + 0.5 * np.eye(2))(
        rng.standard_normal((2, 2)))
    constraint = LyapunovConstraint(P_lyap)
    starts, eps = [4 * k for k in range(n_blocks)], 0.1 + seed % 5

    z = solve_2x2_blocks(H, q, starts, eps, constraint)
    x_free = np.linalg.solve(H, -q)
    ref = barrier_stable_lsq(H, q, starts, 2, eps, constraint, x0=x_free, gap_tol=1e-10).x

    def f(x):
        return 0.5 * x @ H @ x + q @ x

    assert z is not None
    margins = constraint.margin(z.reshape(-1, 2, 2))
    assert np.all(margins >= eps * (1 - 1e-6))
    # the same optimum: equal objectives, relative to what the constraint costs
    assert f(z) - f(x_free) == pytest.approx(f(ref) - f(x_free), rel=1e-6, abs=1e-12)
    np.testing.assert_allclose(z, ref, atol=1e-4 * max(1.0, np.abs(ref).max()))


def test_fallbacks_follow_the_fixed_order_not_the_registry(monkeypatch, unconverged_barrier):
    """After the requested backend fails, the installed backends are tried in
    ``FALLBACK_ORDER``, whatever order qpsolvers lists them in."""
    real = qpsolvers.solve_problem
    tried = []

    def failing_but_the_last(problem, solver, **kwargs):
        tried.append(solver)
        return real(problem, solver=solver, **kwargs) if solver == "scs" else None

    installed = [s for s in _qp_backend.FALLBACK_ORDER if s in qpsolvers.available_solvers]
    if "scs" not in installed or len(installed) < 3:
        pytest.skip("needs scs and two other backends of FALLBACK_ORDER")
    monkeypatch.setattr(_qp_backend.qpsolvers, "available_solvers",
                        sorted(qpsolvers.available_solvers, reverse=True))  # another order
    monkeypatch.setattr(_qp_backend.qpsolvers, "solve_problem", failing_but_the_last)
    target = np.array([[1.0, 3.0], [-1.0, -0.5]])
    res = solve_stable_lsq(np.eye(4), -target.ravel(), [(0, 2)], eps=0.1)
    order = list(dict.fromkeys(tried))
    assert order == installed[:installed.index("scs") + 1]
    assert res.solver == "scs" and symmetric_margin(res.x.reshape(2, 2)) >= 0.1


def test_a_solution_that_is_not_optimal_is_not_accepted(monkeypatch):
    """``found`` and a finite ``x`` are not enough: ``Solution.is_optimal`` decides."""
    real = qpsolvers.solve_problem

    def off_optimum(problem, solver, **kwargs):
        solution = real(problem, solver=solver, **kwargs)
        if solver == "osqp":
            solution.x = solution.x + 1e-2                 # found, finite, not optimal
        return solution

    monkeypatch.setattr(_qp_backend.qpsolvers, "solve_problem", off_optimum)
    P, q = sp.identity(2, format="csc"), np.array([1.0, 1.0])
    G, h = sp.csc_matrix(np.eye(2)), np.zeros(2)
    x, used = _qp_backend._solve_qp(P, q, G, h, "osqp")
    assert used != "osqp"
    np.testing.assert_allclose(x, [-1.0, -1.0], atol=1e-5)
    assert _qp_backend.OPTIMALITY_TOL == 1e-5


def _few_sample_inverse_problem(seed):
    """The inverse M-step's LMI least squares on 11 samples of a 5-D state with 7
    components under a non-identity ``P``: Hessians of condition ~1e11."""
    from lpv_estimators._core import lmi_barrier as _lmi_barrier
    from lpv_estimators.lpv.mstep_blocks import m_step_inverse
    from lpv_estimators.policy.lyapunov import LyapunovConstraint

    rng = np.random.RandomState(seed)
    n, n_comp, n_samples = 5, 7, 11
    x, v = rng.randn(n_samples, n), rng.randn(n_samples, n)
    resp = np.zeros((n_samples, n_comp))
    resp[np.arange(n_samples), rng.randint(n_comp, size=n_samples)] = 1.0
    P = rng.randn(n, n)
    P = P @ P.T + np.eye(n)
    captured = []
    original = _lmi_barrier.barrier_stable_lsq

    def capture(*args, **kwargs):
        captured.append((args, kwargs))
        return original(*args, **kwargs)

    _stable_qp.barrier_stable_lsq = capture
    try:
        m_step_inverse(x, v, resp, np.stack([np.eye(n)] * n_comp), 0.5, "osqp",
                       constraint=LyapunovConstraint(P / np.linalg.eigvalsh(P)[0]))
    finally:
        _stable_qp.barrier_stable_lsq = original
    return captured[-1]


@pytest.mark.parametrize("seed", range(2, 11))
def test_interior_point_stops_at_its_best_point_when_rounding_stalls(seed, monkeypatch):
    """On nearly singular Hessians rounding stops the duality gap just above its
    tolerance; the method then stops at its best point, within 1e-6 (relative to
    what the constraints cost) of where the whole Newton budget ends, strictly
    feasible and certified."""
    from lpv_estimators._core import barrier_starts as _barrier_starts
    from lpv_estimators._core import lmi_barrier as _lmi_barrier

    args, kwargs = _few_sample_inverse_problem(seed)
    H, q, starts, n, eps, constraint = args
    stalled = _lmi_barrier.barrier_stable_lsq(*args, **kwargs)
    monkeypatch.setattr(_barrier_starts, "_STALL_STEPS", 10 ** 6)
    full = _lmi_barrier.barrier_stable_lsq(*args, **kwargs)

    def objective(z):
        return 0.5 * z @ H @ z + q @ z

    cost = objective(full.x) - objective(np.linalg.solve(H, -q))
    assert stalled.converged and stalled.n_newton < 40
    assert abs(objective(stalled.x) - objective(full.x)) <= 1e-6 * cost
    # stopping at the best point never takes more steps (with multi-threaded BLAS the
    # rounding differs: a stall can be seen on the step where the tolerances are met)
    assert stalled.n_newton <= full.n_newton
    for start in starts:
        M = stalled.x[start:start + n * n].reshape(n, n)
        assert constraint.margin(M[None])[0] > eps


def test_stalls_are_seen():
    """The generator above does produce stalls (so the test above tests them).

    How many of the nine problems stall is decided by rounding, so it depends on
    the BLAS build: 5-7 seen with one numpy, 4 with numpy 2.4.6 (OpenBLAS).
    """
    from lpv_estimators._core import lmi_barrier as _lmi_barrier

    n_stalled = sum(_lmi_barrier.barrier_stable_lsq(*args, **kwargs).n_stalled
                    for args, kwargs in map(_few_sample_inverse_problem, range(2, 11)))
    assert n_stalled >= 2


def test_too_few_samples_for_a_learned_lyapunov_matrix_keep_the_identity():
    """11 samples cannot determine the 15 entries of a 5-D ``P``: the learned form
    warns and fits exactly the identity form, in a bounded number of problems."""
    import warnings
    from sklearn.datasets import make_regression
    from lpv_estimators import StableLPVRegressor

    X, y = make_regression(n_samples=11, n_features=10, n_targets=5, random_state=42)
    with pytest.warns(UserWarning, match="15 entries of a learned 5-D Lyapunov"):
        learned = StableLPVRegressor(warp=None, random_state=0).fit(X, y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        identity = StableLPVRegressor(warp=None, random_state=0, lyapunov="identity").fit(X, y)
    np.testing.assert_array_equal(learned.lyapunov_matrix_, np.eye(5))
    np.testing.assert_array_equal(learned.predict(X), identity.predict(X))
    assert learned.bic(X, y) == identity.bic(X, y)
    assert learned.solver_info_["n_calls"] <= 60  # was 303 (100 EM iterations)
    with warnings.catch_warnings():  # enough samples: P is learned, no such warning
        warnings.simplefilter("ignore")
        warnings.filterwarnings("error", message=".*Lyapunov matrix: fitting")
        StableLPVRegressor(warp=None, n_components=2, max_iter=3, random_state=0).fit(
            *make_regression(n_samples=40, n_features=5, n_targets=5, random_state=0))


def _nearby_problems(seed, n, n_blocks, free, change=1e-3):
    """A block-LMI least squares and the same one with ``H`` and ``q`` changed by
    ``change`` (relative), as between two EM iterations; badly conditioned ``H``,
    ``free`` free variables coupled with every block (the attractor of the inverse
    M-step)."""
    rng = np.random.default_rng(seed)
    H, q, starts = _block_problem(rng, n, n_blocks, free)
    n_var = len(q)
    E = rng.standard_normal((n_var, n_var))
    H2 = H + change * np.abs(H).max() * (E @ E.T) / n_var * (H != 0)
    H2 = 0.5 * (H2 + H2.T) + change * 1e-8 * np.eye(n_var)
    q2 = q * (1 + change * rng.standard_normal(n_var))
    return (H, q), (H2, q2), starts


@pytest.mark.parametrize("free", [0, 4])
def test_warm_started_interior_point_reaches_the_same_optimum_in_fewer_steps(free):
    """Started from the previous call's restart points on a nearby problem: the
    same optimum as the cold start (both within their tolerances), strictly
    feasible, and fewer Newton steps (summed over 6 problems changed by 1e-4;
    between late EM iterations the change is smaller still)."""
    from lpv_estimators._core.lmi_barrier import barrier_stable_lsq
    from lpv_estimators.policy.lyapunov import LyapunovConstraint
    n, eps = 4, 0.3
    constraint = LyapunovConstraint(n)
    cold_steps = warm_steps = n_warm = 0
    for seed in range(6):
        (H, q), (H2, q2), starts = _nearby_problems(seed, n, 3, free, change=1e-4)
        scale = np.abs(H).max()
        first = barrier_stable_lsq(H / scale, q / scale, starts, n, eps, constraint,
                                   x0=np.linalg.solve(H, -q))
        assert first.converged and len(first.restarts) == len(starts)
        args = (H2 / scale, q2 / scale, starts, n, eps, constraint)
        x0 = np.linalg.solve(H2, -q2)
        cold = barrier_stable_lsq(*args, x0=x0)
        warm = barrier_stable_lsq(*args, x0=x0, warm=first.restarts)
        assert cold.converged and warm.converged and cold.n_warm == 0
        for point in (cold, warm):
            for s in starts:
                assert constraint.margin(point.x[s:s + n * n].reshape(n, n)) >= eps

        def f(z):
            return 0.5 * z @ H2 @ z + q2 @ z

        cost = f(cold.x) - f(x0)  # what the constraints cost
        assert abs(f(warm.x) - f(cold.x)) <= 1e-5 * cost + 1e-9 * abs(f(cold.x))
        cold_steps += cold.n_newton
        warm_steps += warm.n_newton
        n_warm += warm.n_warm
    assert n_warm >= 3  # the restart points were taken, not only offered
    assert warm_steps < cold_steps


def test_a_warm_point_outside_the_cones_is_not_taken():
    """A warm point that violates an LMI (here: the unconstrained optimum, with a
    positive dual) is ignored: the answer is the cold start's, bit for bit."""
    from lpv_estimators._core.lmi_barrier import barrier_stable_lsq
    from lpv_estimators.policy.lyapunov import LyapunovConstraint
    n, eps = 4, 0.3
    (H, q), _, starts = _nearby_problems(1, n, 3, 0)
    H, q = H / np.abs(H).max(), q / np.abs(H).max()
    x0 = np.linalg.solve(H, -q)
    constraint = LyapunovConstraint(n)
    assert np.any(constraint.margin(x0.reshape(-1, n, n)) < eps)  # infeasible
    outside = [(x0[s:s + n * n], np.eye(n)) for s in starts]
    cold = barrier_stable_lsq(H, q, starts, n, eps, constraint, x0=x0)
    ignored = barrier_stable_lsq(H, q, starts, n, eps, constraint, x0=x0, warm=outside)
    assert ignored.n_warm == 0 and ignored.n_newton == cold.n_newton
    np.testing.assert_array_equal(ignored.x, cold.x)


def test_solve_stable_lsq_hands_its_interior_point_to_the_next_call():
    """From 4-D on, each block's warm start carries the interior point (variables
    and dual in the problem's own units), and the next call on a nearby problem
    takes it: fewer Newton steps, the same certified optimum."""
    n = 5
    (H, q), (H2, q2), starts = _nearby_problems(3, n, 3, 0)
    blocks = [(s, n) for s in starts]
    first = solve_stable_lsq(H, q, blocks, eps=0.3)
    assert first.barrier_chosen
    assert all(w.interior is not None and w.interior[1].shape == (n, n) for w in first.cuts)
    cold = solve_stable_lsq(H2, q2, blocks, eps=0.3)
    warm = solve_stable_lsq(H2, q2, blocks, eps=0.3, cuts=first.cuts)
    assert warm.n_newton < cold.n_newton
    for res in (cold, warm):
        for s in starts:
            assert symmetric_margin(res.x[s:s + n * n].reshape(n, n)) >= 0.3

    def f(z):
        return 0.5 * z @ H2 @ z + q2 @ z

    cost = f(cold.x) - f(np.linalg.solve(H2, -q2))
    assert abs(f(warm.x) - f(cold.x)) <= 1e-5 * cost


@pytest.mark.parametrize("free", [0, 4])
def test_a_warm_point_of_a_different_problem_costs_little(free):
    """After a 10% change (early EM iterations, the attractor moving) the warm
    point is worse than the cold start: it is left after one short step, and
    the answer is the same certified optimum in at most twice the cold start's
    Newton steps (measured: 0-7 more)."""
    from lpv_estimators._core.lmi_barrier import barrier_stable_lsq
    from lpv_estimators.policy.lyapunov import LyapunovConstraint
    n, eps = 4, 0.3
    constraint = LyapunovConstraint(n)
    for seed in range(5):
        (H, q), (H2, q2), starts = _nearby_problems(seed, n, 3, free, change=0.1)
        scale = np.abs(H).max()
        first = barrier_stable_lsq(H / scale, q / scale, starts, n, eps, constraint,
                                   x0=np.linalg.solve(H, -q))
        args = (H2 / scale, q2 / scale, starts, n, eps, constraint)
        x0 = np.linalg.solve(H2, -q2)
        cold = barrier_stable_lsq(*args, x0=x0)
        warm = barrier_stable_lsq(*args, x0=x0, warm=first.restarts)
        assert warm.converged and warm.n_newton <= 2 * cold.n_newton + 2
        for s in starts:
            assert constraint.margin(warm.x[s:s + n * n].reshape(n, n)) >= eps

        def f(z):
            return 0.5 * z @ H2 @ z + q2 @ z

        assert abs(f(warm.x) - f(cold.x)) <= 1e-5 * (f(cold.x) - f(x0)) + 1e-9 * abs(f(cold.x))
