"""The pure kernels on problems small enough to check by brute force."""

import itertools

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
from scipy.special import logsumexp

from lpv_estimators.hmm import passes
from lpv_estimators.lpv.features import QuadraticFeatures
from lpv_estimators.lpv.mstep_blocks import (
    _moments, gaussians_from_moments, m_step_forward, m_step_inverse,
)
from lpv_estimators.lpv.lyapunov_step import m_step_lyapunov
from lpv_estimators.policy.lyapunov import LyapunovConstraint, symmetric_margin
from lpv_estimators.policy.fitted import successors

# ---------------------------------------------------------------- HMM passes


def brute_force(log_start, log_b, log_end, log_stay, lengths, topology):
    """Enumerate every subtask path of every sequence."""
    S = log_b.shape[2]
    nxt = successors(S, topology)
    out = []
    for k, T in enumerate(lengths):
        paths, logs = [], []
        for path in itertools.product(range(S), repeat=T):
            lp = log_start[path[0]] + log_b[k, 0, path[0]]
            for t in range(1, T):
                a, b = path[t - 1], path[t]
                if b == a and not (topology == "left-to-right" and a == S - 1):
                    lp += log_stay[k, t - 1, a]
                elif b == a:  # the last left-to-right subtask is absorbing
                    pass
                elif b == nxt[a]:
                    lp += log_end[k, t - 1, a]
                else:
                    lp = -np.inf
                lp += log_b[k, t, b]
            paths.append(path)
            logs.append(lp)
        out.append((paths, np.array(logs)))
    return out


@pytest.mark.parametrize("topology", ["left-to-right", "periodic"])
def test_passes_match_enumeration(topology):
    rng = np.random.default_rng(0)
    S, lengths = 3, [5, 3]
    starts = np.concatenate([[0], np.cumsum(lengths)])
    N = starts[-1]
    log_b_flat = rng.normal(size=(N, S))
    p_end = rng.uniform(0.05, 0.95, size=(N, S))
    log_start = np.log(rng.dirichlet(np.ones(S)))
    Lb, mask = passes.pad(log_b_flat, starts)
    Le, _ = passes.pad(np.log(p_end), starts)
    Ls, _ = passes.pad(np.log1p(-p_end), starts)
    a_stay, a_move = passes.transition_logs(Le, Ls, topology, mask)
    log_alpha, ll = passes.forward(log_start, Lb, a_stay, a_move, topology)
    log_beta = passes.backward(Lb, a_stay, a_move, topology)
    gamma, stay, move = passes.posteriors(log_alpha, log_beta, Lb, a_stay, a_move, ll,
                                          topology)
    best, best_lp = passes.viterbi(log_start, Lb, a_stay, a_move, topology)
    for k, (paths, logs) in enumerate(brute_force(log_start, Lb, Le, Ls, lengths, topology)):
        T = lengths[k]
        assert ll[k] == pytest.approx(logsumexp(logs), rel=1e-12)
        post = np.exp(logs - logsumexp(logs))
        P = np.array(paths)
        for t in range(T):
            expected = [post[P[:, t] == s].sum() for s in range(S)]
            np.testing.assert_allclose(gamma[k, t], expected, atol=1e-12)
        for t in range(T - 1):
            for s in range(S):
                at_s = P[:, t] == s
                np.testing.assert_allclose(stay[k, t, s], post[at_s & (P[:, t + 1] == s)].sum(),
                                           atol=1e-12)
                nxt = successors(S, topology)[s]
                moved = post[at_s & (P[:, t + 1] == nxt)].sum() if nxt >= 0 else 0.0
                np.testing.assert_allclose(move[k, t, s], moved, atol=1e-12)
        i = int(np.argmax(logs))
        assert best_lp[k] == pytest.approx(logs[i], rel=1e-12)
        np.testing.assert_array_equal(best[k, :T], paths[i])


# ---------------------------------------------------------------- M-steps


def _dense_cut_reference(H, q, starts, eps, constraint, n=2):
    """The LMI QP with a dense fan of cuts, solved by an interior-point solver."""
    angles = np.linspace(0, np.pi, 361)[:-1]
    U = np.column_stack([np.cos(angles), np.sin(angles)])
    rows = []
    for start in starts:
        G = np.zeros((len(U), len(q)))
        G[:, start:start + n * n] = -constraint.cut_rows(U)
        rows.append(G)
    G = np.vstack(rows)
    # clarabel takes CSC matrices (dense ones are converted with a SparseConversionWarning)
    return qpsolvers.solve_qp(sp.csc_matrix(H), q, sp.csc_matrix(G), np.full(len(G), -eps),
                              solver="clarabel")


def _spiral_data(rng, n_samples=300):
    A_true = np.array([[0.5, -3.0], [3.0, 0.5]])  # A + A^T > 0 barely: eps binds
    X = rng.uniform(-2, 2, (n_samples, 2))
    V = -X @ A_true.T + 0.3 * rng.standard_normal((n_samples, 2))
    return X, V


@pytest.mark.parametrize("P", [None, np.array([[1.0, 0.3], [0.3, 2.0]])])
def test_forward_step_is_the_constrained_optimum(P):
    rng = np.random.default_rng(1)
    X, V = _spiral_data(rng)
    resp = np.ones((len(X), 1))
    constraint = LyapunovConstraint(2 if P is None else P)
    W = np.linalg.inv(np.array([[0.5, 0.1], [0.1, 0.3]]))
    eps = 2.0  # binding
    A, _ = m_step_forward(X, V, resp, np.zeros(2), W[None], eps, "osqp",
                          constraint=constraint)
    assert constraint.margin(A[0]) >= eps
    _, _, _, sdd, svd = _moments(resp, X, V)
    H, q = 2 * np.kron(W, sdd[0]), 2 * (W @ svd[0]).ravel()
    ref = _dense_cut_reference(H, q, [0], eps, constraint)
    obj = lambda a: 0.5 * a @ H @ a + q @ a  # noqa: E731
    assert obj(A[0].ravel()) == pytest.approx(obj(ref), rel=1e-3)


def test_inverse_step_is_the_constrained_optimum():
    rng = np.random.default_rng(2)
    X, V = _spiral_data(rng)
    X = X + [1.0, -0.5]  # attractor to find
    resp = rng.dirichlet(np.ones(2), size=len(X))
    W = np.stack([np.eye(2), np.diag([2.0, 0.5])])
    eps_inv = 1.0
    attractor, B, _ = m_step_inverse(X, V, resp, W, eps_inv, "osqp")
    assert np.all(symmetric_margin(B) >= eps_inv)

    def objective(z):  # sum_c sum_i r_ic e^T W_c e, e = x_i - x* + B_c v_i
        x_star, Bs = z[:2], z[2:].reshape(2, 2, 2)
        return sum(np.sum(resp[:, c] * np.einsum(
            "ij,jk,ik->i", e := X - x_star + V @ Bs[c].T, W[c], e)) for c in range(2))

    # reference: the same least squares, written out, with a dense fan of cuts
    n_var = 2 + 8
    basis = np.eye(n_var)
    f0 = objective(np.zeros(n_var))
    g = np.array([(objective(b) - objective(-b)) / 2 for b in basis])
    H = np.array([[(objective(bi + bj) - objective(bi) - objective(bj) + f0)
                   for bj in basis] for bi in basis])
    ref = _dense_cut_reference(H, g, [2, 6], eps_inv, LyapunovConstraint(2))
    z = np.concatenate([attractor, B.ravel()])
    assert objective(z) == pytest.approx(objective(ref), rel=1e-3)
    np.testing.assert_allclose(attractor, ref[:2], atol=1e-2)


def test_gaussians_are_the_weighted_moments():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(50, 2))
    resp = rng.dirichlet(np.ones(3), size=50)
    features = QuadraticFeatures(X, X, np.zeros_like(X))
    weights, means, covs = gaussians_from_moments(features.moments(resp), features.alpha, 0.0)
    np.testing.assert_allclose(weights, resp.mean(axis=0))
    for c in range(3):
        np.testing.assert_allclose(means[c], np.average(X, axis=0, weights=resp[:, c]))
        np.testing.assert_allclose(
            covs[c], np.cov(X.T, aweights=resp[:, c], bias=True), atol=1e-12)


def test_lyapunov_step_beats_a_grid_over_p():
    rng = np.random.default_rng(4)
    A = np.array([[1.0, -4.0], [0.0, 1.0]])  # needs a non-identity P
    X = rng.uniform(-1, 1, (200, 2))
    V = -X @ A.T + 0.5 * rng.standard_normal((200, 2))
    ridge, margin = 1e-4, 0.02
    P, _ = m_step_lyapunov(X, V, np.zeros(2), ridge, "osqp", margin=margin)

    def objective(P):
        nd, nv = np.linalg.norm(X, axis=1), np.linalg.norm(V, axis=1)
        s = np.einsum("ij,jk,ik->i", X, P, V) / (nd * nv) + margin * np.einsum(
            "ij,jk,ik->i", X, P, X) / nd ** 2
        return np.sum(nv / nv.mean() * np.maximum(s, 0)) + ridge * len(X) * np.sum(
            (P - np.eye(2)) ** 2)

    best = np.inf
    for th in np.linspace(0, np.pi, 60, endpoint=False):
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        for k in np.exp(np.linspace(0, np.log(50), 60)):
            best = min(best, objective(R @ np.diag([1.0, k]) @ R.T))
    assert np.linalg.eigvalsh(P)[0] >= 1 - 1e-9
    assert objective(P) <= best * (1 + 1e-3) + 1e-9


@pytest.mark.parametrize("n", [2, 3, 5])
@pytest.mark.parametrize("seed", range(3))
def test_hinge_interior_point_matches_an_sdp_solver(n, seed):
    """The Lyapunov step's exact solver against cvxpy (Clarabel) on random problems."""
    cp = pytest.importorskip("cvxpy")
    from lpv_estimators.lpv.hinge_barrier import hinge_lmi, hinge_objective

    rng = np.random.default_rng(seed)
    G = rng.standard_normal((300, n, n)) + 0.3 * np.eye(n)  # mostly climbing V = |x|^2
    S = (0.5 * (G + np.swapaxes(G, 1, 2))).reshape(300, n * n)
    lam = 10.0 ** rng.uniform(-3, 0)
    point = hinge_lmi(S, lam, rng.standard_normal((n, n)))
    P = cp.Variable((n, n), symmetric=True)
    problem = cp.Problem(cp.Minimize(cp.sum(cp.pos(S @ cp.vec(P, order="C")))
                                     + lam * cp.sum_squares(P - np.eye(n))),
                         [P - np.eye(n) >> 0])
    problem.solve(solver="CLARABEL")
    assert point.converged
    assert np.linalg.eigvalsh(point.P)[0] > 1.0
    assert point.value == pytest.approx(hinge_objective(S, lam, point.P))
    assert point.value <= problem.value * (1 + 1e-6) + 1e-9


def test_lyapunov_step_falls_back_to_mm_rounds(monkeypatch):
    """An interior point that stops short hands its point to the majorize-minimize rounds."""
    from lpv_estimators.lpv import lyapunov_step as _step
    from lpv_estimators.lpv.hinge_barrier import hinge_lmi, hinge_objective
    from lpv_estimators._core.lsq_results import SolverDiagnostics

    rng = np.random.default_rng(4)
    A = np.array([[1.0, -4.0], [0.0, 1.0]])
    X = rng.uniform(-1, 1, (200, 2))
    V = -X @ A.T + 0.5 * rng.standard_normal((200, 2))
    exact, _ = m_step_lyapunov(X, V, np.zeros(2), 1e-4, "osqp")
    monkeypatch.setattr(_step, "hinge_lmi",
                        lambda S, lam, P0=None: hinge_lmi(S, lam, P0, max_newton=3))
    diagnostics = SolverDiagnostics("osqp")
    P, _ = m_step_lyapunov(X, V, np.zeros(2), 1e-4, "osqp", diagnostics=diagnostics)
    S = _step.lyapunov_hinge_rows(X, V, np.zeros(2), 0.02)
    lam = 1e-4 * len(S)
    assert diagnostics.n_calls > 1 and np.linalg.eigvalsh(P)[0] >= 1 - 1e-9  # MM rounds ran
    assert hinge_objective(S, lam, P) <= hinge_objective(S, lam, exact) * 1.01


def test_chunked_statistics_equal_one_block(monkeypatch):
    """E-step and moments summed over blocks of rows equal one pass to 1e-12, and the
    moments are the sums they stand for."""
    from lpv_estimators.lpv import features as _features
    from lpv_estimators.lpv import joint_density as _joint_density
    from lpv_estimators.lpv import mstep_blocks as _mstep_blocks
    from lpv_estimators.lpv.em import LPVParams
    from lpv_estimators.lpv.joint_density import e_step, log_joint

    rng = np.random.default_rng(5)
    n, C, N = 3, 4, 1000
    X, V = rng.standard_normal((N, n)), rng.standard_normal((N, n))
    resp = rng.dirichlet(np.ones(C), size=N)
    params = LPVParams(
        weights=resp.mean(axis=0), means=rng.standard_normal((C, n)),
        covariances=np.stack([np.eye(n) * (1 + c) for c in range(C)]),
        attractor=rng.standard_normal(n), A=rng.standard_normal((C, n, n)),
        noise_covariances=np.stack([np.eye(n) * (2 + c) for c in range(C)]),
        inverse_covariances=np.stack([np.eye(n)] * C))

    def statistics():
        features = QuadraticFeatures(X, X, V)
        return (*e_step(X, X, V, params, features), features.moments(resp),
                *_moments(resp, X, V), log_joint(X, X, V, params))

    whole = statistics()

    def blocks(n_rows, width):
        return [slice(i, min(i + 37, n_rows)) for i in range(0, n_rows, 37)]

    monkeypatch.setattr(_features, "_MAX_STORED", 0)
    monkeypatch.setattr(_features, "row_chunks", blocks)
    monkeypatch.setattr(_joint_density, "row_chunks", blocks)
    monkeypatch.setattr(_mstep_blocks, "row_chunks", blocks)
    for a, b in zip(whole, statistics(), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    # the E-step's quadratic forms are the log-densities, the moments the weighted sums
    log_p = whole[-1]
    np.testing.assert_allclose(whole[0], np.exp(log_p - logsumexp(log_p, axis=1)[:, None]),
                               atol=1e-12)
    z = np.hstack([np.ones((N, 1)), X, V])
    np.testing.assert_allclose(whole[2], np.einsum("ic,ij,ik->cjk", resp, z, z), rtol=1e-12)


@pytest.mark.parametrize("shift", [0.01, 0.3, 3.0])
def test_screened_hinge_step_is_the_full_optimum(shift):
    """Hinges held fixed far from their kink give the full problem's optimum, whether the
    warm start is close (the screened problem answers) or far (the full one does)."""
    from lpv_estimators.lpv.hinge_barrier import hinge_lmi, screened_hinge_lmi

    rng = np.random.default_rng(6)
    G = rng.standard_normal((2000, 3, 3)) + 0.3 * np.eye(3)
    S = (0.5 * (G + np.swapaxes(G, 1, 2))).reshape(2000, 9)
    full = hinge_lmi(S, 0.05)
    D = rng.standard_normal((3, 3))
    screened = screened_hinge_lmi(S, 0.05, full.P + shift * (D + D.T) / 4)
    assert screened.converged
    assert screened.value == pytest.approx(full.value, rel=1e-7)
    np.testing.assert_allclose(screened.P, full.P, atol=1e-4)
