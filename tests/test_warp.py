"""The learned warp: a diffeomorphism, an exact certificate, export, units, sklearn."""

import json
import pickle
import warnings

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from sklearn.model_selection import GridSearchCV, GroupKFold

from lpv_estimators import StableLPVRegressor
from lpv_estimators._core.units import Standardizer
from lpv_estimators.lpv.em import LPVParams
from lpv_estimators.lpv import warp_select
from lpv_estimators.lpv.warp_select import (
    AUTO_JOINT_ROUNDS, AUTO_MAX_VELOCITY_RATIO, AUTO_REFINE_ROUNDS,
    AUTO_REFINE_STEPS, AUTO_WARP_STEPS,
)
from lpv_estimators.lpv.runs import LPVEMRuns
from lpv_estimators.lpv.warp_fit import (
    _arc_matched, arrival_fractions, monotone_targets, refine_warp, rollout_errors,
    rollout_velocity, sequence_bounds, straightened_targets,
)
from lpv_estimators.policy.fitted import MixturePolicy
from lpv_estimators.policy.warp import STEP_BOUND, TranslationWarp
from lpv_estimators.datasets import load_lasa
from lpv_estimators.export import from_dict, policy_velocity, to_dict

#: the smaller warps' size the tests of that search measure (``AUTO_FALLBACK_STEPS``)
SMALLER_STEPS = 12


def random_warp(rng, n, n_steps, fraction=0.9):
    """Steps at random, each using ``fraction`` of its invertibility bound."""
    centers = rng.normal(size=(n_steps, n))
    widths = rng.uniform(0.3, 4.0, n_steps)
    directions = rng.normal(size=(n_steps, n))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return TranslationWarp(centers, widths, directions * (fraction * STEP_BOUND / widths)[:, None])


def fit_quiet(model, X, y, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return model.fit(X, y, **kw)


@pytest.fixture(scope="module")
def leaf():
    return load_lasa("Leaf_1", subsample=4)


@pytest.fixture(scope="module")
def warped(leaf):
    model = StableLPVRegressor(n_components=5, warp=40, random_state=0)
    return fit_quiet(model, leaf.data, leaf.target, sequence_ids=leaf.sequence_ids)


# ------------------------------------------------------------------ the diffeomorphism

@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 5), n_steps=st.integers(1, 30),
       fraction=st.floats(0.05, 0.999))
# steps near their bound, overlapping in 1-D: the warp squeezes a stretch of states into
# 1e-6 of its length, where no inverse can recover them to 1e-10
@example(seed=40325, n=1, n_steps=24, fraction=0.99609375)
def test_warp_is_a_diffeomorphism(seed, n, n_steps, fraction):
    rng = np.random.default_rng(seed)
    warp = random_warp(rng, n, n_steps, fraction)
    assert warp.slack().min() > 0
    # with the bumps' centres, where a step's inverse has its root at the bracket's end
    x = np.vstack([rng.normal(size=(40, n)) * 2, rng.normal(size=(5, n)) * 1e3,
                   warp.centers])
    z = warp.transform(x)
    back = warp.inverse(z)
    scale = max(1, np.abs(x).max())
    # the inverse solves Phi(x) = z; it recovers x itself wherever the warp does not
    # squeeze states by more than 100x (an error in z grows by 1 / sigma_min in x)
    assert np.allclose(warp.transform(back), z, rtol=0, atol=1e-10 * scale)
    _, J_all = warp.transform_jacobian(x)
    kept = np.linalg.svd(J_all, compute_uv=False)[:, -1] > 1e-2
    assert np.allclose(back[kept], x[kept], rtol=0, atol=1e-10 * scale)
    assert np.all(np.linalg.norm(z - x, axis=1) <= warp.max_displacement() + 1e-12)
    # the Jacobian against central differences, and never singular
    J = J_all[:10]
    h = 1e-6
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        fd = (warp.transform(x[:10] + e) - warp.transform(x[:10] - e)) / (2 * h)
        assert np.allclose(J[:, :, k], fd, atol=1e-6)
    assert np.all(np.abs(np.linalg.det(J)) > 0)


@pytest.mark.parametrize("n", [2, 3])  # pull_back_one: the planar path and the general one
def test_passes_agree_with_the_jacobian(n):
    rng = np.random.default_rng(1)
    warp = random_warp(rng, n, 20)
    x, u = rng.normal(size=(50, n)), rng.normal(size=(50, n))
    x[-1] = 30.0  # far from every bump: pull_back_one skips all steps there
    z, J = warp.transform_jacobian(x)
    z2, Ju = warp.push_forward(x, u)
    assert np.allclose(z2, z) and np.allclose(Ju, np.einsum("ijk,ik->ij", J, u))
    w = rng.normal(size=(50, n))
    z3, v = warp.pull_back(x, lambda zz: w)
    assert np.allclose(z3, z) and np.allclose(np.einsum("ijk,ik->ij", J, v), w)
    for i in [0, 1, 2, 3, 4, 49]:
        z1, v1 = warp.pull_back_one(x[i], lambda zz: w[i])
        assert np.allclose(z1, z[i], atol=1e-14) and np.allclose(v1, v[i], atol=1e-13)


def test_planar_pull_back_across_chunks():
    # n = 2 carries the Jacobian forward in chunks of rows; the result is J^{-1} w
    rng = np.random.default_rng(3)
    warp = random_warp(rng, 2, 30)
    x = rng.normal(size=(20_000, 2)) * 1.5
    w = rng.normal(size=x.shape)
    z, v = warp.pull_back(x, lambda zz: w)
    z_ref, J = warp.transform_jacobian(x)
    assert np.allclose(z, z_ref, rtol=0, atol=1e-13)
    assert np.allclose(np.einsum("ijk,ik->ij", J, v), w, rtol=0, atol=1e-10)


def test_units_change_keeps_the_warp():
    rng = np.random.default_rng(2)
    warp = random_warp(rng, 2, 10)
    offset, scale = np.array([3.0, -1.0]), 250.0
    moved = warp.in_units(offset, scale)
    x = rng.normal(size=(20, 2))
    assert np.allclose(moved.transform(offset + scale * x), offset + scale * warp.transform(x))
    assert np.allclose(moved.slack(), warp.slack())


def test_monotone_targets_approach_the_goal():
    t = np.linspace(0, 2 * np.pi, 200)
    loop = np.column_stack([np.cos(t) * (1 + t), np.sin(t) * (1 + t)])[::-1]  # spirals in
    out = np.vstack([loop[:50][::-1] * 0.5, loop])  # first moves away, then in
    goal = out[-1]
    targets = monotone_targets(out, [(0, len(out))], goal)
    r = np.linalg.norm(targets - goal, axis=1)
    assert np.all(np.diff(r) < 0)  # strictly decreasing towards the goal
    approaching = np.linalg.norm(out - goal, axis=1)
    assert np.all(r >= approaching - 1e-12)  # only moved outwards
    # rays kept: the direction from the goal does not change
    cos = np.sum((targets - goal) * (out - goal), axis=1)
    assert np.all(cos[:-1] > 0)


def test_straightened_targets_move_towards_the_segment_to_the_goal():
    s = np.linspace(0.0, 1.0, 301)
    zigzag = np.column_stack([s, 0.3 * np.sin(6 * np.pi * s)])  # ends at the goal (1, 0)
    goal = zigzag[-1]
    bounds = [(0, 301)]
    full = straightened_targets(zigzag, bounds, goal, 1.0)
    # fraction 1: the segment from the start to the goal, at the arc length's fractions
    covered = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(zigzag, axis=0), axis=1))]
    covered /= covered[-1]
    np.testing.assert_allclose(full, zigzag[0] + covered[:, None] * (goal - zigzag[0]),
                               atol=1e-12)
    half = straightened_targets(zigzag, bounds, goal, 0.5)
    np.testing.assert_allclose(half, 0.5 * (zigzag + full), atol=1e-12)
    np.testing.assert_allclose(half[[0, -1]], zigzag[[0, -1]], atol=1e-12)  # ends stay
    assert np.allclose(straightened_targets(zigzag, bounds, goal, 0.0), zigzag)
    # a demonstration straight at the goal (at any pace) is its own target
    line = np.column_stack([1 - s ** 2, 2 * (1 - s ** 2)])
    assert np.allclose(straightened_targets(line, bounds, np.zeros(2), 0.5), line,
                       atol=1e-12)
    # equivariant: rotated, scaled and moved data have the rotated, scaled, moved targets
    rotation = np.array([[0.6, -0.8], [0.8, 0.6]])
    moved = 3.0 * zigzag @ rotation.T + [5.0, -2.0]
    np.testing.assert_allclose(
        straightened_targets(moved, bounds, 3.0 * rotation @ goal + [5.0, -2.0], 0.5),
        3.0 * half @ rotation.T + [5.0, -2.0], atol=1e-10)
    # a recording's noise moves the targets by about as much as the noise
    rng = np.random.default_rng(3)
    noisy = zigzag + 0.003 * rng.normal(size=zigzag.shape)
    assert np.abs(straightened_targets(noisy, bounds, goal, 1.0) - full).max() < 0.015


def test_auto_tries_the_straightened_warp_only_where_a_monotone_one_moves():
    from lpv_estimators.lpv.warp_select import _greedy_candidates
    s = np.linspace(0.0, 1.0, 200)
    zigzag = np.column_stack([s - 1, 0.3 * np.sin(3 * np.pi * s)])  # strokes away from 0
    slopes = [slope for slope, _ in _greedy_candidates(zigzag, [(0, 200)], np.zeros(2), 8)]
    assert slopes[-1] == "straight" and len(slopes) >= 2
    # a spiral into the goal approaches it all the way: no candidate, straight or not
    t = np.linspace(0.0, 4 * np.pi, 400)
    spiral = np.exp(-0.3 * t)[:, None] * np.column_stack([np.cos(t), np.sin(t)])
    assert _greedy_candidates(spiral, [(0, 400)], np.zeros(2), 8) == []


def _recorded_searches(monkeypatch):
    """A list every ``choose_warp`` of the next fits appends ``(n_steps, choice, info)`` to."""
    searches, choose_warp = [], warp_select.choose_warp

    def recorded(fits, slopes, data, runs, goal, n_steps=None, no_warp=None, fold_fits=None):
        out = choose_warp(fits, slopes, data, runs, goal, n_steps, no_warp, fold_fits)
        searches.append((n_steps, out[1], out[2]))
        return out

    monkeypatch.setattr(warp_select, "choose_warp", recorded)
    return searches


def test_the_folds_greedy_warp_is_kept_only_if_it_follows_better_than_no_warp(monkeypatch):
    """Sshape, every 3rd sample from the second, 0.3 mm noise: the joint refit of the
    straightened warp follows the training demonstrations best, the folds prefer its greedy
    start, whose own rollouts err more than no warp's: no warp is kept."""
    searches = _recorded_searches(monkeypatch)
    lasa = load_lasa("Sshape", subsample=1)
    rng = np.random.default_rng(0)
    rows = [np.flatnonzero(lasa.sequence_ids == k)[1::3] for k in np.unique(lasa.sequence_ids)]
    X = np.vstack([lasa.data[r] + 0.3 * rng.standard_normal((len(r), 2)) for r in rows])
    rows = np.concatenate(rows)
    model = fit_quiet(StableLPVRegressor(random_state=0), X, lasa.target[rows],
                      sequence_ids=lasa.sequence_ids[rows])
    _, choice, info = searches[0]
    errors, held_out = info["warp_rollout_errors"], info["warp_heldout_errors"]
    straight = 1 + len(warp_select.AUTO_WARP_SLOPES)  # the greedy straightened candidate
    assert held_out[1] < (1 - warp_select.AUTO_HELDOUT_MARGIN) * min(held_out[0], held_out[2])
    assert errors[straight] > errors[0] and errors.argmin() > straight and choice == 0
    assert model.warp_.n_steps == 0 and model.stability_margin_ >= model.eps


def test_arc_matching_pairs_equal_fractions_of_length():
    # a demonstration with uneven steps along a line, a path twice as long, evenly sampled
    demo = np.column_stack([[0.0, 0.1, 0.5, 1.0], np.zeros(4)])
    path = np.column_stack([np.zeros(5), np.linspace(0.0, 2.0, 5)])
    matched = _arc_matched(demo, path)
    assert np.allclose(matched, np.column_stack([np.zeros(4), [0.0, 0.2, 1.0, 2.0]]))
    # a path that never moves is returned as it is
    assert np.array_equal(_arc_matched(demo, np.zeros((4, 2))), np.zeros((4, 2)))


def test_refinement_keeps_the_attractor_in_place(leaf, warped):
    # the fitted model in dimensionless units, as fit sees it
    scaler = Standardizer(leaf.data, leaf.target, leaf.data, True)
    x, v, _ = scaler.transform(leaf.data, leaf.target, leaf.data)
    latent = warped.policy_.latent
    unused = np.broadcast_to(np.eye(2), latent.A.shape)  # the rollouts do not need them
    params = scaler.from_data_units(LPVParams(
        weights=latent.weights, means=latent.means, covariances=latent.covariances,
        attractor=latent.attractor, A=latent.A, noise_covariances=unused,
        inverse_covariances=unused, lyapunov_matrix=latent.lyapunov_matrix))
    warp = warped.warp_.in_units(-scaler.offset / scaler.scale, 1.0 / scaler.scale)
    goal = warp.inverse(params.attractor[None])[0]
    bounds = sequence_bounds(leaf.sequence_ids, x)
    errors = rollout_errors(params, warp, x, v, bounds)
    refined, moved, refined_errors = refine_warp(params, warp, x, v, bounds, 20, errors)
    assert refined.n_steps > warp.n_steps and np.mean(refined_errors) < np.mean(errors)
    # the latent attractor moves with the new steps, x* = Phi^{-1}(z*) does not
    assert np.linalg.norm(moved.attractor - params.attractor) > 1e-4
    assert np.allclose(refined.inverse(moved.attractor[None])[0], goal, atol=1e-10)
    assert np.array_equal(moved.A, params.A)


@pytest.mark.parametrize("scale", [1.0, 1e3, 1e200])  # 1e200: far from every component
def test_rollout_velocity_is_the_policy_velocity(warped, scale):
    latent = warped.policy_.latent
    unused = np.broadcast_to(np.eye(2), latent.A.shape)
    params = LPVParams(weights=latent.weights, means=latent.means,
                       covariances=latent.covariances, attractor=latent.attractor,
                       A=latent.A, noise_covariances=unused, inverse_covariances=unused)
    z = latent.attractor + scale * np.random.default_rng(3).normal(size=(50, 2))
    policy = MixturePolicy(latent.attractor, latent.A, latent.weights, latent.means,
                           latent.covariances)
    expected = policy.velocity(z, z)
    assert np.allclose(rollout_velocity(params)(z), expected, rtol=1e-10,
                       atol=1e-12 * np.abs(expected).max())


def test_sequence_bounds_without_ids_split_at_jumps():
    a = np.column_stack([np.linspace(0, 1, 50), np.zeros(50)])
    b = a + [10.0, 5.0]
    assert sequence_bounds(None, np.vstack([a, b])) == [(0, 50), (50, 100)]
    assert sequence_bounds(np.r_[np.zeros(50), np.ones(50)], np.vstack([a, b])) == [
        (0, 50), (50, 100)]


# ------------------------------------------------------------------ the fitted model

def test_fitted_warp_is_certified(warped):
    assert warped.stability_margin_ >= warped.eps
    assert 0 < warped.warp_slack_ <= 1
    assert np.all(warped.warp_.slack() > 0)
    assert 0 < warped.warp_.n_steps <= 40
    assert np.allclose(warped.warp_.transform(warped.attractor_[None])[0],
                       warped.latent_attractor_, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([1.0, 10.0, 1e3, 1e6]))
def test_lyapunov_function_decreases_everywhere(warped, seed, scale):
    """``V_dot = 2 (Phi(x) - z*)^T P J_Phi(x) x_dot < 0`` at random states, also far ones."""
    rng = np.random.default_rng(seed)
    x = warped.attractor_ + scale * rng.normal(size=(200, 2))
    z, u = warped.policy_.push_forward(x, warped.predict(x))
    d = z - warped.latent_attractor_
    v_dot = 2 * np.einsum("ij,jk,ik->i", d, warped.lyapunov_matrix_, u)
    V = np.einsum("ij,jk,ik->i", d, warped.lyapunov_matrix_, d)
    # the certified decay: V_dot <= -(eps / time_scale) V, to rounding
    bound = -(warped.eps / warped.time_scale_) * V
    assert np.all(v_dot <= bound + 1e-9 * np.abs(bound) + 1e-300)


def test_rollouts_follow_a_looping_shape(leaf, warped):
    """Leaf_1 moves away from its goal: the warp follows it, no warp cannot."""
    plain = fit_quiet(StableLPVRegressor(n_components=5, warp=None, random_state=0), leaf.data,
                      leaf.target, sequence_ids=leaf.sequence_ids)
    first = leaf.data[leaf.sequence_ids == 0]
    dt = float(np.median(np.diff(leaf.time[leaf.sequence_ids == 0])))
    errors = []
    for model in (plain, warped):
        path = model.simulate(first[0], dt=dt, n_steps=len(first) - 1, method="rk4")[0]
        errors.append(np.mean(np.linalg.norm(path - first, axis=1)))
    assert errors[1] < 0.5 * errors[0]
    assert np.linalg.norm(warped.attractor_ - leaf.attractor) < 2.0  # mm
    far = warped.simulate(warped.attractor_ + [300.0, -300.0], dt=0.05, n_steps=4000)
    assert np.linalg.norm(far[0, -1] - warped.attractor_) < 1.0


def test_auto_follows_a_loop_lifted_to_three_dimensions(leaf):
    """Leaf_1 lifted out of its plane and rotated: the warp's fit and certificate are N-D."""
    offset = leaf.data - leaf.attractor
    radius = np.linalg.norm(offset, axis=1)
    height = 0.3 * radius  # a third coordinate that falls with the distance to the goal
    rate = 0.3 * np.einsum("ij,ij->i", offset, leaf.target) / np.maximum(radius, 1e-12)
    Q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    X, Y = np.c_[leaf.data, height] @ Q.T, np.c_[leaf.target, rate] @ Q.T
    fits = [fit_quiet(StableLPVRegressor(n_components=5, warp=w, random_state=0), X, Y,
                      sequence_ids=leaf.sequence_ids) for w in (None, "auto")]
    plain, warped = fits
    assert warped.warp_.n_state == 3 and warped.warp_.n_steps > 0
    assert warped.stability_margin_ >= warped.eps and warped.warp_slack_ > 0
    dt = float(np.median(np.diff(leaf.time[leaf.sequence_ids == 0])))
    demos = [X[leaf.sequence_ids == k] for k in np.unique(leaf.sequence_ids)]
    errors = [np.mean([np.mean(np.linalg.norm(
        m.simulate(d[0], dt=dt, n_steps=len(d) - 1, method="rk4")[0] - d, axis=1))
        for d in demos]) for m in fits]
    assert errors[1] < 0.6 * errors[0]  # mean distance to the demos, measured: 12.0 -> 5.8 mm
    goal = np.r_[leaf.attractor, 0.0] @ Q.T
    assert np.linalg.norm(warped.attractor_ - goal) < 2.0  # mm
    # V decreases along the 3-D policy, also far from the data
    x = warped.attractor_ + 200.0 * np.random.default_rng(1).normal(size=(300, 3))
    z, u = warped.policy_.push_forward(x, warped.predict(x))
    d = z - warped.latent_attractor_
    assert np.all(np.einsum("ij,jk,ik->i", d, warped.lyapunov_matrix_, u) < 0)


def test_zero_steps_is_the_unwarped_model(leaf):
    kw = dict(n_components=3, random_state=0)
    plain = fit_quiet(StableLPVRegressor(warp=None, **kw), leaf.data, leaf.target)
    zero = fit_quiet(StableLPVRegressor(warp=0, **kw), leaf.data, leaf.target)
    assert zero.warp_.n_steps == 0
    assert np.array_equal(zero.predict(leaf.data), plain.predict(leaf.data))
    assert np.allclose(zero.score_samples(leaf.data, leaf.target),
                       plain.score_samples(leaf.data, leaf.target))


def test_velocity_at_and_predict_agree(leaf, warped):
    X = np.vstack([leaf.data[::7], warped.attractor_ + 1e4])
    at = np.array([warped.velocity_at(x) for x in X])
    assert np.allclose(at, warped.predict(X), rtol=1e-12, atol=1e-12)


def test_units_do_not_change_the_fit(leaf):
    kw = dict(n_components=3, warp=15, random_state=0)
    mm = fit_quiet(StableLPVRegressor(**kw), leaf.data, leaf.target,
                   sequence_ids=leaf.sequence_ids)
    metres = fit_quiet(StableLPVRegressor(**kw), leaf.data / 1000, leaf.target / 1000,
                       sequence_ids=leaf.sequence_ids)
    assert np.allclose(metres.predict(leaf.data / 1000) * 1000, mm.predict(leaf.data),
                       rtol=1e-6, atol=1e-6 * np.abs(leaf.target).max())


def test_determinism_and_pickle(leaf, warped):
    again = fit_quiet(StableLPVRegressor(n_components=5, warp=40, random_state=0),
                      leaf.data, leaf.target, sequence_ids=leaf.sequence_ids)
    assert np.array_equal(again.predict(leaf.data), warped.predict(leaf.data))
    copy = pickle.loads(pickle.dumps(warped))
    assert np.array_equal(copy.predict(leaf.data), warped.predict(leaf.data))


def test_the_search_in_parallel_equals_the_serial_search():
    """n_jobs=2 runs the search's candidates and held-out folds in joblib's workers; with an
    int random_state the model, its candidates' errors and held-out errors are the serial
    search's exactly (CShape, every 8th sample, C=3: the held-out check runs)."""
    lasa = load_lasa("CShape", subsample=8)
    fits = [fit_quiet(StableLPVRegressor(n_components=3, random_state=0, n_jobs=n_jobs),
                      lasa.data, lasa.target, sequence_ids=lasa.sequence_ids)
            for n_jobs in (None, 2)]
    serial, parallel = fits
    assert serial.warp_heldout_errors_ is not None
    for name in ("warp_rollout_errors_", "warp_velocity_errors_", "warp_heldout_errors_"):
        assert np.array_equal(getattr(serial, name), getattr(parallel, name))
    assert np.array_equal(serial.predict(lasa.data), parallel.predict(lasa.data))


# ------------------------------------------------------------------ export (schema v3)

def test_export_round_trip(leaf, warped):
    d = json.loads(json.dumps(to_dict(warped)))
    assert d["schema_version"] == 3 and "warp" in d["policy"]
    copy = from_dict(d)
    assert np.array_equal(copy.predict(leaf.data), warped.predict(leaf.data))
    assert np.allclose(policy_velocity(d, leaf.data), warped.predict(leaf.data),
                       rtol=1e-10, atol=1e-10)


def test_export_rejects_a_broken_warp(warped):
    d = to_dict(warped)
    d["policy"]["warp"]["widths"][0] *= 1e3
    with pytest.raises(ValueError, match="invertibility bound"):
        from_dict(d)
    d = to_dict(warped)
    del d["policy"]["warp"]
    with pytest.raises(ValueError, match="warp"):
        from_dict(d)
    d = to_dict(warped)
    d["policy"]["warp"]["centers"] = d["policy"]["warp"]["centers"][:-1]
    with pytest.raises(ValueError, match="centers"):
        from_dict(d)


def test_version_2_files_read_without_warp(leaf):
    model = fit_quiet(StableLPVRegressor(n_components=2, warp=None, random_state=0), leaf.data,
                      leaf.target)
    d = to_dict(model)
    d["schema_version"] = 2
    del d["hyperparameters"]["warp"]
    assert from_dict(d).warp is None


# ------------------------------------------------------------------ parameters, search

@pytest.mark.parametrize("bad", ["automatic", -1, 1.5])
def test_bad_warp_parameter(leaf, bad):
    with pytest.raises(ValueError, match="warp"):
        StableLPVRegressor(warp=bad).fit(leaf.data, leaf.target)


def test_grid_search_over_the_warp_size(leaf):
    search = GridSearchCV(StableLPVRegressor(n_components=3, random_state=0),
                          {"warp": [None, 10]}, cv=GroupKFold(n_splits=2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        search.fit(leaf.data[::2], leaf.target[::2], groups=leaf.sequence_ids[::2])
    assert search.best_params_["warp"] in (None, 10)
    assert np.all(np.isfinite(search.cv_results_["mean_test_score"]))


def test_plots_of_a_warped_model(leaf, warped):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_activations, plot_lyapunov, plot_streamlines

    fig, axes = plt.subplots(1, 3)
    out = plot_lyapunov(warped, leaf.data, sequence_ids=leaf.sequence_ids, ax=axes[0])
    assert len(out.levels) == 6 and np.all(np.diff(out.levels) > 0)
    plot_streamlines(warped, leaf.data, sequence_ids=leaf.sequence_ids, ax=axes[1])
    act = plot_activations(warped, leaf.data, ax=axes[2])
    # the component means are drawn in x: near the demonstrations, not in z
    centres = act.means.get_offsets()
    nearest = np.min(np.linalg.norm(centres[:, None] - leaf.data[None], axis=2), axis=1)
    assert np.all(nearest < 0.1 * np.ptp(leaf.data, axis=0).max())
    plt.close(fig)


@pytest.mark.parametrize("shape", ["Leaf_1", "Sshape"])
def test_auto_keeps_the_warp_only_where_rollouts_gain(shape):
    lasa = load_lasa(shape, subsample=4)
    model = fit_quiet(StableLPVRegressor(n_components=5, warp="auto", random_state=0),
                      lasa.data, lasa.target, sequence_ids=lasa.sequence_ids)
    # no warp, one warp per target slope and the straightened one, the joint round's two
    # candidates, then two per refinement round
    errors = model.warp_rollout_errors_
    base = 1 + len(warp_select.AUTO_WARP_SLOPES) + 1
    assert errors.shape[0] >= base + 2 * AUTO_JOINT_ROUNDS
    assert (errors.shape[0] - base) % 2 == 0
    assert np.all(np.isfinite(errors))
    # the best rollouts among the candidates whose velocities fit
    velocity = model.warp_velocity_errors_
    assert velocity.shape == errors.shape and np.all(velocity > 0)
    fits = velocity <= AUTO_MAX_VELOCITY_RATIO * velocity[0]
    best = int(np.flatnonzero(fits)[np.argmin(errors[fits])])
    held_out = model.warp_heldout_errors_
    margin = 1.0 - warp_select.AUTO_HELDOUT_MARGIN
    chosen = best > 0 and (held_out is None or held_out[1:].min() < margin * held_out[0])
    assert (model.warp_.n_steps > 0) == chosen
    # the step budget: the base warp (the joint round keeps its steps) and the rounds'
    n_rounds = (errors.shape[0] - base) // 2 - AUTO_JOINT_ROUNDS
    assert model.warp_.n_steps <= AUTO_WARP_STEPS + n_rounds * AUTO_REFINE_STEPS
    assert n_rounds <= AUTO_REFINE_ROUNDS
    # every refinement round kept lowered the error of the best candidate before it
    start = base + 2 * AUTO_JOINT_ROUNDS
    best_per_round = np.r_[errors[:start].min(), errors[start:].reshape(-1, 2).min(axis=1)]
    assert np.all(np.diff(best_per_round) < 0)
    if shape == "Leaf_1":  # loops away from its goal: only a warp follows it
        assert errors[1:].min() < 0.5 * errors[0]
    # either way the model is certified and exports with its warp (empty or not)
    assert model.stability_margin_ >= model.eps and model.warp_slack_ > 0
    d = json.loads(json.dumps(to_dict(model)))
    assert np.array_equal(from_dict(d).predict(lasa.data), model.predict(lasa.data))


def test_auto_keeps_a_warp_only_where_held_out_demonstrations_agree():
    """CShape fitted on demonstrations 1-4: their rollouts prefer a warp, held-out ones do
    not (on demonstrations 5-7 the warp chosen in training was 45% worse), so none is kept."""
    lasa = load_lasa("CShape", subsample=2)
    train = lasa.sequence_ids < 4
    model = fit_quiet(StableLPVRegressor(warp="auto", random_state=0),
                      lasa.data[train], lasa.target[train])
    assert int(np.argmin(model.warp_rollout_errors_)) > 0  # training chose a warp
    held_out = model.warp_heldout_errors_
    assert held_out.shape in [(2,), (3,)] and np.all(np.isfinite(held_out))
    assert held_out[1:].min() >= held_out[0] and model.warp_.n_steps == 0
    assert model.stability_margin_ >= model.eps


def _smaller_warps_search(monkeypatch):
    """The smaller warps' search (``AUTO_FALLBACK_STEPS``) in the configuration it was built
    and measured in: no straightened candidate, no held-out margin (with them the shapes
    below keep a 24-step warp, or none, in the first search)."""
    monkeypatch.setattr(warp_select, "AUTO_FALLBACK_STEPS", SMALLER_STEPS)
    monkeypatch.setattr(warp_select, "AUTO_STRAIGHTENING", 0.0)
    monkeypatch.setattr(warp_select, "AUTO_HELDOUT_MARGIN", 0.0)


def test_auto_searches_smaller_warps_where_held_out_demonstrations_refuse(monkeypatch):
    """NShape (every 4th sample, C=5): held-out folds refuse the warp its demonstrations
    chose; the same search then runs with greedy warps of ``SMALLER_STEPS`` steps,
    checked on the same folds with no warp's error reused, and (refused again) the model
    keeps no warp and reports the first check."""
    _smaller_warps_search(monkeypatch)
    checks, sizes, fitted = [], [], []
    held_out_errors, greedy_warp = warp_select.held_out_errors, warp_select.greedy_warp
    run = LPVEMRuns.run

    def recorded_check(recipes, data, runs, goal, n_steps=None, no_warp=None, fold_fits=None):
        fitted.clear()
        errors = held_out_errors(recipes, data, runs, goal, n_steps, no_warp, fold_fits)
        checks.append((n_steps, no_warp, errors, [w.n_steps for w in fitted]))
        return errors

    def recorded_run(self, z, u, a, warp, *args, **kwargs):
        fitted.append(warp)
        return run(self, z, u, a, warp, *args, **kwargs)

    def recorded_greedy(state, bounds, goal, slope, n_steps=None):
        warp = greedy_warp(state, bounds, goal, slope, n_steps)
        sizes.append((n_steps, warp.n_steps))
        return warp

    monkeypatch.setattr(warp_select, "held_out_errors", recorded_check)
    monkeypatch.setattr(warp_select, "greedy_warp", recorded_greedy)
    monkeypatch.setattr(LPVEMRuns, "run", recorded_run)
    lasa = load_lasa("NShape", subsample=4)
    model = fit_quiet(StableLPVRegressor(n_components=5, random_state=0), lasa.data,
                      lasa.target, sequence_ids=lasa.sequence_ids)
    (size, known, first, runs), (small_size, small_known, second, small_runs) = checks
    assert size is None and known is None and first[1:].min() >= first[0]  # refused
    assert small_size == SMALLER_STEPS and small_known == first[0] == second[0]
    # the folds fitted no warp (the identity) the first time only
    assert runs.count(0) == 3 and small_runs and 0 not in small_runs
    assert second[1:].min() >= second[0]  # refused again
    made = [steps for n_steps, steps in sizes if n_steps == SMALLER_STEPS]
    assert made and max(made) <= SMALLER_STEPS < AUTO_WARP_STEPS
    assert model.warp_.n_steps == 0 and np.array_equal(model.warp_heldout_errors_, first)
    assert model.stability_margin_ >= model.eps


def test_wshape_keeps_a_smaller_warp_where_held_out_refuses_the_larger(monkeypatch):
    """WShape: the 24-step warp is refused held out; the 12-step search keeps a warp, and
    the model's attributes are that search's (its candidates' errors, a warp of its size)."""
    _smaller_warps_search(monkeypatch)
    searches = _recorded_searches(monkeypatch)
    lasa = load_lasa("WShape", subsample=2)
    model = fit_quiet(StableLPVRegressor(random_state=0), lasa.data, lasa.target,
                      sequence_ids=lasa.sequence_ids)
    (size, choice, info), (small_size, small_choice, small_info) = searches
    assert size is None and choice == 0 and info["warp_heldout_errors"] is not None
    assert small_size == SMALLER_STEPS and small_choice > 0
    assert 0 < model.warp_.n_steps <= SMALLER_STEPS + AUTO_REFINE_ROUNDS * \
        AUTO_REFINE_STEPS
    assert np.array_equal(model.warp_rollout_errors_, small_info["warp_rollout_errors"])
    held_out = model.warp_heldout_errors_  # None: kept by its training rollouts alone
    assert held_out is None or held_out[1:].min() < held_out[0]
    assert model.stability_margin_ >= model.eps and model.warp_slack_ > 0


def test_zshape_keeps_a_warp_whose_joint_fit_started_from_nothing(monkeypatch):
    """Zshape: no greedy warp of either size follows better than no warp, so the smaller
    search's joint fit also starts from the blank warp (steps that move nothing) under no
    warp's system; the folds accept what it makes, and the model keeps it (it kept no warp
    before the blank start). Their blank recipe reuses no warp's fold fits of the first
    check, and errs exactly as it does refitted."""
    _smaller_warps_search(monkeypatch)
    starts, checks = [], []
    joint_warp, held_out_errors = warp_select.joint_warp, warp_select.held_out_errors

    def recorded(params, warp, z, u):
        starts.append((warp.n_steps, bool(np.all(warp.displacements == 0.0))))
        return joint_warp(params, warp, z, u)

    def recorded_check(recipes, data, runs, goal, n_steps=None, no_warp=None, fold_fits=None):
        errors = held_out_errors(recipes, data, runs, goal, n_steps, no_warp, fold_fits)
        if ("blank", 0) in recipes:
            assert sorted(fold_fits) == [0, 1, 2]
            refitted = held_out_errors(recipes, data, runs, goal, n_steps, no_warp)
            checks.append((errors, refitted))
        return errors

    monkeypatch.setattr(warp_select, "joint_warp", recorded)
    monkeypatch.setattr(warp_select, "held_out_errors", recorded_check)
    lasa = load_lasa("Zshape", subsample=2)
    model = fit_quiet(StableLPVRegressor(random_state=0), lasa.data, lasa.target)
    assert (SMALLER_STEPS, True) in starts  # the blank start, in the smaller search
    assert (AUTO_WARP_STEPS, True) not in starts  # not in the first
    assert 0 < model.warp_.n_steps <= SMALLER_STEPS + AUTO_REFINE_ROUNDS * \
        AUTO_REFINE_STEPS
    errors, held_out = model.warp_rollout_errors_, model.warp_heldout_errors_
    assert errors.min() < errors[0] and held_out[1:].min() < held_out[0]
    assert model.stability_margin_ >= model.eps and model.warp_slack_ > 0
    [(cached, refitted)] = checks
    assert np.array_equal(cached, refitted)


@pytest.mark.parametrize("durations", [1, 2, 3])
def test_arrival_fractions_of_a_known_decay(durations):
    """x_dot = -k x from three starts: after D demonstration durations T the rollout is
    exp(-k D T) of its start's distance from the attractor (identity warp and none)."""
    k, dt, m = 2.0, 0.01, 101
    params = LPVParams(np.ones(1), np.zeros((1, 2)), np.eye(2)[None], np.zeros(2),
                       k * np.eye(2)[None], None, None)
    t = dt * np.arange(m)
    starts = np.array([[1.0, 0.0], [0.0, -3.0], [2.0, 2.0]])
    state = np.vstack([s * np.exp(-k * t)[:, None] for s in starts])
    bounds = [(i * m, (i + 1) * m) for i in range(3)]
    # the time step is estimated from the samples, |dx| / |x_dot| = (1 - exp(-k dt)) / k
    step = (1.0 - np.exp(-k * dt)) / k
    expected = np.exp(-k * durations * (m - 1) * step)
    for warp in (None, TranslationWarp.identity(2)):
        fractions = arrival_fractions(params, warp, state, -k * state, bounds, durations)
        assert fractions.shape == (3,)
        assert np.allclose(fractions, expected, rtol=1e-6)


def test_a_smaller_warp_whose_rollouts_fall_behind_is_refused(monkeypatch):
    """WShape keeps a 12-step warp where held out refuses the 24-step one; if its rollouts
    were not home after AUTO_ARRIVAL_DURATIONS durations where no warp's are, no warp would
    be kept."""
    _smaller_warps_search(monkeypatch)
    def behind(params, warp, *args):
        return np.full(len(args[2]), 0.5 if warp.n_steps else 0.0)

    monkeypatch.setattr(warp_select, "arrival_fractions", behind)
    lasa = load_lasa("WShape", subsample=2)
    model = fit_quiet(StableLPVRegressor(random_state=0), lasa.data, lasa.target,
                      sequence_ids=lasa.sequence_ids)
    assert model.warp_.n_steps == 0 and model.stability_margin_ >= model.eps


def test_auto_on_one_demonstration_keeps_the_training_choice(leaf):
    one = leaf.sequence_ids == 0
    model = fit_quiet(StableLPVRegressor(n_components=5, warp="auto", random_state=0),
                      leaf.data[one], leaf.target[one], sequence_ids=leaf.sequence_ids[one])
    assert model.warp_heldout_errors_ is None  # no demonstration to hold out
    assert (model.warp_.n_steps > 0) == (int(np.argmin(model.warp_rollout_errors_)) > 0)


def test_auto_with_a_given_attractor_keeps_it(leaf):
    model = fit_quiet(StableLPVRegressor(n_components=5, warp="auto", random_state=0,
                                         attractor=leaf.attractor),
                      leaf.data, leaf.target, sequence_ids=leaf.sequence_ids)
    assert model.warp_rollout_errors_.shape[0] > 3  # refinement rounds ran
    assert np.allclose(model.attractor_, leaf.attractor, atol=1e-9)
    assert model.stability_margin_ >= model.eps


def test_noisy_recordings_do_not_ask_the_warp_to_straighten_their_noise():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 1.0, 400)[:, None]
    approach = np.hstack([1 - t, 0.5 * (1 - t) ** 2])  # straight at the goal (0, 0)
    goal = np.zeros(2)
    # smooth: the samples are their own targets, at full resolution as before
    assert np.allclose(monotone_targets(approach, [(0, 400)], goal), approach, atol=1e-12)
    noisy = approach + 0.005 * rng.normal(size=approach.shape)
    moved = np.linalg.norm(monotone_targets(noisy, [(0, 400)], goal) - noisy, axis=1)
    raw = np.linalg.norm(monotone_targets(noisy, [(0, 400)], goal, n_points=400) - noisy,
                         axis=1)  # every sample a point: the noise counts as path
    assert np.sqrt(np.mean(moved ** 2)) < 0.1 * np.sqrt(np.mean(raw ** 2))
    # a loop still asks to be moved, noisy or not
    s = np.linspace(0, 2 * np.pi, 400)
    loop = np.column_stack([np.sin(s) + s / 6, 1 - np.cos(s)])[::-1] - [np.pi / 3, 0]
    loop += 0.005 * rng.normal(size=loop.shape)
    shift = np.linalg.norm(monotone_targets(loop, [(0, 400)], loop[-1]) - loop, axis=1)
    assert shift.max() > 0.5


def test_auto_keeps_the_best_rollouts_whose_velocities_fit():
    from lpv_estimators.lpv.warp_select import _kept
    errors = [[3.0], [1.0], [2.0], [2.5]]
    # the best rollouts (1) fit the velocities 2x worse than no warp: the next best is kept
    assert _kept(errors, [1.0, 2.0, 1.2, 1.3]) == 2
    # none but no warp within AUTO_MAX_VELOCITY_RATIO: no warp, whatever its rollouts
    assert _kept(errors, [1.0, 2.0, 1.3, 1.3]) == 0
    # no warp is kept whenever its rollouts are the best
    assert _kept([[0.5], [1.0], [2.0], [2.5]], [1.0, 0.5, 0.5, 0.5]) == 0


def test_auto_searches_no_warp_where_it_has_nothing_to_choose_by():
    rng = np.random.default_rng(6)
    # four state dimensions: above AUTO_MAX_STATE_DIM
    x = rng.normal(size=(300, 4))
    auto = fit_quiet(StableLPVRegressor(n_components=2, random_state=0), x, -x)
    plain = fit_quiet(StableLPVRegressor(n_components=2, warp=None, random_state=0), x, -x)
    assert "AUTO_MAX_STATE_DIM" in auto.warp_skipped_ and auto.warp_.n_steps == 0
    np.testing.assert_allclose(auto.predict(x), plain.predict(x), rtol=1e-9, atol=1e-12)
    # external scheduling parameters: no rollouts
    X = np.hstack([x[:, :2], rng.uniform(-1, 1, size=(300, 1))])
    auto = fit_quiet(StableLPVRegressor(n_components=2, scheduling="auto", random_state=0),
                     X, -x[:, :2])
    assert "external scheduling" in auto.warp_skipped_ and auto.warp_.n_steps == 0
    # an int still fits a warp there
    forced = fit_quiet(StableLPVRegressor(n_components=2, scheduling="auto", warp=4,
                                          random_state=0), X, -x[:, :2])
    assert not hasattr(forced, "warp_skipped_") or forced.warp_skipped_ is None


@pytest.mark.parametrize("shape", ["BendedLine", "Angle"])
def test_convergence_warnings_speak_of_the_kept_model(shape, monkeypatch):
    """``"auto"`` fits several LPV-EM runs (candidates, held-out folds) and keeps one: a
    run it does not keep warns of nothing; the kept one warns exactly when the fitted
    model did not converge (``converged_``)."""
    runs = []
    run_em = LPVEMRuns.run

    def counted(self, *args, **kwargs):
        out = run_em(self, *args, **kwargs)
        runs.append(out[0].converged)
        return out

    monkeypatch.setattr(LPVEMRuns, "run", counted)
    lasa = load_lasa(shape, subsample=5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = StableLPVRegressor(max_iter=15, random_state=0).fit(
            lasa.data, lasa.target, sequence_ids=lasa.sequence_ids)
    unconverged = [w for w in caught if "did not converge" in str(w.message)]
    assert len(runs) > 1 and not all(runs)  # some runs of the search stopped at max_iter
    assert len(unconverged) == (0 if model.converged_ else 1)
