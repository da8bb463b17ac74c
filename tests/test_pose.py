"""PoseLPVRegressor, pose_velocities and the rotation chart they stand on."""

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from lpv_estimators import PoseLPVRegressor, pose_velocities
from lpv_estimators.policy import rotations as rot
from lpv_estimators.pose.goal import mean_orientation

from .conftest import lasa_with_a_turning_tool

GOAL_P = np.array([0.4, -0.2, 0.3])
GOAL_R = Rotation.from_rotvec([0.3, -0.5, 0.8])


def _random_quaternions(n, seed):
    return Rotation.random(n, random_state=seed).as_quat()


# ---------------------------------------------------------------------------- rotations

def test_rotation_maps_match_scipy():
    q = _random_quaternions(500, 0)
    b = _random_quaternions(500, 1)
    v = np.random.default_rng(2).normal(size=(500, 3))
    assert np.allclose(rot.rotation_log(q), Rotation.from_quat(q).as_rotvec(), atol=1e-12)
    assert np.allclose(rot.rotation_log(-q), Rotation.from_quat(q).as_rotvec(), atol=1e-12)
    u = Rotation.from_quat(q).as_rotvec()
    assert np.allclose(np.abs(np.sum(rot.rotation_exp(u) * q, axis=1)), 1, atol=1e-12)
    prod = rot.quaternion_multiply(q, b)
    expected = (Rotation.from_quat(q) * Rotation.from_quat(b)).as_quat()
    assert np.allclose(np.abs(np.sum(prod * expected, axis=1)), 1, atol=1e-12)
    assert np.allclose(rot.rotate(q, v), Rotation.from_quat(q).apply(v), atol=1e-12)
    assert np.allclose(rot.quaternion_angle(q, b),
                       (Rotation.from_quat(q).inv() * Rotation.from_quat(b)).magnitude(),
                       atol=1e-10)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-4, 1e-2, 0.7, 2.0, 3.0, np.pi - 1e-6])
def test_left_jacobian_is_the_spatial_velocity_of_exp(angle):
    rng = np.random.default_rng(int(angle * 1000))
    axis = rng.normal(size=3)
    u = angle * axis / np.linalg.norm(axis)
    d, h = rng.normal(size=3), 1e-6
    spatial = (Rotation.from_rotvec(u + h * d) * Rotation.from_rotvec(u - h * d).inv()
               ).as_rotvec() / (2 * h)
    assert np.allclose(rot.left_jacobian(u) @ d, spatial, atol=1e-7)
    assert np.allclose(rot.left_jacobian_inverse(u) @ rot.left_jacobian(u), np.eye(3),
                       atol=1e-12)


def test_single_pose_fast_paths_equal_the_vectorized_maps():
    rng = np.random.default_rng(3)
    goals, q = _random_quaternions(300, 4), _random_quaternions(300, 5)
    q[:50] = rot.quaternion_multiply(goals[:50], rot.rotation_exp(  # near the goal
        1e-6 * rng.normal(size=(50, 3))))
    ref = rot.rotation_log(rot.quaternion_multiply(rot.quaternion_conjugate(goals), q))
    fast = np.array([rot.relative_log_one(g, x) for g, x in zip(goals, q)])
    assert np.allclose(fast, ref, atol=1e-12)
    u, u_dot = fast, rng.normal(size=(300, 3))
    ref = rot.rotate(goals, np.einsum("nij,nj->ni", rot.left_jacobian(u), u_dot))
    fast = np.array([rot.spatial_velocity_one(g, x, w) for g, x, w in zip(goals, u, u_dot)])
    assert np.allclose(fast, ref, atol=1e-12)
    # and back: the chart rates of a world-frame angular velocity
    back = np.array([rot.chart_velocity_one(g, x, w) for g, x, w in zip(goals, u, fast)])
    assert np.allclose(back, u_dot, atol=1e-10)
    ref = np.einsum("nij,nj->ni", rot.left_jacobian_inverse(u),
                    rot.rotate(rot.quaternion_conjugate(goals), fast))
    assert np.allclose(back, ref, atol=1e-12)


def test_mean_orientation_ignores_signs():
    q = Rotation.from_rotvec(0.05 * np.random.default_rng(0).normal(size=(20, 3))
                             + [0.2, 0.1, 0.0]).as_quat()
    signs = np.where(np.arange(20) % 2, -1.0, 1.0)[:, None]
    assert np.allclose(mean_orientation(q * signs), mean_orientation(q), atol=1e-12)
    assert mean_orientation(q)[3] >= 0


# ---------------------------------------------------------------------------- twists

def test_pose_velocities_are_exact_for_a_constant_twist_with_uneven_times():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 2, 60))
    v, omega = np.array([1.0, -2.0, 0.5]), np.array([0.3, -0.8, 0.4])
    q0 = Rotation.from_rotvec([0.1, 0.2, 0.3])
    X = np.hstack([t[:, None] * v, (Rotation.from_rotvec(t[:, None] * omega) * q0).as_quat()])
    X[::3, 3:] *= -1  # the quaternions' signs do not matter
    twist = pose_velocities(X, t)
    assert np.allclose(twist[:, :3], v, atol=1e-9)
    assert np.allclose(twist[:, 3:], omega, atol=1e-9)


def test_pose_velocities_do_not_cross_sequences_and_smooth():
    t = np.arange(40) * 0.05
    a = np.hstack([np.c_[t, 0 * t, 0 * t], Rotation.from_rotvec(np.c_[0 * t, 0 * t, t]).as_quat()])
    b = a.copy()
    b[:, :3] += 100.0  # a jump between the sequences
    X, ids = np.vstack([a, b]), np.repeat([0, 1], 40)
    twist = pose_velocities(X, 0.05, ids)
    assert np.allclose(twist[:, :3], [1, 0, 0], atol=1e-9)
    assert np.allclose(twist[:, 3:], [0, 0, 1], atol=1e-9)
    noisy = X.copy()
    noisy[:, :3] += 1e-3 * np.random.default_rng(1).normal(size=(80, 3))
    raw = pose_velocities(noisy, 0.05, ids)
    smooth = pose_velocities(noisy, 0.05, ids, window=11)
    assert np.std(smooth[:, 0] - 1) < 0.5 * np.std(raw[:, 0] - 1)


@pytest.mark.parametrize("args, match", [
    ((np.zeros((5, 6)), 0.1), "7 columns"),
    ((np.c_[np.zeros((5, 3)), np.tile([0, 0, 0, 2.0], (5, 1))], 0.1), "unit quaternions"),
    ((np.c_[np.zeros((5, 3)), np.tile([0, 0, 0, 1.0], (5, 1))], -0.1), "positive"),
    ((np.c_[np.zeros((5, 3)), np.tile([0, 0, 0, 1.0], (5, 1))], np.ones(5)), "increase"),
    ((np.c_[np.zeros((5, 3)), np.tile([0, 0, 0, 1.0], (5, 1))], np.ones(4)), "one time"),
])
def test_pose_velocities_refuse_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        pose_velocities(*args)


# ---------------------------------------------------------------------------- fits

def _integrate_pose_system(starts, rng, n_samples=150, rate=1.0):
    """Demonstrations of a known stable pose system, sampled at random times by solve_ivp.

    ``p_dot = -K (p - p*)`` with a non-normal K; the orientation decays along
    ``u_dot = -B u`` with a rotating B (the package's chart, written here from
    scipy's rotation vectors).
    """
    K = np.array([[1.2, 0.8, 0.0], [-0.6, 1.0, 0.3], [0.0, -0.2, 0.9]]) * rate
    B = np.array([[1.0, -0.7, 0.0], [0.7, 1.0, 0.0], [0.0, 0.0, 0.8]]) * rate
    demos = []
    for p0, u0 in starts:
        t = np.sort(np.r_[0.0, rng.uniform(0, 5 / rate, n_samples - 1)])
        sol = solve_ivp(lambda _, s: np.r_[-K @ (s[:3] - GOAL_P), -B @ s[3:]], (0, t[-1]),
                        np.r_[p0, u0], t_eval=t, rtol=1e-10, atol=1e-12)
        q = (GOAL_R * Rotation.from_rotvec(sol.y[3:].T)).as_quat()
        demos.append((np.hstack([sol.y[:3].T, q]), t))
    return demos


def _stack(demos):
    X = np.vstack([d for d, _ in demos])
    ids = np.repeat(np.arange(len(demos)), [len(d) for d, _ in demos])
    y = np.vstack([pose_velocities(d, t) for d, t in demos])
    return X, y, ids


@pytest.fixture(scope="module")
def known_system():
    rng = np.random.default_rng(7)
    starts = [(GOAL_P + rng.uniform(-1, 1, 3), rng.uniform(-1.5, 1.5, 3)) for _ in range(6)]
    X, y, ids = _stack(_integrate_pose_system(starts, rng))
    model = PoseLPVRegressor(n_components=3, random_state=0).fit(X, y, ids)
    return model, X, y, ids


def test_recovers_a_known_pose_system(known_system):
    model, X, y, _ = known_system
    goal_angle = rot.quaternion_angle(model.attractor_[3:], GOAL_R.as_quat())
    assert np.linalg.norm(model.attractor_[:3] - GOAL_P) < 5e-3
    assert np.degrees(goal_angle) < 0.2
    assert model.score(X, y) > 0.97
    assert model.stability_margin_ >= model.eps
    assert model.certified_angle_ == pytest.approx(np.pi)


def test_certificate_holds_on_random_poses_up_to_the_chart_edge(known_system):
    model = known_system[0]
    rng = np.random.default_rng(11)
    n = 400
    positions = GOAL_P + rng.normal(scale=3.0, size=(n, 3))
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.r_[rng.uniform(0, np.pi, n - 100), np.pi - np.geomspace(1e-2, 1e-6, 100)]
    goal = Rotation.from_quat(model.attractor_[3:])
    q = (goal * Rotation.from_rotvec(angles[:, None] * axes)).as_quat()
    X = np.hstack([positions, q])
    twist = model.predict(X)
    # V from its definition, independently of the package's chart: scipy's rotation vectors
    P, p_star = model.position_model_.lyapunov_matrix_, model.attractor_[:3]

    def V(p, quat):
        u = (goal.inv() * Rotation.from_quat(quat)).as_rotvec()
        d = p - p_star
        return np.einsum("ni,ij,nj->n", d, P, d) + np.sum(u * u, axis=1)

    h = 1e-7
    ahead = V(positions + h * twist[:, :3],
              (Rotation.from_rotvec(h * twist[:, 3:]) * Rotation.from_quat(q)).as_quat())
    assert np.all(ahead < V(positions, q))
    assert np.allclose(model.lyapunov_value(X), V(positions, q), rtol=1e-9)
    for B in model.orientation_model_.A_:  # Q = I: B + B^T >= eps / time_scale
        margin = np.linalg.eigvalsh(B + B.T)[0] * model.orientation_model_.time_scale_
        assert margin >= model.eps * (1 - 1e-9)


def test_a_policy_on_rotations_not_quaternions(known_system):
    model, X, _, _ = known_system
    flipped = X.copy()
    flipped[:, 3:] *= -1
    assert np.allclose(model.predict(flipped), model.predict(X), atol=1e-12)
    one = np.array([model.velocity_at(x) for x in X[::25]])
    assert np.allclose(one, model.predict(X[::25]), atol=1e-10)


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_rollouts_reach_the_goal_pose_from_far_starts(known_system, method):
    model = known_system[0]
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(5, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    goal = Rotation.from_quat(model.attractor_[3:])
    q0 = (goal * Rotation.from_rotvec(np.radians(170) * axes)).as_quat()
    x0 = np.hstack([model.attractor_[:3] + rng.normal(scale=2.0, size=(5, 3)), q0])
    dt = {"euler": 0.01, "rk4": 0.05}[method]  # 25 time units either way
    n_steps = int(round(25 / dt))
    paths = model.simulate(x0, dt=dt, n_steps=n_steps, method=method)
    assert paths.shape == (5, n_steps + 1, 7)
    assert np.allclose(np.linalg.norm(paths[..., 3:], axis=2), 1, atol=1e-12)
    assert np.all(np.linalg.norm(paths[:, -1, :3] - model.attractor_[:3], axis=1) < 1e-3)
    assert np.all(np.degrees(rot.quaternion_angle(paths[:, -1, 3:], model.attractor_[3:]))
                  < 0.05)
    V = np.array([model.lyapunov_value(p) for p in paths])
    assert np.all(np.diff(V, axis=1) <= 1e-12)


def test_rk4_is_fourth_order_on_the_group(known_system):
    model, X = known_system[0], known_system[1]
    x0 = X[:3]
    fine = model.simulate(x0, dt=0.001, n_steps=400, method="rk4")[:, -1]
    errors = []
    for dt, n in ((0.04, 10), (0.02, 20)):
        end = model.simulate(x0, dt=dt, n_steps=n, method="rk4")[:, -1]
        errors.append(np.max(rot.quaternion_angle(end[:, 3:], fine[:, 3:]))
                      + np.max(np.abs(end[:, :3] - fine[:, :3])))
    assert errors[0] / errors[1] > 10  # ~16 for fourth order


def test_fixed_goal_pose_and_units_of_position(known_system):
    _, X, y, ids = known_system
    goal = np.r_[GOAL_P, GOAL_R.as_quat()]
    model = PoseLPVRegressor(n_components=3, attractor=goal, random_state=0).fit(X, y, ids)
    assert np.allclose(model.attractor_[:3], GOAL_P)
    assert rot.quaternion_angle(model.attractor_[3:], GOAL_R.as_quat()) < 1e-12
    # a loaded model's parts are the fitted ones' estimators: the goal's position fixed
    from lpv_estimators.export import from_dict, to_dict

    loaded = from_dict(to_dict(model))
    for part in ("position_model_", "orientation_model_"):
        fitted, back = (getattr(m, part).get_params() for m in (model, loaded))
        assert fitted.keys() == back.keys()
        for key, value in fitted.items():
            assert np.array_equal(back[key], value) if isinstance(value, np.ndarray) \
                else back[key] == value, (part, key)
    assert np.array_equal(loaded.position_model_.get_params()["attractor"], GOAL_P)
    scaled_X, scaled_y = X.copy(), y.copy()
    scaled_X[:, :3] *= 1000.0  # metres -> millimetres
    scaled_y[:, :3] *= 1000.0
    goal_mm = np.r_[1000 * GOAL_P, GOAL_R.as_quat()]
    in_mm = PoseLPVRegressor(n_components=3, attractor=goal_mm, random_state=0).fit(
        scaled_X, scaled_y, ids)
    a, b = model.predict(X), in_mm.predict(scaled_X)
    assert np.allclose(b[:, :3], 1000 * a[:, :3], rtol=1e-5, atol=1e-6)
    assert np.allclose(b[:, 3:], a[:, 3:], rtol=1e-5, atol=1e-8)


def test_without_sequence_ids_the_goal_is_still_the_demos_end(known_system):
    _, X, y, _ = known_system
    model = PoseLPVRegressor(n_components=3, random_state=0).fit(X, y)
    assert np.degrees(rot.quaternion_angle(model.attractor_[3:], GOAL_R.as_quat())) < 1.0


def _one_part_first(first, seed, keep=1.0, duration=6.0, n_samples=150):
    """Demonstrations in which one part moves first and the other waits for it.

    ``first="position"``: the tool is carried, then turned (``u_dot`` gated
    by the distance to the goal position, as a pour); ``"orientation"``: it is
    turned, then carried. Sampled at random times, each cut at ``keep`` of
    its duration.
    """
    rng = np.random.default_rng(seed)
    K = np.array([[1.2, 0.8, 0.0], [-0.6, 1.0, 0.3], [0.0, -0.2, 0.9]])

    def field(_, s):
        p, u = s[:3] - GOAL_P, s[3:]
        if first == "position":
            return np.r_[-K @ p, -2.0 * np.exp(-(p @ p) / 0.09) * u]
        return np.r_[-np.exp(-(u @ u) / 0.09) * K @ p, -2.0 * u]

    demos = []
    for _ in range(6):
        start = np.r_[GOAL_P + rng.uniform(-1, 1, 3), [0.0, 1.4, 0.0] + rng.normal(0, 0.1, 3)]
        t = np.sort(np.r_[0.0, rng.uniform(0, keep * duration, n_samples - 1)])
        sol = solve_ivp(field, (0, t[-1]), start, t_eval=t, rtol=1e-10, atol=1e-12)
        q = (GOAL_R * Rotation.from_rotvec(sol.y[3:].T)).as_quat()
        demos.append((np.hstack([sol.y[:3].T, q]), t))
    return _stack(demos)


@pytest.mark.parametrize("first, seed, part", [("position", 0, "orientation"),
                                               ("orientation", 2, "position")])
def test_a_goal_the_demonstrations_turn_away_from_is_not_kept(first, seed, part):
    # the part that waits is slow for a while where it starts: LPV-EM's attractor of it
    # lands near the start (78.6 degrees from the goal orientation, 0.84 from the goal
    # position, before the check), which the demonstrations head away from
    X, y, ids = _one_part_first(first, seed)
    with pytest.warns(UserWarning, match=f"The goal {part}.* LPV-EM learned, .* is not kept"):
        model = PoseLPVRegressor(n_components=3, random_state=0).fit(X, y, ids)
    assert np.linalg.norm(model.attractor_[:3] - GOAL_P) < 0.01
    assert np.degrees(rot.quaternion_angle(model.attractor_[3:], GOAL_R.as_quat())) < 0.1
    assert model.stability_margin_ >= model.eps
    far = np.r_[GOAL_P + 0.5, (GOAL_R * Rotation.from_rotvec([0.0, 1.5, 0.0])).as_quat()]
    end = model.simulate(far, dt=0.01, n_steps=3000, method="rk4")[0, -1]
    assert np.linalg.norm(end[:3] - GOAL_P) < 0.01
    assert np.degrees(rot.quaternion_angle(end[3:], GOAL_R.as_quat())) < 0.1


def test_recordings_cut_before_the_turn_ends_aim_at_their_ends():
    # cut at 60% of their duration, the demonstrations stop 0.2-2.2 degrees short of the
    # goal orientation, still turning; the goal is where they end
    X, y, ids = _one_part_first("position", 1, keep=0.6)
    with pytest.warns(UserWarning, match=r"The goal orientation \(in the chart"):
        model = PoseLPVRegressor(n_components=3, random_state=0).fit(X, y, ids)
    ends = X[np.r_[np.flatnonzero(np.diff(ids)), len(ids) - 1], 3:]
    # their mean end in the chart at their mean end orientation: the two means agree closely
    assert np.degrees(rot.quaternion_angle(model.attractor_[3:], mean_orientation(ends))) \
        < 0.05


def test_a_learned_goal_the_demonstrations_head_for_is_kept(known_system):
    import warnings

    _, X, y, ids = known_system
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*LPV-EM learned.* is not kept")
        PoseLPVRegressor(n_components=3, random_state=0).fit(X, y, ids)


def test_determinism_pickle_and_grid_search(known_system):
    from sklearn import config_context
    from sklearn.model_selection import GridSearchCV, GroupKFold

    model, X, y, ids = known_system
    again = PoseLPVRegressor(n_components=3, random_state=0).fit(X, y, ids)
    assert np.array_equal(again.predict(X), model.predict(X))
    loaded = pickle.loads(pickle.dumps(model))
    # equal to rounding: numpy's SIMD sums can differ in the last bit with the alignment
    assert np.allclose(loaded.predict(X), model.predict(X), rtol=1e-12, atol=1e-14)
    assert np.array_equal(loaded.attractor_, model.attractor_)
    with config_context(enable_metadata_routing=True):
        est = PoseLPVRegressor(random_state=0).set_fit_request(sequence_ids="groups")
        search = GridSearchCV(est, {"n_components": [1, 3]}, cv=GroupKFold(3))
        search.fit(X, y, groups=ids)
    # the demonstrated system is linear in both parts: one component generalizes best
    assert search.best_params_["n_components"] == 1
    assert search.cv_results_["split2_test_score"][0] > 0.95
    assert search.best_estimator_.stability_margin_ >= 0.05


@pytest.mark.parametrize("change, match", [
    (lambda X, y: (X[:, :6], y), "7 columns"),
    (lambda X, y: (X, y[:, :3]), "6 columns"),
    (lambda X, y: (np.c_[X[:, :3], 2 * X[:, 3:]], y), "unit quaternions"),
    (lambda X, y: (np.where(np.arange(X.size).reshape(X.shape) == 10, np.nan, X), y), "NaN"),
    (lambda X, y: (X, np.c_[y[:, :3], 0 * y[:, 3:]]), "angular velocities"),
    (lambda X, y: (X, np.c_[0 * y[:, :3], y[:, 3:]]), "linear velocities"),
])
def test_refuses_bad_input_clearly(known_system, change, match):
    _, X, y, _ = known_system
    with pytest.raises(ValueError, match=match):
        PoseLPVRegressor(n_components=2).fit(*change(X, y))


def test_refuses_a_goal_of_the_wrong_shape(known_system):
    _, X, y, _ = known_system
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        PoseLPVRegressor(attractor=np.zeros(3)).fit(X, y)
    with pytest.raises(ValueError, match="unit quaternions"):
        PoseLPVRegressor(attractor=np.r_[GOAL_P, 0, 0, 0, 3.0]).fit(X, y)


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_twist_is_invariant_to_a_frame_change_of_the_data(seed):
    """Rotating the whole demonstration set about the goal rotates the policy with it."""
    rng = np.random.default_rng(seed)
    frame = Rotation.from_rotvec(rng.uniform(-2, 2, 3))
    starts = [(GOAL_P + rng.uniform(-1, 1, 3), rng.uniform(-1.2, 1.2, 3)) for _ in range(4)]
    X, y, ids = _stack(_integrate_pose_system(starts, rng, n_samples=60))
    moved_X = np.hstack([frame.apply(X[:, :3] - GOAL_P) + GOAL_P,
                         (frame * Rotation.from_quat(X[:, 3:])).as_quat()])
    moved_y = np.hstack([frame.apply(y[:, :3]), frame.apply(y[:, 3:])])
    kw = dict(n_components=1, lyapunov="identity", random_state=0)
    a = PoseLPVRegressor(**kw).fit(X, y, ids)
    b = PoseLPVRegressor(**kw).fit(moved_X, moved_y, ids)
    assert np.allclose(frame.apply(a.predict(X)[:, :3]), b.predict(moved_X)[:, :3],
                       rtol=1e-4, atol=1e-6)
    assert np.allclose(frame.apply(a.predict(X)[:, 3:]), b.predict(moved_X)[:, 3:],
                       rtol=1e-4, atol=1e-6)


def test_lasa_shape_with_an_orientation_channel():
    """Real handwriting positions; the tool turns 120 degrees as the remaining path shrinks."""
    lasa, X, y, ids = lasa_with_a_turning_tool("CShape", subsample=4)
    model = PoseLPVRegressor(random_state=0).fit(X, y, ids)
    assert np.linalg.norm(model.attractor_[:2] - lasa.attractor) < 3.0  # mm
    assert np.degrees(rot.quaternion_angle(model.attractor_[3:], [0, 0, 0, 1.0])) < 2.0
    assert model.score(X, y) > 0.6
    first = ids == ids[0]
    path = model.simulate(X[first][0], dt=float(np.median(np.diff(lasa.time))),
                          n_steps=3 * first.sum(), method="rk4")[0]
    assert np.linalg.norm(path[-1, :3] - model.attractor_[:3]) < 2.0
    assert np.degrees(rot.quaternion_angle(path[-1, 3:], model.attractor_[3:])) < 1.0


def test_the_estimator_contract_on_pose_data(known_system):
    """What scikit-learn's checks ask, on data a pose estimator takes (they cannot build it)."""
    from sklearn.base import clone

    _, X, y, ids = known_system
    est = PoseLPVRegressor(n_components=2, random_state=0)
    params = est.get_params()
    read_only = X[:300].copy()
    read_only.flags.writeable = False
    fitted = est.fit(read_only, y[:300].astype(np.float32), ids[:300])
    assert fitted is est and est.n_features_in_ == 7
    assert est.get_params() == params  # fit leaves the parameters alone
    first = est.predict(X[:50])
    assert est.fit(X[:300], y[:300], ids[:300]).predict(X[:50]) == pytest.approx(first,
                                                                                 rel=1e-5)
    assert np.allclose(clone(est).fit(X[:300], y[:300], ids[:300]).predict(X[:50]),
                       est.predict(X[:50]), rtol=1e-12)
    with pytest.raises(ValueError, match="expecting 7 features"):
        est.predict(X[:5, :6])
    from sklearn.exceptions import NotFittedError
    with pytest.raises(NotFittedError):
        PoseLPVRegressor().predict(X[:5])


def test_export_round_trip_and_the_numpy_evaluator(known_system, tmp_path):
    import copy
    import json

    from lpv_estimators.export import from_dict, load_json, policy_velocity, save_json, to_dict
    from lpv_estimators.policy.evaluator import pose_twist

    model, X, y, ids = known_system
    d = json.loads(json.dumps(to_dict(model)))
    assert d["estimator"] == "PoseLPVRegressor" and d["scheduling"] == "position"
    assert np.array_equal(from_dict(d).predict(X), model.predict(X))
    assert np.array_equal(pose_twist(d, X), model.predict(X))
    assert np.array_equal(policy_velocity(d, X[3]), model.predict(X[3:4])[0])
    save_json(model, tmp_path / "pose.json")
    loaded = load_json(tmp_path / "pose.json")
    assert np.array_equal(loaded.simulate(X[:2], dt=0.01, n_steps=20),
                          model.simulate(X[:2], dt=0.01, n_steps=20))
    assert loaded.certified_angle_ == model.certified_angle_

    def broken(change):
        bad = copy.deepcopy(d)
        change(bad)
        return bad

    def unstable(bad):  # one orientation system turned into a growing one
        bad["policy"]["orientation"]["A"][0] = (-np.eye(3)).tolist()

    def extra_warp(bad):
        bad["policy"]["orientation"]["warp"] = {"centers": [], "widths": [],
                                                "displacements": []}

    def not_unit(bad):
        bad["policy"]["goal_quaternion"] = [0.0, 0.0, 0.0, 2.0]

    def other_goal(bad):
        bad["hyperparameters"]["attractor"] = [0.0] * 6 + [1.0]

    def old_version(bad):
        bad["schema_version"] = 2

    for change, match in ((unstable, r"policy\['orientation'\]"), (extra_warp, "warp"),
                          (not_unit, "unit quaternion"), (other_goal, "fixed"),
                          (old_version, "version 3")):
        with pytest.raises(ValueError, match=match):
            from_dict(broken(change))
    with pytest.raises(ValueError, match=r"policy\['orientation'\]"):
        pose_twist(broken(unstable), X)


def test_a_pause_in_both_parts_warns_and_a_turn_in_place_does_not(known_system):
    _, X, y, ids = known_system
    paused, turning = y.copy(), y.copy()
    paused[40:45] = 0.0           # the tool holds still
    turning[40:45, :3] = 0.0      # the position rests while the tool turns
    with pytest.warns(UserWarning, match="5 of .* zero linear and angular"):
        PoseLPVRegressor(n_components=2, random_state=0).fit(X, paused, ids)
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        PoseLPVRegressor(n_components=2, random_state=0).fit(X, turning, ids)
    assert not [w for w in caught if "pause" in str(w.message)]
