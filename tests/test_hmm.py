"""Tests of HMMLPVSequencer (paper section 3) on chained LASA sequences."""

import pickle

import numpy as np
import pytest
import sklearn
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer

from lpv_estimators import HMMLPVSequencer
from lpv_estimators.datasets import make_lasa_sequence

SEGMENT = 60.0  # mm between consecutive attractors (make_lasa_sequence default)

CASES = {
    "ltr3": (["Line", "Worm", "GShape"], False),
    "ltr4": (["Worm", "GShape", "Line", "DoubleBendedLine"], False),
    "periodic3": (["GShape", "Line", "Sine"], True),
}


@pytest.fixture(scope="module", params=list(CASES))
def fitted(request):
    shapes, periodic = CASES[request.param]
    seq = make_lasa_sequence(shapes, periodic=periodic, subsample=10, random_state=0)
    model = HMMLPVSequencer(
        n_subtasks=len(shapes), n_components=5,
        topology="periodic" if periodic else "left-to-right", random_state=0,
    ).fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    return model, seq


def _demo_starts(seq):
    ids = seq.sequence_ids
    return np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])


def _accuracy(labels, truth, periodic, S):
    if not periodic:
        return np.mean(labels == truth)
    # a periodic model is identified up to a cyclic relabelling
    return max(np.mean((labels + k) % S == truth) for k in range(S))


def test_subtask_recovery(fitted):
    model, seq = fitted
    S = model.n_subtasks
    labels = model.predict_subtasks(seq.data, seq.sequence_ids)
    assert labels.shape == seq.subtasks.shape
    assert _accuracy(labels, seq.subtasks, seq.periodic, S) >= 0.9
    with_y = model.predict_subtasks(seq.data, seq.sequence_ids, y=seq.target)
    assert _accuracy(with_y, seq.subtasks, seq.periodic, S) >= 0.9


def test_attractors_close(fitted):
    model, seq = fitted
    err = np.linalg.norm(model.attractors_ - seq.attractors, axis=1)
    # the attractor bias of LPV-EM on LASA (see DESIGN.md) scales with the
    # per-segment magnification; 25% of the distance between attractors
    assert np.all(err < 0.25 * SEGMENT), err
    np.testing.assert_array_equal(model.termination_means_, model.attractors_)


def test_every_dynamics_matrix_certified(fitted):
    model, _ = fitted
    S, C, n, _ = model.A_.shape
    sym = model.A_ + np.swapaxes(model.A_, -1, -2)
    # dimensionless margin: per the fit's time scale
    assert np.all(np.linalg.eigvalsh(sym)[..., 0] * model.time_scale_ >= model.eps)
    assert model.stability_margin_ >= model.eps
    assert model.termination_covariances_.shape == (S, n, n)
    assert np.all(np.linalg.eigvalsh(model.termination_covariances_) > 0)


def _check_rollout(model, seq, traj, subtasks):
    S = model.n_subtasks
    if not seq.periodic:
        assert np.all(subtasks[:, -1] == S - 1)
        final = np.linalg.norm(traj[:, -1] - model.attractors_[-1], axis=1)
        assert np.all(final < 1e-2), final
        # left-to-right: subtasks never decrease
        assert np.all(np.diff(subtasks, axis=1) >= 0)
    else:
        for s in subtasks:
            changes = s[1:][s[1:] != s[:-1]]
            prev = np.r_[s[0], changes[:-1]]
            assert len(changes) >= 2 * S  # at least two full cycles
            assert np.all(changes == (prev + 1) % S)


@pytest.mark.parametrize("perturb", [False, True])
def test_rollouts_from_every_demo_start(fitted, perturb):
    model, seq = fitted
    x0 = seq.data[_demo_starts(seq)]
    n_steps = 5000 if seq.periodic else 3000
    perturbation = None
    if perturb:
        rng = np.random.default_rng(0)
        kicks = np.zeros((len(x0), n_steps, 2))
        kicks[:, ::100] = rng.normal(scale=5.0, size=kicks[:, ::100].shape)
        kicks[:, -1500:] = 0.0  # let the last one settle (15 s)
        perturbation = kicks
    traj, subtasks, corrected = model.simulate(x0, dt=0.01, n_steps=n_steps,
                                               perturbation=perturbation)
    assert traj.shape == (len(x0), n_steps + 1, 2)
    assert subtasks.shape == (len(x0), n_steps + 1)
    assert corrected.shape == (len(x0), n_steps) and corrected.dtype == bool
    assert np.all(np.isfinite(traj))
    _check_rollout(model, seq, traj, subtasks)


def test_inference_outputs(fitted):
    model, seq = fitted
    X, y, ids = seq.data, seq.target, seq.sequence_ids
    proba = model.predict_proba(X, ids)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    v = model.predict(X, ids)
    assert v.shape == y.shape and np.all(np.isfinite(v))
    score = model.score(X, y, ids)
    assert np.isfinite(score)
    # the training mean log-likelihood equals lower_bound_ at convergence
    assert abs(score - model.lower_bound_) < 1e-6 + 10 * model.tol
    assert model.bic(X, y, ids) > model.aic(X, y, ids) or len(X) < 8
    assert model.startprob_.shape == (model.n_subtasks,)
    np.testing.assert_allclose(model.transmat_.sum(axis=1), 1.0)


@pytest.fixture(scope="module")
def small():
    seq = make_lasa_sequence(["Line", "Worm"], subsample=25, random_state=0)
    return seq


def test_bad_input(small):
    X, y, ids = small.data, small.target, small.sequence_ids
    est = HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=20)  # converges in 8
    with pytest.raises(ValueError, match="sequence_ids"):
        est.fit(X, y, sequence_ids=ids[:-1])
    mixed = ids.copy()
    mixed[:3] = ids[-1]
    with pytest.raises(ValueError, match="contiguous"):
        est.fit(X, y, sequence_ids=mixed)
    Xn = X.copy()
    Xn[5, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        est.fit(Xn, y, sequence_ids=ids)
    yn = y.copy()
    yn[3, 1] = np.inf
    with pytest.raises(ValueError):
        est.fit(X, yn, sequence_ids=ids)
    est.fit(X, y, sequence_ids=ids)
    with pytest.raises(ValueError, match="sequence_ids"):
        est.predict(X, ids[:-2])
    with pytest.raises(ValueError, match="perturbation"):
        est.simulate(X[:2], dt=0.01, n_steps=5, perturbation=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="sample_weight"):
        est.score(X, y, ids, sample_weight=np.ones(len(X)))


def test_string_ids_pickle_and_determinism(small):
    X, y = small.data, small.target
    labels = np.array([f"demo-{k}" for k in small.sequence_ids])
    a = HMMLPVSequencer(n_subtasks=2, n_components=3, random_state=3).fit(X, y, labels)
    b = HMMLPVSequencer(n_subtasks=2, n_components=3, random_state=3).fit(X, y, labels)
    np.testing.assert_array_equal(a.attractors_, b.attractors_)
    np.testing.assert_array_equal(a.A_, b.A_)
    c = pickle.loads(pickle.dumps(a))
    np.testing.assert_array_equal(c.predict(X, labels), a.predict(X, labels))
    np.testing.assert_array_equal(c.predict_subtasks(X, labels),
                                  a.predict_subtasks(X, labels))
    assert c.score(X, y, labels) == a.score(X, y, labels)


def test_n_init_keeps_best(small):
    X, y, ids = small.data, small.target, small.sequence_ids
    one = HMMLPVSequencer(n_subtasks=2, n_components=3, random_state=0).fit(X, y, ids)
    three = HMMLPVSequencer(n_subtasks=2, n_components=3, n_init=3,
                            random_state=0).fit(X, y, ids)
    assert three.lower_bound_ >= one.lower_bound_ - 1e-9


@pytest.fixture
def routing():
    with sklearn.config_context(enable_metadata_routing=True):
        yield


def test_grid_search_with_group_kfold(small, routing):
    X, y, ids = small.data, small.target, small.sequence_ids
    est = HMMLPVSequencer(max_iter=100, random_state=0)  # every fold converges (<= 53)
    est.set_fit_request(sequence_ids="groups").set_score_request(sequence_ids="groups")
    grid = GridSearchCV(est, {"n_subtasks": [1, 2], "n_components": [2, 3]},
                        cv=GroupKFold(n_splits=3))
    grid.fit(X, y, groups=ids)
    assert np.all(np.isfinite(grid.cv_results_["mean_test_score"]))
    assert grid.best_params_["n_subtasks"] == 2


def test_grid_search_through_pipeline(small, routing):
    X, y, ids = small.data, small.target, small.sequence_ids
    est = HMMLPVSequencer(max_iter=100, random_state=0)  # every fold converges (<= 53)
    est.set_fit_request(sequence_ids="groups").set_score_request(sequence_ids="groups")
    pipe = make_pipeline(FunctionTransformer(), est)
    grid = GridSearchCV(pipe, {"hmmlpvsequencer__n_subtasks": [1, 2]},
                        cv=GroupKFold(n_splits=3))
    grid.fit(X, y, groups=ids)
    assert np.all(np.isfinite(grid.cv_results_["mean_test_score"]))
    assert grid.best_params_["hmmlpvsequencer__n_subtasks"] == 2


def test_routing_is_restored():
    assert not sklearn.get_config()["enable_metadata_routing"]


@pytest.mark.parametrize("case", ["only-stay", "only-end-at-attractor", "mixed"])
def test_termination_m_step_is_robust(case):
    from lpv_estimators.hmm.termination import fit_termination_precision

    rng = np.random.default_rng(0)
    diff = rng.normal(size=(200, 2))
    w_end = np.zeros(200) if case == "only-stay" else rng.uniform(size=200)
    if case == "only-end-at-attractor":
        diff[:] = 1e-12  # every termination exactly at the attractor: P would blow up
    w_stay = np.zeros(200) if case == "only-end-at-attractor" else rng.uniform(size=200)
    P = fit_termination_precision(diff, w_end, w_stay, np.eye(2), np.eye(2), 1e-8)
    assert np.all(np.isfinite(P))
    assert np.linalg.eigvalsh(P).min() > 0


def test_handover_initialization_finds_single_sample_stops():
    """A stop between a slow approach and a finite-difference spike is one sample at
    rest; the hand-over initialization must cut there, on every demonstration."""
    from lpv_estimators.hmm.initial_segmentation import handover_labels

    T, S = 600, 3
    rng = np.random.default_rng(0)
    corners = np.array([[0.0, 0.0], [60.0, 0.0], [30.0, 50.0]])
    truth = np.repeat(np.arange(6) % S, 100)
    states, velocities = [], []
    for _ in range(3):  # three demonstrations through the same corners
        speed = 1.0 + 0.1 * rng.random(T)
        for c in range(100, T, 100):
            speed[c - 4:c] = [0.7, 0.5, 0.3, 0.3]  # slow approach
            speed[c - 1] = 0.0                       # at rest, the last sample of a subtask
            speed[c] = 1.4                           # finite-difference spike
        start, goal = corners[(truth - 1) % S], corners[truth]
        direction = (goal - start) / np.linalg.norm(goal - start, axis=1)[:, None]
        v = speed[:, None] * direction
        step = np.r_[0, np.arange(1, T) % 100] / 99.0
        states.append(start + step[:, None] * (goal - start))
        velocities.append(v)
    starts = np.array([0, T, 2 * T, 3 * T])
    labels = handover_labels(np.vstack(states), np.vstack(velocities), starts, S,
                             "periodic", np.random.RandomState(0), 0).labels
    k = max(range(S), key=lambda k: np.mean((labels + k) % S == np.tile(truth, 3)))
    assert np.mean((labels + k) % S == np.tile(truth, 3)) > 0.97


def test_periodic_chain_segments_with_defaults():
    seq = make_lasa_sequence(["GShape", "Line", "Sine"], periodic=True, subsample=10,
                             random_state=0)
    model = HMMLPVSequencer(n_subtasks=3, topology="periodic", random_state=0)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)  # converges (16 iterations)
    labels = model.predict_subtasks(seq.data, seq.sequence_ids)
    acc = max(np.mean((labels + k) % 3 == seq.subtasks) for k in range(3))
    assert acc > 0.95  # measured 0.976 (0.84 before the stop-based initialization)


def test_attractor_prior_is_centred_on_the_ends():
    from lpv_estimators.hmm.initial_segmentation import attractor_prior
    rng = np.random.default_rng(0)
    state = rng.normal(size=(40, 2))
    at_end = np.zeros(40, dtype=bool)
    at_end[[9, 19, 29, 39]] = True
    H, g = attractor_prior(state, at_end, resolution=0.1)
    # minimum of x^T H x / 2 + g^T x: the mean of the ends
    np.testing.assert_allclose(np.linalg.solve(H, -g), state[at_end].mean(axis=0))
    # finer resolution, more ends: a tighter prior
    H_fine, _ = attractor_prior(state, at_end, resolution=0.01)
    assert np.all(np.linalg.eigvalsh(H_fine - H) > 0)
    at_end[[4, 14]] = True
    H_more, _ = attractor_prior(state, at_end, resolution=0.1)
    assert np.trace(H_more) > np.trace(H)


def test_termination_precision_respects_the_resolution_cap():
    from lpv_estimators.hmm.termination import fit_termination_precision
    rng = np.random.default_rng(1)
    # ends exactly at the attractor, stays along an approach: the likelihood alone
    # sharpens the termination along the approach without bound
    approach = np.column_stack([np.linspace(0.01, 1.0, 50), np.zeros(50)])
    diff = np.vstack([np.zeros((5, 2)), approach + rng.normal(scale=1e-3, size=(50, 2))])
    w_end = np.r_[np.ones(5), np.zeros(50)]
    prior = 0.01 * np.eye(2)
    free = fit_termination_precision(diff, w_end, 1 - w_end, np.eye(2), prior, 1.0)
    capped = fit_termination_precision(diff, w_end, 1 - w_end, np.eye(2), prior, 1.0,
                                       max_eig=50.0)
    assert np.linalg.eigvalsh(free).max() > 50.0
    assert np.linalg.eigvalsh(capped).max() <= 50.0 * (1 + 1e-9)
    assert np.linalg.eigvalsh(capped).max() > 1.0  # still moved from the start
