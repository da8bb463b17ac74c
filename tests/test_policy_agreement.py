"""The estimators and the numpy-only evaluator give the same velocity everywhere.

On 10^5 states per fitted policy (every estimator, both Lyapunov forms): random
ones around the data, far ones (up to |x| = 1e300, where every Gaussian density
underflows and the activations are their limit), near and exactly at the
attractor, at the component means and on the axes. ``predict`` and the policy's
``evaluate`` run the evaluator's own functions (``lpv_estimators.policy.mixture``),
so they equal :func:`policy_velocity` / the evaluator's eq. 6 exactly; the
single-state fast path ``velocity_at`` and the other normalization of the
activations agree to 1e-10 of the velocity's largest entry.
"""

import numpy as np
import pytest

from lpv_estimators import HMMLPVSequencer, SEDSRegressor, StableLPVRegressor
from lpv_estimators.policy.evaluator import _mixture_velocity_and_log_density
from lpv_estimators.datasets import load_lasa, make_lasa_sequence
from lpv_estimators.export import policy_velocity, to_dict

N_STATES = 100_000
RTOL = 1e-10


def _states(attractor, means, rng, n=N_STATES):
    """Random, far, near-attractor, at-attractor and degenerate states, ``n`` in all."""
    d = attractor.shape[0]
    spread = np.abs(means - attractor).max() + 1.0
    degenerate = np.vstack([
        np.repeat(attractor[None], 10, 0),                        # exactly at the attractor
        means, 0.5 * (means[:1] + means[1:]),                     # at and between the means
        np.zeros((1, d)),
        np.vstack([np.eye(d) * s for s in (1e154, -1e154, 1e200, -1e300, 1e300)]),
        np.full((3, d), 1e154) * [[1.0], [-1.0], [1e146]],        # diagonals, 1e154 to 1e300
    ])
    m = n - len(degenerate)
    u = rng.normal(size=(m, d))
    u /= np.linalg.norm(u, axis=1, keepdims=True)                # random directions
    k = m // 4
    return np.vstack([
        attractor + u[:k] * spread * rng.choice([0.1, 1.0, 10.0], (k, 1)),   # around the data
        u[k:2 * k] * 10.0 ** rng.uniform(0, 300, (k, 1)),                    # far
        u[2 * k:3 * k] * 10.0 ** rng.uniform(150, 160, (k, 1)),              # the overflow edge
        attractor + u[3 * k:] * spread * 10.0 ** rng.uniform(-300, -3, (m - 3 * k, 1)),  # near
        degenerate,
    ])


def assert_same_velocity(actual, desired, floor=1e-300):
    """Finite, and equal to ``RTOL`` of each velocity's largest entry (or of ``floor``)."""
    assert np.all(np.isfinite(actual)) and np.all(np.isfinite(desired))
    error = np.abs(actual - desired).max(axis=1) / np.maximum(np.abs(desired).max(axis=1),
                                                              floor)
    assert error.max() <= RTOL, f"relative error {error.max():.3g} at row {error.argmax()}"


@pytest.fixture(scope="module")
def mixtures():
    lasa = load_lasa("Angle", subsample=10)
    models = {
        "lpv-learned": StableLPVRegressor(n_components=4, random_state=0),
        "lpv-identity": StableLPVRegressor(warp=None, n_components=4, lyapunov="identity",
                                           random_state=0),
        "lpv-known": StableLPVRegressor(warp=None, n_components=3, attractor=[0.0, 0.0],
                                        random_state=0),
        "seds": SEDSRegressor(n_components=3, random_state=0),
    }
    return {k: m.fit(lasa.data, lasa.target) for k, m in models.items()}


@pytest.fixture(scope="module")
def sequencers():
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=20, random_state=0)
    return {lyap: HMMLPVSequencer(n_subtasks=2, n_components=3, lyapunov=lyap, random_state=0)
            .fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
            for lyap in ("identity", "learned")}


@pytest.mark.parametrize("name", ["lpv-learned", "lpv-identity", "lpv-known", "seds"])
def test_predict_equals_the_numpy_evaluator(mixtures, name):
    model = mixtures[name]
    X = _states(model.attractor_, model.means_, np.random.default_rng(0))
    expected = policy_velocity(to_dict(model), X)
    assert_same_velocity(model.predict(X), expected)
    np.testing.assert_array_equal(model.predict(X), expected)   # one implementation
    rows = np.random.default_rng(1).choice(len(X), 300, replace=False)
    rows = np.concatenate([rows, np.arange(len(X) - 30, len(X))])  # the degenerate ones
    # a warped policy's z - z* = Phi(x) - Phi(x*) is a difference of O(|z|) numbers: near
    # the attractor both paths return velocities of rounding size (~1e-16 mm/s), each
    # its own; they agree to RTOL of any velocity above 1e-6 of the demonstrated speeds
    floor = 1e-6 * np.abs(model.predict(X[:1000])).max() if hasattr(model, "warp_") else 1e-300
    assert_same_velocity(np.array([model.velocity_at(x) for x in X[rows]]), expected[rows],
                         floor)


@pytest.mark.parametrize("lyapunov", ["identity", "learned"])
def test_sequencer_subtasks_equal_the_numpy_evaluator(sequencers, lyapunov):
    model = sequencers[lyapunov]
    blocks = to_dict(model)["policy"]["subtasks"]
    for policy, block in zip(model.policy_.subtasks, blocks):
        X = _states(policy.attractor, policy.means, np.random.default_rng(0))
        expected, log_density = _mixture_velocity_and_log_density(block, X, X)
        velocity, package_log_density = policy.evaluate(X, X)
        assert_same_velocity(velocity, expected)
        np.testing.assert_array_equal(velocity, expected)         # one implementation
        np.testing.assert_array_equal(package_log_density, log_density)
        assert_same_velocity(policy.velocity(X, X), expected)
        # log P(alpha), which the sequence filter weighs the subtasks with
        finite = np.isfinite(log_density)
        np.testing.assert_array_equal(np.isfinite(package_log_density), finite)
        np.testing.assert_allclose(package_log_density[finite], log_density[finite],
                                   rtol=RTOL)


def test_rk4_step_is_one_step_per_row_and_fourth_order():
    """The one RK4 (policy, warp fit, benchmarks): per-row steps equal separate calls bit for
    bit, and on x_dot = -A x the error of a step falls as dt^5."""
    import scipy.linalg

    from lpv_estimators.policy.rollout import euler_step, rk4_step

    rng = np.random.default_rng(0)
    A = np.array([[1.0, -2.0], [2.0, 0.5]])
    f = lambda x: -x @ A.T  # noqa: E731
    x = rng.normal(size=(3, 2)) * np.array([[1.0], [1e3], [1e-3]])  # near and far states
    dt = np.array([[0.01], [0.1], [0.05]])
    together = rk4_step(f, x, dt)
    for i in range(3):
        assert np.array_equal(together[i], rk4_step(f, x[i:i + 1], float(dt[i, 0]))[0])
        assert np.array_equal(euler_step(f, x, dt)[i], x[i] + dt[i, 0] * f(x[i:i + 1])[0])
    errors = [np.linalg.norm(rk4_step(f, x[:1], h)[0] - scipy.linalg.expm(-A * h) @ x[0])
              for h in (0.02, 0.01)]
    assert 2 ** 5 * 0.8 < errors[0] / errors[1] < 2 ** 5 * 1.2
