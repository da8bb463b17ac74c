"""The Lyapunov seam: constraint objects, the QP helper in P form, the P-step,
and LPV-EM with a learned quadratic Lyapunov function."""

import warnings

import numpy as np
import pytest
import qpsolvers
import scipy.linalg
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.exceptions import ConvergenceWarning

from lpv_estimators import HMMLPVSequencer, StableLPVRegressor
from lpv_estimators.lpv.lyapunov_step import m_step_lyapunov
from lpv_estimators.policy.lyapunov import LyapunovConstraint, symmetric_margin
from lpv_estimators._core.stable_qp import solve_stable_lsq
from lpv_estimators.datasets import load_lasa, make_lasa_sequence

from .test_lpv import assert_certified, generalized_margins


def random_spd(rng, n, cond=20.0):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (Q * np.exp(rng.uniform(0, np.log(cond), n))) @ Q.T


def stable_for_p_only(rng, n):
    """A = P^{-1} (S + K): A^T P + P A = 2 S > 0, while A + A^T is indefinite."""
    P = np.diag([1.0, 9.0, 4.0][:n])
    for _ in range(100):
        S = np.diag(rng.uniform(1, 2, n))
        K = 3 * rng.standard_normal((n, n))
        A = np.linalg.solve(P, S + K - K.T)
        if symmetric_margin(A) < -0.2:
            return P, A
    raise AssertionError("no such system drawn")


def linear_demos(A, attractor, rng, n_demos=6, n_steps=300, dt=0.01, noise=0.01):
    n = len(attractor)
    X, V = [], []
    for _ in range(n_demos):
        x = attractor + rng.uniform(-5, 5, n)
        xs, vs = [], []
        for _ in range(n_steps):
            v = -A @ (x - attractor)
            xs.append(x.copy())
            vs.append(v)
            x = x + dt * v
        X.append(np.array(xs))
        V.append(np.array(vs) + noise * rng.standard_normal((n_steps, n)))
    return np.vstack(X), np.vstack(V)


# ---------------------------------------------------------------- constraint objects

@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 4))
def test_margin_is_the_generalized_eigenvalue(seed, n):
    rng = np.random.default_rng(seed)
    P = random_spd(rng, n)
    A = rng.standard_normal((3, n, n))
    expected = [scipy.linalg.eigh(M.T @ P + P @ M, P, eigvals_only=True)[0] for M in A]
    np.testing.assert_allclose(LyapunovConstraint(P).margin(A), expected,
                               rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(LyapunovConstraint(n).margin(A), symmetric_margin(A))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 4), eps=st.floats(1e-4, 3.0))
def test_repair_certifies_exactly(seed, n, eps):
    rng = np.random.default_rng(seed)
    con = LyapunovConstraint(random_spd(rng, n))
    M = 2 * rng.standard_normal((n, n))
    R, shift = con.repair(M, eps)
    assert con.margin(R) >= eps
    if con.margin(M) >= eps:
        assert shift == 0.0
        np.testing.assert_array_equal(R, M)


def test_cut_rows_are_the_linearized_lmi():
    rng = np.random.default_rng(0)
    P = random_spd(rng, 3)
    con = LyapunovConstraint(P)
    M = rng.standard_normal((3, 3))
    w, U = con.eigh(M)
    g = con.cut_rows(U.T)  # one row per whitened eigenvector
    # g . vec(M) = u^T (N + N^T) u = the eigenvalue itself
    np.testing.assert_allclose(g @ M.ravel(), w, rtol=1e-10, atol=1e-10)
    # and in the original coordinates: v = R^{-1} u, 2 (P v)^T M v
    R = np.linalg.cholesky(P).T
    V = np.linalg.solve(R, U)
    np.testing.assert_allclose(2 * np.einsum("ki,ij,jk->k", (P @ V).T, M, V), w,
                               rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("P, match", [
    (np.array([[1.0, 2.0], [2.0, 1.0]]), "positive definite"),
    (np.ones((2, 3)), "square"),
    (np.array([[1.0, np.nan], [np.nan, 1.0]]), "finite"),
])
def test_bad_lyapunov_matrix(P, match):
    with pytest.raises(ValueError, match=match):
        LyapunovConstraint(P)


# ---------------------------------------------------------------- QP helper in P form

def test_qp_helper_in_p_form_matches_dense_reference():
    rng = np.random.default_rng(4)
    P_lyap = np.array([[1.0, 0.5], [0.5, 4.0]])
    con = LyapunovConstraint(P_lyap)
    F = rng.standard_normal((12, 8))
    H = F.T @ F
    target = 2 * rng.standard_normal(8)
    q = -H @ target
    blocks = [(0, 2), (4, 2)]
    res = solve_stable_lsq(H, q, blocks, eps=0.5, constraint=con)
    for start, n in blocks:
        assert con.margin(res.x[start:start + 4].reshape(2, 2)) >= 0.5
    # reference: a dense fan of the P-form cuts, by an interior-point solver
    angles = np.linspace(0, np.pi, 721)[:-1]
    U = np.column_stack([np.cos(angles), np.sin(angles)])
    rows = []
    for start, _ in blocks:
        G = np.zeros((len(U), 8))
        G[:, start:start + 4] = -con.cut_rows(U)
        rows.append(G)
    G = np.vstack(rows)
    # clarabel takes CSC matrices (dense ones are converted with a SparseConversionWarning)
    ref = qpsolvers.solve_qp(sp.csc_matrix(H), q, sp.csc_matrix(G), np.full(len(G), -0.5),
                             solver="clarabel")
    obj = lambda x: 0.5 * x @ H @ x + q @ x  # noqa: E731
    assert obj(res.x) == pytest.approx(obj(ref), rel=1e-3, abs=1e-6)


# ---------------------------------------------------------------- the P-step

def test_p_step_finds_a_certificate_of_the_true_system():
    rng = np.random.default_rng(1)
    _, A = stable_for_p_only(rng, 2)
    X, V = linear_demos(A, np.zeros(2), rng, noise=0.0)
    assert np.mean(np.sum(X * V, axis=1) > 0) > 0.01  # |x|^2 climbs on some samples
    P, _ = m_step_lyapunov(X, V, np.zeros(2), 1e-4, "osqp")
    np.testing.assert_allclose(P, P.T)
    assert np.linalg.eigvalsh(P)[0] == pytest.approx(1.0, abs=1e-6)  # normalised
    assert np.all(np.einsum("ij,jk,ik->i", X, P, V) < 0)  # V descends on every sample
    assert LyapunovConstraint(P).margin(A) > 0


def test_p_step_keeps_identity_when_euclidean_distance_already_decreases():
    rng = np.random.default_rng(2)
    A = np.array([[1.0, 0.3], [-0.3, 2.0]])  # A + A^T > 0
    X, V = linear_demos(A, np.zeros(2), rng, noise=0.0)
    P, _ = m_step_lyapunov(X, V, np.zeros(2), 1e-4, "osqp")
    np.testing.assert_allclose(P, np.eye(2), atol=1e-3)


# ---------------------------------------------------------------- LPV-EM with learned P

@pytest.mark.parametrize("n", [2, 3])
def test_learned_form_recovers_system_the_identity_form_cannot(n):
    rng = np.random.default_rng(n)
    _, A = stable_for_p_only(rng, n)
    attractor = np.arange(n) + 0.5
    X, V = linear_demos(A, attractor, rng)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        learned = StableLPVRegressor(warp=None, n_components=1, random_state=0).fit(X, V)
    assert learned.converged_                                 # the learned form converges
    # its bound is not monotone on these noise-free linear systems (it rises above its
    # final value, then falls back), which the monitor reports; nothing else warns
    assert all("lower bound of the best LPV-EM run decreased" in str(w.message)
               for w in caught)
    with warnings.catch_warnings():
        # the identity form cannot represent A; its EM wanders (not converged)
        warnings.simplefilter("ignore", ConvergenceWarning)
        identity = StableLPVRegressor(warp=None, n_components=1, lyapunov="identity",
                                      random_state=0).fit(X, V)
    assert_certified(learned)
    assert_certified(identity)
    assert learned.lyapunov == "learned"
    assert not np.allclose(learned.lyapunov_matrix_, np.eye(n))
    np.testing.assert_allclose(learned.A_[0], A, atol=0.06 * np.abs(A).max())
    assert np.linalg.norm(learned.attractor_ - attractor) < 0.05  # 1% of the spread
    assert learned.score(X, V) > 0.999
    # the identity form cannot represent A: measurably worse
    assert identity.score(X, V) < 0.95
    assert np.abs(identity.A_[0] - A).max() > 5 * np.abs(learned.A_[0] - A).max()


def test_lasa_learned_follows_cshape_better_than_identity():
    from lpv_estimators.metrics import dtw_distance

    lasa = load_lasa("CShape", subsample=4)
    starts = np.searchsorted(lasa.sequence_ids, np.arange(7))
    demo = lasa.data[starts[0]:starts[1]]
    dt = float(np.median(np.diff(lasa.time[starts[0]:starts[1]])))
    dtw = {}
    for form in ("identity", "learned"):
        model = StableLPVRegressor(warp=None, n_components=7, lyapunov=form, random_state=0)
        model.fit(lasa.data, lasa.target)
        assert_certified(model)
        assert np.linalg.norm(model.attractor_ - lasa.attractor) < 1.0  # mm
        path = model.simulate(demo[:1], dt=dt, n_steps=len(demo) - 1, method="rk4")[0]
        dtw[form] = dtw_distance(demo, path)
    # measured: ~870 vs ~2100 mm at this subsampling
    assert dtw["learned"] < 0.6 * dtw["identity"]


# ---------------------------------------------------------------- HMM subtasks

def test_sequencer_learned_subtasks_are_certified_and_converge():
    seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], subsample=20, random_state=0)
    model = HMMLPVSequencer(n_subtasks=3, n_components=3, lyapunov="learned",
                            random_state=0)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    S, C, n, _ = model.A_.shape
    assert model.lyapunov_matrices_.shape == (S, n, n)
    margins = [generalized_margins(model.A_[s], model.lyapunov_matrices_[s]).min()
               * model.time_scale_ for s in range(S)]
    assert min(margins) >= model.eps * (1 - 1e-9)
    assert model.stability_margin_ == pytest.approx(min(margins), rel=1e-7)
    assert any(not np.allclose(P, np.eye(n)) for P in model.lyapunov_matrices_)
    labels = model.predict_subtasks(seq.data, seq.sequence_ids)
    assert (labels == seq.subtasks).mean() > 0.9
    x0 = seq.data[np.flatnonzero(np.r_[True, seq.sequence_ids[1:] != seq.sequence_ids[:-1]])]
    traj, sub, _ = model.simulate(x0, dt=0.01, n_steps=3000)
    assert np.all(sub[:, -1] == S - 1)
    assert np.all(np.linalg.norm(traj[:, -1] - model.attractors_[-1], axis=1) < 0.5)


def test_certify_beyond_rounding_lifts_a_stiff_margin_above_its_rounding():
    from lpv_estimators.policy.lyapunov import ROUNDING, whitened_margins

    rng = np.random.default_rng(3)
    for P in (2, np.array([[2.0, 0.3], [0.3, 1.0]])):
        constraint = LyapunovConstraint(P)
        stiff = np.array([[[1e13, 5.0], [-5.0, -1.0]], [[2.0, 1.0], [0.0, 1.0]]])
        A, margin = constraint.certify(stiff, 1e-3)
        w = whitened_margins(A, constraint.matrix)
        assert not margin > ROUNDING * np.abs(w).max()  # certify alone: within rounding
        A, margin = constraint.certify_beyond_rounding(stiff, 1e-3)
        w = whitened_margins(A, constraint.matrix)
        assert w[:, 0].min() > ROUNDING * np.abs(w).max() and margin >= 1e-3
        # an ordinary stack is certify's result, bit for bit
        ordinary = rng.normal(size=(3, 2, 2))
        np.testing.assert_array_equal(constraint.certify_beyond_rounding(ordinary, 1e-3)[0],
                                      constraint.certify(ordinary, 1e-3)[0])
