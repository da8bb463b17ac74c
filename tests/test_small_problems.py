"""Every estimator and topology on random small problems: a certified model or a clear error.

Problems like a new user's first recordings: 1-7-D, 5-80 samples, 1-6
demonstrations (some of one sample), from random stable linear systems at
scales 1e-4 to 1e4 and random time steps, with duplicated rows, a constant
column or noisy velocities. ``fit`` either returns a model whose
``predict``, ``score``, ``simulate`` and JSON round trip are finite and whose
certificate holds (checked here from the fitted arrays, not from the
estimator's own margin), or raises ``ValueError`` / ``TypeError`` from the
package's or scikit-learn's own validation, never an error raised inside
numpy or scipy (``LinAlgError``, a reshape, an empty concatenation).
"""

import traceback
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from sklearn.exceptions import ConvergenceWarning

from lpv_estimators import HMMLPVSequencer, SEDSRegressor, StableLPVRegressor
from lpv_estimators.export import load_json, save_json

N_EXAMPLES = 120

CONFIGURATIONS = {
    "lpv-learned": lambda: StableLPVRegressor(warp=None, n_components=3, max_iter=10,
                                              random_state=0),
    "lpv-likelihood": lambda: StableLPVRegressor(warp=None, n_components=3,
                                                 lyapunov="likelihood", max_iter=10,
                                                 random_state=0),
    "lpv-identity": lambda: StableLPVRegressor(warp=None, n_components=3, lyapunov="identity",
                                               max_iter=10, random_state=0),
    "lpv-warp-auto": lambda: StableLPVRegressor(n_components=2, warp="auto", max_iter=5,
                                                random_state=0),
    "seds": lambda: SEDSRegressor(n_components=2, max_iter=20, random_state=0),
    "hmm-left-to-right": lambda: HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=3,
                                                 random_state=0),
    "hmm-periodic": lambda: HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=3,
                                            topology="periodic", random_state=0),
}


@st.composite
def small_problems(draw):
    """``(X, y, sequence_ids)`` of a random stable linear system, recorded badly."""
    n = draw(st.integers(1, 7))
    n_samples = draw(st.sampled_from([5, 6, 8, 11, 15, 26, 40, 80]))
    n_sequences = draw(st.integers(1, min(6, n_samples)))
    scale = 10.0 ** draw(st.floats(-4, 4))
    dt = 10.0 ** draw(st.floats(-3, 0))
    defect = draw(st.sampled_from(["none", "duplicate", "constant", "noise"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    M = rng.normal(size=(n, n))
    skew = rng.normal(size=(n, n))
    A = M @ M.T / n + 0.2 * np.eye(n) + 0.5 * (skew - skew.T)  # A + A^T > 0: stable
    attractor = scale * rng.normal(size=n)
    cuts = np.sort(rng.choice(np.arange(1, n_samples), n_sequences - 1, replace=False))
    lengths = np.diff(np.concatenate([[0], cuts, [n_samples]]))
    X, V, ids = [], [], []
    for k, length in enumerate(lengths):
        x = attractor + scale * rng.normal(size=n)
        for _ in range(length):
            v = -A @ (x - attractor)
            X.append(x.copy())
            V.append(v)
            ids.append(k)
            x = x + dt * v
    X, V, ids = np.array(X), np.array(V), np.array(ids)
    if defect == "duplicate":
        i = rng.integers(0, n_samples - 1)
        X[i + 1], V[i + 1] = X[i], V[i]
    elif defect == "constant":
        X[:, rng.integers(0, n)] = X[0, 0]
    elif defect == "noise":
        V = V + 0.3 * np.std(V) * rng.normal(size=V.shape)
    return X, V, ids


def _raised_by_validation(exc):
    """True when ``exc`` was raised by the package's code or scikit-learn's validation."""
    origin = traceback.extract_tb(exc.__traceback__)[-1].filename.replace("\\", "/")
    return "/lpv_estimators/" in origin or "/sklearn/utils/" in origin


def _certified_margin(model):
    """min_c lambda_min of the fitted certificate, recomputed from the arrays."""
    if isinstance(model, HMMLPVSequencer):
        return min(_certified_margin_of(sub.A, sub.lyapunov_matrix, sub.time_scale)
                   for sub in model.policy_.subtasks)
    latent = getattr(model.policy_, "latent", model.policy_)
    return _certified_margin_of(latent.A, latent.lyapunov_matrix, latent.time_scale)


def _certified_margin_of(A, P, time_scale):
    # generalized eigenvalues of (A^T P + P A, P) through P = R^T R
    R = np.linalg.cholesky(P).T
    N = R @ A @ np.linalg.inv(R)
    return time_scale * np.linalg.eigvalsh(N + np.swapaxes(N, 1, 2))[:, 0].min()


@pytest.mark.parametrize("name", list(CONFIGURATIONS))
@seed(20261223)  # the same problems in every run (and CI) whatever the file's text
@settings(max_examples=N_EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(problem=small_problems())
def test_fit_is_certified_or_refused(name, problem, tmp_path_factory):
    X, y, ids = problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        warnings.simplefilter("ignore", UserWarning)  # pauses dropped, few samples
        # numpy's floating-point warnings on degenerate data (an inf or 0/0 in a
        # rollout or a filter on such problems) are not what this test checks:
        # pyproject.toml makes them errors everywhere else
        warnings.simplefilter("ignore", RuntimeWarning)
        _check_fit_and_use(name, X, y, ids, tmp_path_factory)


def _check_fit_and_use(name, X, y, ids, tmp_path_factory):
    model = CONFIGURATIONS[name]()
    sequence = isinstance(model, HMMLPVSequencer)
    try:
        model.fit(X, y, sequence_ids=ids) if not isinstance(model, SEDSRegressor) \
            else model.fit(X, y)
    except (ValueError, TypeError) as exc:
        assert _raised_by_validation(exc), f"{type(exc).__name__} from numpy: {exc}"
        return
    kwargs = {"sequence_ids": ids} if sequence else {}
    velocity = model.predict(X, **kwargs)
    assert np.all(np.isfinite(velocity))
    assert np.isfinite(model.score(X, y, **kwargs))
    assert _certified_margin(model) >= model.eps * (1 - 1e-9)
    dt = 0.5 * min(model.max_stable_step(), model.time_scale_)
    rollout = model.simulate(X[:1, :model.n_state_], dt=dt, n_steps=20)
    path = rollout[0] if isinstance(rollout, tuple) else rollout
    assert np.all(np.isfinite(path))
    target = tmp_path_factory.mktemp("policy") / "model.json"
    save_json(model, target)
    np.testing.assert_allclose(load_json(target).predict(X, **kwargs), velocity,
                               rtol=1e-12, atol=1e-300)
