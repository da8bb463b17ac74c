"""The EM convergence monitor: the history of the bound, its stopping rule, its warning."""

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from lpv_estimators import HMMLPVSequencer, StableLPVRegressor
from lpv_estimators._core.em import ConvergenceMonitor, EMResult, best_of_restarts, em_loop
from lpv_estimators.datasets import load_lasa, make_lasa_sequence


def scripted_run(bounds, max_iter, tol):
    """em_loop over E-steps that return ``bounds`` in turn; counts the M-steps."""
    it = iter(bounds)
    m_steps = []
    monitor = em_loop(lambda: (next(it), None), m_steps.append, max_iter, tol)
    return monitor, len(m_steps)


def test_monitor_stops_when_the_bound_settles():
    monitor, m_steps = scripted_run([-3.0, -2.0, -1.5, -1.45, -1.449], max_iter=10, tol=0.01)
    assert monitor.converged and monitor.n_iter == 5 and m_steps == 4
    assert monitor.history == [-3.0, -2.0, -1.5, -1.45, -1.449]
    assert monitor.lower_bound == -1.449 and not monitor.decreased


def test_monitor_at_max_iter_ends_with_the_final_bound():
    monitor, m_steps = scripted_run([-3.0, -2.0, -1.0, -0.5], max_iter=3, tol=1e-3)
    assert not monitor.converged and monitor.n_iter == 3 and m_steps == 3
    assert monitor.history == [-3.0, -2.0, -1.0, -0.5]   # the last: the final E-step


def test_a_decrease_beyond_tol_is_recorded_and_warned():
    monitor, _ = scripted_run([-3.0, -2.0, -2.5, -2.4, -2.4], max_iter=10, tol=0.01)
    assert monitor.converged and monitor.decreased
    assert monitor.largest_decrease == pytest.approx(0.5)
    small, _ = scripted_run([-3.0, -2.0, -2.005, -2.005], max_iter=10, tol=0.01)
    assert not small.decreased                                # within tol: rounding
    with pytest.warns(ConvergenceWarning, match="decreased by up to 0.5"):
        best_of_restarts(lambda: EMResult(None, monitor), [()], name="test")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        best_of_restarts(lambda: EMResult(None, small), [()], name="test")


def _check_history(model):
    bounds = model.lower_bounds_
    assert bounds[-1] == model.lower_bound_
    assert len(bounds) == model.n_iter_ + (0 if model.converged_ else 1)
    assert np.all(np.diff(bounds) >= -model.tol)           # EM does not decrease it


@pytest.mark.parametrize("lyapunov", ["learned", "identity"])
def test_estimators_keep_the_history(lyapunov):
    lasa = load_lasa("Sshape", subsample=20)
    model = StableLPVRegressor(warp=None, n_components=3, lyapunov=lyapunov, random_state=0)
    _check_history(model.fit(lasa.data, lasa.target, sequence_ids=lasa.sequence_ids))
    short = StableLPVRegressor(warp=None, n_components=3, lyapunov=lyapunov, max_iter=2,
                               random_state=0)
    with pytest.warns(ConvergenceWarning, match="did not converge"):
        short.fit(lasa.data, lasa.target)
    _check_history(short)
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=25, random_state=0)
    sequencer = HMMLPVSequencer(n_subtasks=2, n_components=2, lyapunov=lyapunov,
                                random_state=0)
    _check_history(sequencer.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids))


def test_monitor_prints_at_verbose_2(capsys):
    monitor = ConvergenceMonitor(tol=1e-3, verbose=2)
    monitor.report(-1.0)
    monitor.report(-0.5)
    assert capsys.readouterr().out.split("\n")[:2] == ["  iteration 1: -1.00000",
                                                       "  iteration 2: -0.50000"]


def test_an_lpv_run_carries_its_state_from_m_step_to_m_step():
    """LPVRun: the first M-step at construction, then E/M steps on its own state;
    the attractor's shift is recorded from the second inverse step on."""
    from lpv_estimators.lpv.em import EMSettings, LPVRun

    rng = np.random.default_rng(0)
    state = rng.standard_normal((200, 2))
    velocity = -state @ np.array([[1.0, 0.5], [-0.5, 1.0]]).T
    resp = np.eye(2)[rng.integers(0, 2, 200)]
    settings = EMSettings(eps=1e-3, eps_inv=1e-3, reg_covar=1e-6, solver="osqp",
                          attractor_init="mean")
    run = LPVRun(state, state, velocity, resp, settings)
    assert run.memory.attractor_shift == np.inf          # the first step sets no shift
    bound, resp = run.expectation()
    assert np.isfinite(bound) and np.allclose(resp.sum(axis=1), 1.0)
    before = run.params.attractor.copy()
    run.maximization(resp)
    assert run.memory.attractor_shift == pytest.approx(np.linalg.norm(run.params.attractor - before))
    assert run.expectation()[0] >= bound - 1e-9          # EM on a linear system: no decrease

