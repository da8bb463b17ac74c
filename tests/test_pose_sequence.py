"""PoseHMMSequencer: task sequences of certified pose subtasks."""

import pickle

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation
from sklearn.metrics import r2_score

from lpv_estimators import PoseHMMSequencer, pose_velocities
from lpv_estimators.datasets import make_lasa_pose_sequence
from lpv_estimators.pose.segmentation import subtask_pieces

GOALS = [(np.array([0.0, 0.0, 0.0]), Rotation.from_rotvec([0.0, 0.0, 0.9])),
         (np.array([1.0, 0.5, -0.3]), Rotation.from_rotvec([0.7, -0.2, 0.0]))]
K = [np.array([[1.2, 0.8, 0.0], [-0.6, 1.0, 0.3], [0.0, -0.2, 0.9]]),
     np.array([[1.0, 0.0, 0.4], [0.0, 1.3, 0.0], [-0.4, 0.0, 1.1]])]
B = [np.array([[1.0, -0.7, 0.0], [0.7, 1.0, 0.0], [0.0, 0.0, 0.8]]),
     np.array([[0.9, 0.0, 0.0], [0.0, 1.1, 0.5], [0.0, -0.5, 1.0]])]


def angle_between(a, b):
    return (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()


def _demonstration(p0, R0, rng, n=120, duration=7.0):
    """Two known pose subtasks in turn, sampled at random times (scipy's rotation vectors)."""
    poses, times, p, R, t0 = [], [], p0, R0, 0.0
    for (goal_p, goal_R), Ks, Bs in zip(GOALS, K, B):
        u0 = (goal_R.inv() * R).as_rotvec()
        t = np.sort(np.r_[0.0, rng.uniform(0, duration, n - 1)])
        sol = solve_ivp(lambda _, s: np.r_[-Ks @ (s[:3] - goal_p), -Bs @ s[3:]],
                        (0, duration), np.r_[p, u0], t_eval=np.r_[t, duration], rtol=1e-10,
                        atol=1e-12)
        q = (goal_R * Rotation.from_rotvec(sol.y[3:, :-1].T)).as_quat()
        poses.append(np.hstack([sol.y[:3, :-1].T, q]))
        times.append(t0 + t)
        p, R, t0 = sol.y[:3, -1], goal_R * Rotation.from_rotvec(sol.y[3:, -1]), t0 + duration
    return np.vstack(poses), np.concatenate(times)


@pytest.fixture(scope="module")
def known_sequence():
    rng = np.random.default_rng(3)
    demos = [_demonstration(rng.uniform(-0.6, 0.6, 3) - [0.8, 0, 0],
                            Rotation.from_rotvec(rng.uniform(-1.2, 1.2, 3)), rng)
             for _ in range(6)]
    X = np.vstack([d for d, _ in demos])
    ids = np.repeat(np.arange(len(demos)), [len(d) for d, _ in demos])
    y = np.vstack([pose_velocities(d, t) for d, t in demos])
    truth = np.tile(np.repeat([0, 1], 120), len(demos))
    model = PoseHMMSequencer(n_subtasks=2, n_components=2, random_state=0).fit(X, y, ids)
    return model, X, y, ids, truth


@pytest.fixture(scope="module")
def lasa_sequence():
    seq = make_lasa_pose_sequence(["Angle", "CShape", "Sshape"], subsample=10,
                                  random_state=0)
    model = PoseHMMSequencer(n_subtasks=3, n_components=3, random_state=0)
    return model.fit(seq.data, seq.target, seq.sequence_ids), seq


def test_subtask_pieces_split_at_label_changes_and_demonstrations():
    labels = np.array([0, 0, 1, 1, 1, 0, 1, 1])
    piece, hands = subtask_pieces(labels, np.array([0, 5, 8]))
    assert piece.tolist() == [0, 0, 1, 1, 1, 2, 3, 3]
    # the hand-overs: 0 -> 1 inside the first demonstration and the second; not its end
    assert np.flatnonzero(hands).tolist() == [1, 5]


def test_recovers_a_known_sequence_of_pose_subtasks(known_sequence):
    model, X, y, ids, truth = known_sequence
    for s, (goal_p, goal_R) in enumerate(GOALS):
        assert np.linalg.norm(model.attractors_[s, :3] - goal_p) < 0.01
        assert np.degrees(angle_between(model.attractors_[s, 3:], goal_R.as_quat())) < 1.0
    labels = model.predict_subtasks(X, ids)
    assert (labels == truth).mean() > 0.97
    # each subtask's twist is the known system's (the causal filter of eq. 16 lags by a
    # few samples where the demonstrated velocity jumps at a hand-over)
    own = model.policy_.evaluate(X[:, :3], X[:, 3:])[0][np.arange(len(X)), labels]
    assert r2_score(y, own) > 0.95
    assert model.score(X, y, ids) > 0.8
    assert model.stability_margin_ >= model.eps
    assert model.certified_angle_ == pytest.approx(np.pi)


def test_termination_is_certain_at_each_goal_pose(known_sequence):
    model = known_sequence[0]
    goals = model.attractors_
    log_end, log_stay = model.policy_.termination(goals[:, :3], goals[:, 3:])
    assert np.allclose(np.diag(log_end), 0.0, atol=1e-9)
    # and the orientation takes part: the first goal's position turned by 10 degrees
    turned = (Rotation.from_rotvec([0, 0, np.radians(10)]) * Rotation.from_quat(goals[0, 3:]))
    log_end_turned, _ = model.policy_.termination(goals[:1, :3], turned.as_quat()[None])
    assert log_end_turned[0, 0] < np.log(0.5)


def _independent_decrease(model, s, rng, n=400):
    """``V_s = (p - p*)^T P (p - p*) + u^T Q u`` along subtask s's own twist (scipy's maps)."""
    policy = model.policy_.subtasks[s]
    goal_p, goal_q = policy.attractor[:3], policy.attractor[3:]
    P, Q = policy.position.lyapunov_matrix, policy.orientation.lyapunov_matrix
    p = goal_p + rng.normal(size=(n, 3))
    axis = rng.normal(size=(n, 3))
    angles = np.r_[rng.uniform(0, np.pi - 1e-3, n - 10), np.pi - np.logspace(-6, -3, 10)]
    u = angles[:, None] * axis / np.linalg.norm(axis, axis=1, keepdims=True)
    q = (Rotation.from_quat(goal_q) * Rotation.from_rotvec(u)).as_quat()
    twist = policy.twist(p, q)

    def V(p, q):
        d = p - goal_p
        w = (Rotation.from_quat(goal_q).inv() * Rotation.from_quat(q)).as_rotvec()
        return np.einsum("ni,ij,nj->n", d, P, d) + np.einsum("ni,ij,nj->n", w, Q, w)

    h = 1e-7
    q_next = (Rotation.from_rotvec(h * twist[:, 3:]) * Rotation.from_quat(q)).as_quat()
    return (V(p + h * twist[:, :3], q_next) - V(p, q)) / h


def test_every_subtask_is_certified_independently(known_sequence, lasa_sequence):
    rng = np.random.default_rng(0)
    for model in (known_sequence[0], lasa_sequence[0]):
        for s in range(model.n_subtasks):
            assert np.all(_independent_decrease(model, s, rng) < 0)
            orientation = model.orientation_models_[s]
            A, Q = orientation.A_, orientation.lyapunov_matrix_
            for B_c in A:  # B_c^T Q + Q B_c >= eps Q (data units, the model's time scale)
                sym = B_c.T @ Q + Q @ B_c
                assert np.linalg.eigvalsh(np.linalg.solve(
                    np.linalg.cholesky(Q), np.linalg.solve(np.linalg.cholesky(Q), sym).T)
                ).min() > 0


def test_rollouts_run_through_the_sequence_to_the_last_goal_pose(known_sequence):
    model, X, _, ids, _ = known_sequence
    starts = np.array([X[ids == k][0] for k in np.unique(ids)])
    rng = np.random.default_rng(1)
    # far starts: 150 (data units 0.15) from the first goal's position region, turned by
    # 170 degrees from its orientation
    axis = rng.normal(size=(5, 3))
    turn = np.radians(170) * axis / np.linalg.norm(axis, axis=1, keepdims=True)
    far = np.hstack([GOALS[0][0] - [0.8, 0, 0] + rng.normal(scale=0.15, size=(5, 3)),
                     (Rotation.from_rotvec(turn) * GOALS[0][1]).as_quat()])
    paths, subtasks, _ = model.simulate(np.vstack([starts, far]), dt=0.01, n_steps=4200)
    goal = model.attractors_[-1]
    assert np.all(np.linalg.norm(paths[:, -1, :3] - goal[:3], axis=1) < 2e-3)
    assert np.all(np.degrees([angle_between(p[-1, 3:], goal[3:]) for p in paths]) < 1.0)
    assert np.all(subtasks[:, -1] == 1)
    assert np.all(np.diff(subtasks, axis=1) >= 0)  # left to right, each subtask once
    assert np.allclose(np.linalg.norm(paths[..., 3:], axis=2), 1.0, atol=1e-12)


def test_lasa_pose_sequence(lasa_sequence):
    model, seq = lasa_sequence
    for s in range(3):
        assert np.linalg.norm(model.attractors_[s, :3] - seq.attractors[s, :3]) < 1.0  # mm
        assert np.degrees(angle_between(model.attractors_[s, 3:], seq.attractors[s, 3:])) < 1.0
    ids = seq.sequence_ids
    assert (model.predict_subtasks(seq.data, ids) == seq.subtasks).mean() > 0.95
    starts = np.array([seq.data[ids == k][0] for k in np.unique(ids)])
    dt = float(np.median(np.diff(seq.time)))
    paths, subtasks, _ = model.simulate(starts, dt=dt, n_steps=3 * np.sum(ids == 0))
    goal = seq.attractors[-1]
    assert np.all(np.linalg.norm(paths[:, -1, :3] - goal[:3], axis=1) < 2.0)
    assert np.all(np.degrees([angle_between(p[-1, 3:], goal[3:]) for p in paths]) < 1.0)
    # every rollout visits the three subtasks in order
    assert all(np.array_equal(np.unique(s), [0, 1, 2]) for s in subtasks)
    assert np.all(np.diff(subtasks, axis=1) >= 0)


def test_periodic_rollouts_cycle_through_the_goal_poses():
    seq = make_lasa_pose_sequence(["Angle", "CShape", "Sshape"], periodic=True,
                                  subsample=10, random_state=0)
    model = PoseHMMSequencer(n_subtasks=3, n_components=3, topology="periodic",
                             random_state=0).fit(seq.data, seq.target, seq.sequence_ids)
    assert model.stability_margin_ >= model.eps
    start = seq.data[:1]
    dt = float(np.median(np.diff(seq.time)))
    paths, subtasks, _ = model.simulate(start, dt=dt, n_steps=2400)
    switches = subtasks[0, np.flatnonzero(np.diff(subtasks[0])) + 1]
    assert len(switches) >= 4  # more than one cycle
    assert np.all(np.diff(np.r_[subtasks[0, 0], switches]) % 3 == 1)  # in the cycle's order
    # each hand-over happens in that subtask's termination region: within three of its
    # position radii (from Baum-Welch: 0.9-44 mm here) and 2 degrees of its goal
    radii = np.sqrt(np.linalg.eigvalsh(model.position_model_.termination_covariances_))
    for k in np.flatnonzero(np.diff(subtasks[0])):
        s = subtasks[0, k]
        assert np.linalg.norm(paths[0, k, :3] - model.attractors_[s, :3]) < 3 * radii[s, -1]
        assert np.degrees(angle_between(paths[0, k, 3:], model.attractors_[s, 3:])) < 2.0


def test_a_policy_on_rotations_and_predict_is_the_filtered_twist(known_sequence):
    model, X, y, ids, _ = known_sequence
    flipped = np.c_[X[:, :3], -X[:, 3:]]
    assert np.allclose(model.predict(flipped, ids), model.predict(X, ids), atol=1e-12)
    h = model.predict_proba(X, ids)
    assert h.shape == (len(X), 2) and np.allclose(h.sum(axis=1), 1.0)
    # in the first half of the first subtask (far from its goal, where it cannot end)
    # the filtered twist is that subtask's
    twists = model.policy_.evaluate(X[:, :3], X[:, 3:])[0]
    early = np.tile(np.arange(240) < 40, len(np.unique(ids)))
    assert np.allclose(model.predict(X, ids)[early], twists[early, 0], atol=1e-9)


def test_determinism_pickle_and_grid_search(known_sequence):
    from sklearn import config_context
    from sklearn.model_selection import GridSearchCV, GroupKFold

    model, X, y, ids, _ = known_sequence
    again = PoseHMMSequencer(n_subtasks=2, n_components=2, random_state=0).fit(X, y, ids)
    assert np.array_equal(again.predict(X, ids), model.predict(X, ids))
    loaded = pickle.loads(pickle.dumps(model))
    assert np.allclose(loaded.predict(X, ids), model.predict(X, ids), rtol=1e-12, atol=1e-14)
    with config_context(enable_metadata_routing=True):
        est = PoseHMMSequencer(n_components=2, random_state=0).set_fit_request(
            sequence_ids="groups").set_score_request(sequence_ids="groups")
        search = GridSearchCV(est, {"n_subtasks": [1, 2]}, cv=GroupKFold(3))
        search.fit(X, y, groups=ids)
    assert search.best_params_["n_subtasks"] == 2
    assert search.best_estimator_.stability_margin_ >= search.best_estimator_.eps


@pytest.mark.parametrize("change, match", [
    (lambda X, y, i: (X[:, :6], y, i), "7 columns"),
    (lambda X, y, i: (X, y[:, :3], i), "6 columns"),
    (lambda X, y, i: (np.c_[X[:, :3], 2 * X[:, 3:]], y, i), "unit quaternions"),
    (lambda X, y, i: (np.where(np.arange(X.size).reshape(X.shape) == 10, np.nan, X), y, i),
     "NaN"),
    (lambda X, y, i: (X, np.c_[0 * y[:, :3], y[:, 3:]], i), "linear velocities"),
    (lambda X, y, i: (X, y, i[:-1]), "sequence_ids"),
])
def test_refuses_bad_input_clearly(known_sequence, change, match):
    _, X, y, ids, _ = known_sequence
    with pytest.raises(ValueError, match=match):
        PoseHMMSequencer(n_subtasks=2, n_components=2).fit(*change(X, y, ids))


def test_the_estimator_contract_on_pose_data(known_sequence):
    """What scikit-learn's checks ask, on data a pose estimator takes (they cannot build it)."""
    from sklearn.base import clone
    from sklearn.exceptions import NotFittedError

    _, X, y, ids, _ = known_sequence
    est = PoseHMMSequencer(n_subtasks=2, n_components=2, random_state=0)
    params = est.get_params()
    read_only = X.copy()
    read_only.flags.writeable = False
    fitted = est.fit(read_only, y.astype(np.float32), ids)
    assert fitted is est and est.n_features_in_ == 7
    assert est.get_params() == params
    first = est.predict(X, ids)
    # float32 velocities round y by 6e-8 of itself; EM carries that into the fitted
    # twists by up to about 1e-5 of their scale (7e-6 with numpy 2.4 / scipy 1.17)
    assert np.allclose(est.fit(X, y, ids).predict(X, ids), first, rtol=1e-5,
                       atol=2e-5 * np.abs(first).max())
    assert np.allclose(clone(est).fit(X, y, ids).predict(X, ids), est.predict(X, ids),
                       rtol=1e-12)
    with pytest.raises(ValueError, match="expecting 7 features"):
        est.predict(X[:5, :6])
    with pytest.raises(NotFittedError):
        PoseHMMSequencer().predict(X[:5])


def test_the_segmentation_uses_the_orientation(known_sequence):
    """The pose model's Viterbi (with each chart's likelihood of omega) finds the subtasks."""
    from lpv_estimators._core.validation import check_sequence_ids
    from lpv_estimators.pose.orientation import orientation_log_likelihood
    from lpv_estimators.pose.segmentation import pose_labels

    model, X, y, ids, truth = known_sequence
    _, starts = check_sequence_ids(ids, len(X))
    labels = pose_labels(model.policy_, model.orientation_models_, model.scheduling,
                         (X[:, :3], X[:, 3:], y, starts))
    assert (labels == truth).mean() > 0.97
    # on their own, the orientation systems' likelihoods of the angular velocity tell
    # the subtasks apart while they turn
    ll = np.column_stack([
        orientation_log_likelihood(m, sub.goal_quaternion, model.scheduling, X[:, :3],
                                   X[:, 3:], y[:, 3:])
        for m, sub in zip(model.orientation_models_, model.policy_.subtasks)])
    turning = np.tile((np.arange(240) % 120 >= 5) & (np.arange(240) % 120 < 60), 6)
    assert (np.argmax(ll[turning], axis=1) == truth[turning]).mean() > 0.9


def test_lists_are_accepted_and_a_subtask_that_does_not_turn_is_named(known_sequence):
    model, X, y, ids, truth = known_sequence
    assert np.allclose(model.predict(X.tolist(), ids.tolist()), model.predict(X, ids))
    still = y.copy()
    still[truth == 1, 3:] = 0.0  # the second subtask only translates
    with pytest.raises(ValueError, match="Subtask 1 does not turn"):
        PoseHMMSequencer(n_subtasks=2, n_components=2, random_state=0).fit(X, still, ids)


# ------------------------------------------------------------------ export


def _round_trip(model):
    import json

    from lpv_estimators.export import from_dict, to_dict

    d = json.loads(json.dumps(to_dict(model)))
    return d, from_dict(d)


@pytest.mark.parametrize("which", ["known", "lasa"])
def test_export_round_trip_gives_the_same_model(which, known_sequence, lasa_sequence):
    """JSON and back: the same predictions, posteriors, subtasks, rollouts and file."""
    from lpv_estimators.export import to_dict

    if which == "known":
        model, X, y, ids, _ = known_sequence
    else:
        model, seq = lasa_sequence
        X, y, ids = seq.data, seq.target, seq.sequence_ids
    d, copy = _round_trip(model)
    assert d["estimator"] == "PoseHMMSequencer" and d["schema_version"] == 3
    assert to_dict(copy) == d
    for method in ("predict", "predict_proba", "predict_subtasks"):
        assert np.array_equal(getattr(copy, method)(X, ids), getattr(model, method)(X, ids))
    assert copy.score(X, y, ids) == model.score(X, y, ids)
    dt = 0.02
    a, b = copy.simulate(X[:3], dt=dt, n_steps=150), model.simulate(X[:3], dt=dt, n_steps=150)
    assert all(np.array_equal(u, v) for u, v in zip(a, b))
    assert copy.stability_margin_ == model.stability_margin_
    assert np.array_equal(copy.attractors_, model.attractors_)


def test_the_numpy_controller_runs_the_rollout_of_simulate(lasa_sequence):
    """PoseSequenceController, a pose at a time, integrated as simulate integrates: the
    same poses and subtasks (to rounding), and the last goal pose at the end."""
    from lpv_estimators.export import PoseSequenceController, to_dict
    from lpv_estimators.policy.pose_sequence import euler_pose_step

    model, seq = lasa_sequence
    dt, n_steps = 0.05, 600
    start = seq.data[0]
    paths, subtasks, _ = model.simulate(start, dt=dt, n_steps=n_steps)
    controller = PoseSequenceController(to_dict(model))
    assert controller.reset(start) == subtasks[0, 0]
    p, q = start[None, :3], start[None, 3:]
    for k in range(n_steps):
        twist = controller.twist(np.r_[p[0], q[0]], dt)
        p, q = euler_pose_step(p, q, twist[None, :3], twist[None, 3:], dt)
        assert controller.subtask == subtasks[0, k + 1]
        np.testing.assert_allclose(np.r_[p[0], q[0]], paths[0, k + 1], rtol=0, atol=1e-9)
    assert controller.subtask == model.n_subtasks - 1
    assert np.linalg.norm(p[0] - model.attractors_[-1, :3]) < 1.0  # mm
    assert angle_between(q[0], model.attractors_[-1, 3:]) < np.radians(1.0)


def _broken(d, fault):
    import copy as copy_module

    d = copy_module.deepcopy(d)
    fault(d)
    return d


def _scaled_A(block, factor):
    block["A"] = (factor * np.array(block["A"])).tolist()


@pytest.mark.parametrize("fault, match", [
    (lambda d: d["policy"]["orientations"][0]["attractor"].__setitem__(0, 1e-3),
     "must be 0"),
    (lambda d: d["policy"]["goal_quaternions"].__setitem__(0, [0.0, 0.0, 0.6, 0.6]),
     "unit quaternions"),
    (lambda d: d["policy"]["orientation_termination_precisions"].__setitem__(
        0, [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]), "positive definite"),
    (lambda d: d["policy"]["orientations"].pop(), "one block per subtask"),
    (lambda d: _scaled_A(d["policy"]["orientations"][1], -1.0),
     r"policy\['orientations'\]\[1\].*violate"),
    (lambda d: _scaled_A(d["policy"]["positions"][0], -1.0),
     r"policy\['positions'\]\[0\].*violate"),
    (lambda d: d["policy"]["positions"][0].update(
        warp={"centers": [[0.0, 0.0, 0.0]], "widths": [1.0], "displacements": [[0.1, 0, 0]]}),
     "warp"),
    (lambda d: d["policy"].update(topology="star"), "topology"),
    (lambda d: d["policy"].update(termination_means=np.zeros((3, 3)).tolist()), "eq. 21"),
    (lambda d: d["hyperparameters"].update(n_subtasks=2), "n_subtasks"),
    (lambda d: d.pop("simulation"), "simulation"),
])
def test_pose_sequence_files_are_validated(lasa_sequence, fault, match, tmp_path):
    """An untrusted file is refused, naming what is wrong, by the reader and the controller."""
    from lpv_estimators.export import PoseSequenceController, from_dict, policy_velocity, to_dict

    import json

    from lpv_estimators.export import load_json

    d = to_dict(lasa_sequence[0])
    broken = _broken(d, fault)
    with pytest.raises(ValueError, match=match):
        from_dict(broken)
    path = tmp_path / "policy.json"
    path.write_text(json.dumps(broken))
    with pytest.raises(ValueError, match=match):
        load_json(path, as_dict=True)
    if "n_subtasks" not in match:  # the controller reads no hyperparameter but eps
        with pytest.raises(ValueError, match=match):
            PoseSequenceController(broken)
    with pytest.raises(ValueError, match="PoseSequenceController"):
        policy_velocity(d, lasa_sequence[1].data[:2])


def test_the_single_pose_step_equals_the_batch_step(lasa_sequence, known_sequence):
    """``commanded_twist_one`` (the controller's path) against ``commanded_twist`` of one
    row: random poses near the goals (2e-11: at orientations 3 rad from the goal the log
    map's Jacobian, about theta / sin(theta) = 20 there, multiplies the two paths' rounding
    differences of 1e-13) and far from them (1e-7: hundreds of mm from
    a component the activations are exponentials of log-density differences of 1e3-1e5,
    so the two paths' rounding there moves them by up to about 1e-9), orientations up to
    the chart's edge, every (current, next) pair and filter weights."""
    from lpv_estimators.policy.pose_sequence import commanded_twist, commanded_twist_one
    from lpv_estimators.policy.sequence import successors

    rng = np.random.default_rng(0)
    for model in (lasa_sequence[0], known_sequence[0]):
        policy = model.policy_
        goals, next_of = policy.goals(), successors(policy.n_subtasks, policy.topology)
        scale = np.abs(model.attractors_[:, :3]).max()
        for k in range(60):
            far = k % 3 == 0
            p = model.attractors_[rng.integers(policy.n_subtasks), :3] \
                + scale * rng.standard_normal(3) * (0.5 if far else 0.01)
            angle = np.pi - 1e-6 if k % 7 == 0 else rng.uniform(0, np.pi)
            q = (Rotation.from_quat(goals.quaternions[k % policy.n_subtasks])
                 * Rotation.from_rotvec(angle * Rotation.random(random_state=k).as_rotvec()
                                        / np.pi)).as_quat()
            curr = k % policy.n_subtasks
            nxt = next_of[curr]
            log_h = np.log([0.7, 0.3]) if nxt >= 0 else np.array([0.0, -np.inf])
            kw = dict(dt=0.01, eps_corr=model.eps_corr, min_rate=0.1 * model.eps_corr)
            batch = commanded_twist(policy, goals, p[None], q[None], np.array([curr]),
                                    np.array([nxt]), log_h[None], **kw)
            one = commanded_twist_one(policy, goals, p, q, curr, nxt, log_h, **kw)
            twist = np.r_[batch[0][0], batch[1][0]]
            tol = 1e-7 if far else 2e-11
            np.testing.assert_allclose(np.r_[one[0], one[1]], twist, rtol=tol,
                                       atol=tol * max(1.0, np.abs(twist).max()))
            np.testing.assert_array_equal(one[2], batch[2][0])
            np.testing.assert_allclose(one[3], batch[3][0], rtol=tol, atol=tol)
            assert one[4] == batch[4][0]
