"""The EM skeleton: the run's template and its monitor (the history of the bound, its
stopping rule, its warning)."""

import warnings
from dataclasses import replace

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from lpv_estimators import HMMLPVSequencer, StableLPVRegressor
from lpv_estimators._core.em import ConvergenceMonitor, EMResult, EMRun, best_of_restarts
from lpv_estimators.datasets import load_lasa, make_lasa_sequence


class ScriptedRun(EMRun):
    """E-steps that return ``bounds`` in turn; records the calls of the template."""

    def __init__(self, bounds):
        self.bounds = iter(bounds)
        self.calls = []

    def expectation(self):
        self.calls.append("E")
        return next(self.bounds), len(self.calls)

    def maximization(self, statistics):
        assert statistics == len(self.calls)          # the statistics of the last E-step
        self.calls.append("M")

    def result_params(self):
        self.calls.append("params")
        return "params"


def scripted_run(bounds, max_iter, tol):
    """The monitor of a :class:`ScriptedRun` and its number of M-steps."""
    run = ScriptedRun(bounds)
    result = run.fit(max_iter, tol)
    assert result.params == "params" and result.diagnostics is None
    return result.monitor, run.calls.count("M")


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


class ClimbingRun(ScriptedRun):
    """A :class:`ScriptedRun` whose M-steps say in turn whether they climb the bound."""

    def __init__(self, bounds, climbs):
        super().__init__(bounds)
        self.steps = iter(climbs)

    def climbs(self):
        return next(self.steps)


def test_a_fall_across_a_step_off_the_likelihood_is_no_decrease():
    bounds = [-3.0, -2.0, -2.5, -2.4, -2.4]                  # falls across the 2nd M-step
    off = ClimbingRun(bounds, [True, False, True, True]).fit(10, 0.01).monitor
    assert off.converged and not off.decreased and off.largest_decrease == 0.0
    assert off.history == bounds                               # the history keeps every bound
    on = ClimbingRun(bounds, [False, True, True, True]).fit(10, 0.01).monitor
    assert on.decreased and on.largest_decrease == pytest.approx(0.5)


def test_a_default_fit_whose_attractor_moves_does_not_warn():
    """Leaf_2's kept candidate starts from a system fitted under another warp: its
    attractor moves by the inverse problem (eq. 12, not a likelihood step), and the
    bound falls there. That is not a solver at fault; no ConvergenceWarning."""
    lasa = load_lasa("Leaf_2", subsample=8)
    model = StableLPVRegressor(random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        model.fit(lasa.data, lasa.target, sequence_ids=lasa.sequence_ids)
    assert np.min(np.diff(model.lower_bounds_)) < -model.tol     # the fall is there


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
    shift = np.linalg.norm(run.params.attractor - before)
    assert run.memory.attractor_shift == pytest.approx(shift)
    assert not run.climbs()                              # the inverse step moved it
    fixed = LPVRun(state, state, velocity, resp, replace(settings, fixed_attractor=before))
    fixed.maximization(fixed.expectation()[1])
    assert fixed.climbs()
    assert run.expectation()[0] >= bound - 1e-9          # EM on a linear system: no decrease


def test_the_template_calls_e_m_in_turn_and_ends_with_a_final_e_step():
    run = ScriptedRun([-3.0, -2.0, -1.5, -1.45, -1.449])
    result = run.fit(max_iter=10, tol=0.01)
    assert run.calls == ["E", "M"] * 4 + ["E", "params"]          # converged: no M after
    assert result.converged and result.n_iter == 5 and result.lower_bound == -1.449
    run = ScriptedRun([-3.0, -2.0, -1.0, -0.5])
    result = run.fit(max_iter=3, tol=1e-3)
    assert run.calls == ["E", "M"] * 3 + ["E", "params"]          # the final E-step
    assert result.n_iter == 3 and result.monitor.history == [-3.0, -2.0, -1.0, -0.5]
    run = ScriptedRun([-1.0])
    assert run.fit(max_iter=0, tol=1e-3).monitor.history == [-1.0] and run.calls == ["E", "params"]


class TwoGaussians(EMRun):
    """EM of a 1-D mixture of two Gaussians: the smallest real run on the skeleton."""

    def __init__(self, x, means):
        self.x = x
        self.weights = np.full(2, 0.5)
        self.means = np.asarray(means, dtype=float)
        self.variances = np.full(2, x.var())
        self.calls = []

    def expectation(self):
        self.calls.append("E")
        log_p = np.log(self.weights) - 0.5 * (np.log(2 * np.pi * self.variances)
                                              + (self.x[:, None] - self.means) ** 2
                                              / self.variances)
        log_norm = np.logaddexp(log_p[:, 0], log_p[:, 1])
        return float(log_norm.mean()), np.exp(log_p - log_norm[:, None])

    def maximization(self, resp):
        self.calls.append("M")
        nk = resp.sum(axis=0)
        self.weights = nk / len(self.x)
        self.means = resp.T @ self.x / nk
        self.variances = np.sum(resp * (self.x[:, None] - self.means) ** 2, axis=0) / nk

    def result_params(self):
        return self.weights, self.means, self.variances

    def diagnostics(self):
        return "diagnostics"


def test_a_gaussian_mixture_run_converges_on_the_skeleton():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(-2.0, 0.5, 300), rng.normal(3.0, 1.0, 700)])
    run = TwoGaussians(x, [-1.0, 1.0])
    result = run.fit(max_iter=200, tol=1e-8)
    weights, means, variances = result.params
    assert result.converged and result.diagnostics == "diagnostics"
    assert run.calls == ["E", "M"] * (result.n_iter - 1) + ["E"]
    assert len(result.monitor.history) == result.n_iter and not result.monitor.decreased
    assert np.all(np.diff(result.monitor.history) >= -1e-12)      # EM never decreases it
    np.testing.assert_allclose(means, [-2.0, 3.0], atol=0.1)
    np.testing.assert_allclose(weights, [0.3, 0.7], atol=0.03)
    np.testing.assert_allclose(np.sqrt(variances), [0.5, 1.0], atol=0.1)
    # stopped at max_iter: one more E-step, at the final parameters, closes the history
    short = TwoGaussians(x, [-1.0, 1.0])
    result = short.fit(max_iter=2, tol=1e-8)
    assert short.calls == ["E", "M", "E", "M", "E"] and not result.converged
    assert result.n_iter == 2 and len(result.monitor.history) == 3
    assert result.lower_bound == short.expectation()[0]


def test_a_restart_that_raises_is_dropped_where_another_succeeds():
    """A degenerate start (ValueError: a singular covariance) costs that restart, not the
    fit; where every restart raises, the first error is raised."""
    good, _ = scripted_run([-3.0, -2.0, -1.99], max_iter=10, tol=0.1)
    better, _ = scripted_run([-3.0, -1.0, -0.99], max_iter=10, tol=0.1)

    def run(k):
        if k == 1:
            raise ValueError("A covariance matrix is not positive definite")
        return EMResult(k, good if k == 0 else better)

    with pytest.warns(UserWarning, match=r"1 of 3 test runs failed \(A covariance"):
        best = best_of_restarts(run, [(0,), (1,), (2,)], name="test")
    assert best.params == 2                                   # the best of the others
    with warnings.catch_warnings():
        warnings.simplefilter("error")                        # warn=False: silent
        assert best_of_restarts(run, [(1,), (0,)], name="test", warn=False).params == 0
    with pytest.raises(ValueError, match="not positive definite"):
        best_of_restarts(run, [(1,), (1,)], name="test")
