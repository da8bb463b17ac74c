"""Degenerate cases handled on purpose: what each fix returns, on the smallest example.

The random search over such problems is ``test_small_problems.py``; here each
cause has its own example and the behaviour chosen for it.
"""

import warnings

import numpy as np
import pytest

from lpv_estimators import HMMLPVSequencer, StableLPVRegressor
from lpv_estimators._core import stable_qp as _stable_qp
from lpv_estimators._core.lsq_results import SolverDiagnostics
from lpv_estimators._core.qp_backend import QPSolverError
from lpv_estimators._core.stable_qp import solve_stable_lsq
from lpv_estimators.hmm.termination import termination_cap
from lpv_estimators.lpv import mstep_blocks as _mstep_blocks
from lpv_estimators.lpv.em import EMSettings, fit_lpv_em
from lpv_estimators.lpv.mstep_blocks import free_systems, m_step_forward
from lpv_estimators.lpv.warp_select import AUTO_MIN_DEMO_SAMPLES
from lpv_estimators.lpv.warp_fit import fit_translation_warp
from lpv_estimators.policy.lyapunov import LyapunovConstraint


def _linear_recording(n_samples, n_sequences=1, dim=2, seed=0, A=((1.0, 0.8), (-0.8, 1.0))):
    rng = np.random.default_rng(seed)
    A = np.array(A)[:dim, :dim]
    X, V, ids = [], [], []
    for k, length in enumerate(np.array_split(np.arange(n_samples), n_sequences)):
        x = rng.normal(size=dim) * 3
        for _ in length:
            X.append(x.copy())
            V.append(-A @ x)
            ids.append(k)
            x = x - 0.1 * A @ x
    return np.array(X), np.array(V), np.array(ids)


def test_termination_cap_is_never_zero():
    member = np.ones(6, dtype=bool)
    at_end = np.zeros(6, dtype=bool)
    at_end[[2, 5]] = True
    moving = np.array([0.0, 1.0, 1.0, 0.0, 2.0, 2.0])
    assert termination_cap(moving, at_end, member, 2) == pytest.approx(2 / 2.5)
    # a subtask of pieces of one sample each (no step into their ends): the
    # recording's resolution instead, the RMS moving step of all samples
    one_sample = np.array([0.0, 1.0, 0.0, 0.0, 3.0, 0.0])
    assert termination_cap(one_sample, at_end, at_end, 2) == pytest.approx(2 / 5.0)
    # nothing moves anywhere: no cap
    assert termination_cap(np.zeros(6), at_end, member, 2) == np.inf


@pytest.mark.parametrize("topology", ["left-to-right", "periodic"])
def test_sequencer_on_one_sample_demonstrations(topology):
    # every demonstration a single sample: no step resolves anything (the cap was 0)
    X, y, ids = _linear_recording(6, n_sequences=6)
    model = HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=5, topology=topology,
                            random_state=0).fit(X, y, sequence_ids=ids)
    assert np.all(np.linalg.eigvalsh(model.termination_covariances_) > 0)
    assert np.all(np.isfinite(model.predict(X, sequence_ids=ids)))


def test_greedy_warp_stops_when_every_target_is_met():
    state = np.random.default_rng(0).normal(size=(5, 3))
    warp = fit_translation_warp(state, state.copy(), 10)
    assert warp.n_steps == 0


def _skipped_like_the_plain_fit(X, y, ids, reason):
    """``warp="auto"`` searched nothing, said ``reason``, and is the plain fit."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        auto, plain = (StableLPVRegressor(n_components=2, warp=warp, random_state=0).fit(
            X, y, sequence_ids=ids) for warp in ("auto", None))
    assert reason in auto.warp_skipped_
    assert auto.warp_.n_steps == 0 and not hasattr(auto, "warp_rollout_errors_")
    np.testing.assert_allclose(auto.predict(X), plain.predict(X), rtol=1e-9, atol=1e-12)


def test_auto_warp_on_a_short_recording_keeps_no_warp_and_says_why():
    _skipped_like_the_plain_fit(*_linear_recording(AUTO_MIN_DEMO_SAMPLES - 1),
                                "AUTO_MIN_DEMO_SAMPLES")
    # a stable spiral whose distance to the goal rises and falls: a warp is searched
    X, y, ids = _linear_recording(3 * AUTO_MIN_DEMO_SAMPLES, A=((0.2, 3.0), (-0.3, 0.2)))
    searched = StableLPVRegressor(n_components=2, warp="auto", random_state=0).fit(
        X, y, sequence_ids=ids)
    assert searched.warp_skipped_ is None and len(searched.warp_rollout_errors_) >= 3


def test_auto_warp_on_demonstrations_that_approach_the_goal_searches_nothing():
    # straight, noiseless approaches (1-D: x -> 0 monotonically along every
    # recording): every monotone target is the sample itself
    _skipped_like_the_plain_fit(
        *_linear_recording(3 * AUTO_MIN_DEMO_SAMPLES, n_sequences=3, dim=1, seed=3),
        "approach the goal already")


@pytest.mark.parametrize("mass", [0.0, 1e-300])
def test_a_component_without_responsibility_gets_finite_certified_systems(mass):
    # responsibilities handed to EM (a posterior under another warp) can leave a
    # component with none: its moments underflow and a plain solve overflows
    rng = np.random.default_rng(4)
    state = rng.normal(size=(200, 2))
    velocity = -state @ np.array([[1.0, 0.5], [-0.5, 1.0]]).T
    resp = np.column_stack([np.full(200, mass), np.ones(200), np.ones(200)])
    resp /= resp.sum(axis=1, keepdims=True)
    sdd = np.einsum("i,ij,ik->jk", resp[:, 0], state, state)
    svd = np.einsum("i,ij,ik->jk", resp[:, 0], velocity, state)
    assert np.all(np.isfinite(free_systems(sdd[None], svd[None])))
    result = fit_lpv_em(state, state, velocity, resp, EMSettings(
        eps=1e-3, eps_inv=1e-3, reg_covar=1e-6, solver="osqp", lyapunov="learned"),
                        20, 1e-3)
    A = result.params.A
    assert np.all(np.isfinite(A)) and np.all(np.isfinite(result.params.means))
    margins = result.params.constraint.margin(A)
    assert np.all(margins >= 1e-3 * (1 - 1e-9))


def test_failed_qp_is_retried_with_a_ridge_block_by_block(monkeypatch):
    real = _stable_qp._solve_stable_lsq
    ridges = []

    def fail_first(hessian, q, blocks, *args):
        ridges.append((args[-1], len(blocks)))
        if args[-1] == _stable_qp.RIDGE:
            raise QPSolverError("injected")
        return real(hessian, q, blocks, *args)

    monkeypatch.setattr(_stable_qp, "_solve_stable_lsq", fail_first)
    rng = np.random.default_rng(1)
    targets = rng.normal(size=(2, 3, 3)) - 2 * np.eye(3)  # unstable: constrained
    H = np.eye(18)
    res = solve_stable_lsq(H, targets.ravel(), [(0, 3), (9, 3)], eps=0.1)
    assert ridges == [(_stable_qp.RIDGE, 2), (_stable_qp.RETRY_RIDGE, 1),
                      (_stable_qp.RETRY_RIDGE, 1)]
    margins = LyapunovConstraint(3).margin(res.x.reshape(2, 3, 3))
    assert np.all(margins >= 0.1)


def test_forward_m_step_keeps_the_previous_systems_when_no_solver_answers(monkeypatch):
    def fail(*args, **kwargs):
        raise QPSolverError("injected")

    monkeypatch.setattr(_mstep_blocks, "solve_stable_lsq", fail)
    rng = np.random.default_rng(2)
    state = rng.normal(size=(40, 2))
    velocity = state @ np.array([[1.0, 2.0], [0.0, 1.0]]).T  # x_dot = +M x: unstable
    resp = np.ones((40, 1))
    previous = np.eye(2)[None] * 0.7
    diagnostics = SolverDiagnostics("osqp")
    A, _ = m_step_forward(state, velocity, resp, np.zeros(2), np.eye(2)[None], 1e-3, "osqp",
                          diagnostics=diagnostics, previous=previous)
    np.testing.assert_array_equal(A, previous)
    assert diagnostics.n_kept == 1
    with pytest.raises(QPSolverError):
        m_step_forward(state, velocity, resp, np.zeros(2), np.eye(2)[None], 1e-3, "osqp")


@pytest.mark.parametrize("seed", [14, 19, 29])
def test_forward_m_step_keeps_the_system_of_an_empty_component(seed):
    """Two of three components hold next to no responsibility (moments of 1e-13, one left
    indefinite by rounding): their free systems are garbage, and solving them raised
    numpy's LinAlgError, a StabilityRepairError or a QPSolverError (the seeds are such
    cases). They keep the previous systems, repaired under the constraint (the identity
    without them); the full component is solved as before, bit for bit."""
    from lpv_estimators.policy.lyapunov import LyapunovConstraint

    rng = np.random.default_rng(0)
    for _ in range(seed + 1):  # the draws of the probe that found these seeds, in order
        G = rng.standard_normal((2, 2))
        T = rng.standard_normal((2, 2)) * 1e-13
        svd = np.stack([rng.standard_normal((2, 2)), rng.standard_normal((2, 2)) * 1e-13,
                        -rng.standard_normal((2, 2)) * 1e-13])
    tiny = T @ T.T
    tiny[0, 0] -= 7e-13
    sdd = np.stack([G @ G.T + np.eye(2), tiny, 0.5 * tiny])
    noise = np.broadcast_to(np.eye(2), (3, 2, 2))
    constraint = LyapunovConstraint(2)
    first, _ = m_step_forward(None, None, None, None, noise, 0.05, "osqp", moments=(sdd, svd))
    np.testing.assert_array_equal(first[1:], np.broadcast_to(np.eye(2), (2, 2, 2)))
    previous = np.stack([np.eye(2), [[1.0, 2.0], [-2.0, 0.5]], [[-1.0, 0.0], [0.0, 2.0]]])
    A, _ = m_step_forward(None, None, None, None, noise, 0.05, "osqp", moments=(sdd, svd),
                          previous=previous)
    assert np.all(constraint.margin(A) >= 0.05)
    np.testing.assert_array_equal(A[1], previous[1])           # certified already
    np.testing.assert_array_equal(A[2], constraint.certify(previous[2:], 0.05)[0][0])
    alone, _ = m_step_forward(None, None, None, None, noise[:1], 0.05, "osqp",
                              moments=(sdd[:1], svd[:1]))
    np.testing.assert_array_equal(A[0], alone[0])


def _curved_demos(seed, sign=-1):
    """Three curved 2-D demonstrations of x_dot = sign A x (sign=+1: moving away)."""
    from scipy.linalg import expm

    A = np.array([[3.0, 1.0], [-1.0, 3.0]])
    rng = np.random.default_rng(seed)
    X = np.vstack([[expm(-A * t) @ s for t in np.arange(20) * 0.05]
                   for s in rng.uniform(-3, 3, (3, 2))])
    return X, sign * X @ A.T, np.repeat([0, 1, 2], 20)


def test_zero_reg_covar_failure_is_a_value_error_that_says_so():
    """reg_covar=0 is allowed (as in scikit-learn's mixtures); where a component then
    breaks the M-steps the fit raised the certificate's StabilityRepairError (or numpy's
    LinAlgError, a QPSolverError); it is a ValueError that names the cause, and the
    estimator is left as it was."""
    X, y, ids = _curved_demos(3)
    model = StableLPVRegressor(n_components=1, warp=None, lyapunov="identity",
                               reg_covar=0.0, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match="reg_covar=0 .*positive reg_covar"):
            model.fit(X, y, sequence_ids=ids)
        assert not hasattr(model, "n_features_in_")
        model.set_params(reg_covar=1e-6).fit(X, y, sequence_ids=ids)
    assert model.stability_margin_ >= model.eps


def test_scheduling_all_without_extra_columns_is_quasi_lpv():
    """scheduling="all" on X that holds only the state: alpha is the state, so the model is
    quasi-LPV (simulate said it was fitted with external scheduling parameters)."""
    X, y, ids = _curved_demos(0)
    fits = [StableLPVRegressor(n_components=2, warp=None, scheduling=s, random_state=0).fit(
        X, y, sequence_ids=ids) for s in ("all", "auto")]
    np.testing.assert_array_equal(fits[0].predict(X), fits[1].predict(X))
    paths = [m.simulate(X[:1], dt=0.01, n_steps=10) for m in fits]
    np.testing.assert_array_equal(paths[0], paths[1])


def test_warp_search_on_rows_recorded_twice_is_certified():
    """Three demonstrations whose every row is recorded twice, 1e-12 apart (the fuzzing
    run's data, saved to the last bit; the failure depends on them): with C=4 and two
    restarts one component of a warp candidate emptied and the forward M-step's interior
    point started from a singular slack (numpy's LinAlgError), and then both restarts of
    a candidate raised. The fit is certified."""
    from pathlib import Path

    data = np.load(Path(__file__).parent / "data" / "near_duplicate_rows.npz")
    X, y, ids = data["X"], data["y"], data["ids"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = StableLPVRegressor(n_components=4, warp="auto", lyapunov="identity",
                                   n_init=2, attractor=X[-1], random_state=0).fit(
            X, y, sequence_ids=ids)
    assert model.stability_margin_ >= model.eps
    assert np.all(np.isfinite(model.predict(X)))
