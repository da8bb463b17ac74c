"""Policy export: the schema, exact round trips, and the numpy-only evaluator."""

import ast
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from lpv_estimators import HMMLPVSequencer, SEDSRegressor, StableLPVRegressor
from lpv_estimators.datasets import load_lasa, make_lasa_sequence
from lpv_estimators.export import (
    SCHEMA_VERSION, SequenceController, from_dict, load_json, policy_velocity, save_json,
    to_dict,
)



def assert_controller_replays(controller, x0, dt, push, traj, subtasks, corrected, atol):
    """The numpy-only controller, stepped by hand, reproduces ``simulate``."""
    for k, x in enumerate(x0):
        assert controller.reset(x) == subtasks[k, 0]
        path, subs, corr = [x], [], []
        for step in range(push.shape[1]):
            subs.append(controller.subtask)
            x = x + dt * controller.velocity(x, dt)
            corr.append(controller.corrected)
            x = x + push[k, step]
            path.append(x)
        np.testing.assert_allclose(np.array(path), traj[k], rtol=0, atol=atol)
        np.testing.assert_array_equal(subs, subtasks[k, :-1])
        np.testing.assert_array_equal(corr, corrected[k])

@pytest.fixture(scope="module")
def lasa():
    return load_lasa("Angle", subsample=10)


@pytest.fixture(scope="module")
def mixture_models(lasa):
    return {
        "lpv": StableLPVRegressor(n_components=4, random_state=0).fit(lasa.data, lasa.target),
        "lpv_known": StableLPVRegressor(n_components=3, attractor=[0.0, 0.0],
                                        random_state=0).fit(lasa.data, lasa.target),
        "seds": SEDSRegressor(n_components=3, random_state=0).fit(lasa.data, lasa.target),
    }


@pytest.fixture(scope="module", params=["left-to-right", "periodic"])
def sequencer(request):
    periodic = request.param == "periodic"
    seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], periodic=periodic,
                             subsample=20, random_state=0)
    model = HMMLPVSequencer(n_subtasks=3, n_components=3, topology=request.param,
                            n_init=2 if periodic else 1, random_state=0)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    return model, seq


def _json_round_trip(d):
    return json.loads(json.dumps(d))


def _starts(seq):
    ids = seq.sequence_ids
    return seq.data[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])]


@pytest.mark.parametrize("name", ["lpv", "lpv_known", "seds"])
def test_mixture_round_trip_is_exact(mixture_models, lasa, name):
    model = mixture_models[name]
    d = _json_round_trip(to_dict(model))
    assert d["schema_version"] == SCHEMA_VERSION == 2
    np.testing.assert_array_equal(d["policy"]["lyapunov_matrix"], model.lyapunov_matrix_)
    assert d["estimator"] == type(model).__name__
    assert d["scheduling"] == "state"
    copy = from_dict(d)
    assert type(copy) is type(model)
    for key, value in model.get_params().items():
        if key == "attractor" and value is not None:
            np.testing.assert_array_equal(copy.get_params()[key], value)
        else:
            assert copy.get_params()[key] == value, key
    X = lasa.data
    np.testing.assert_array_equal(copy.predict(X), model.predict(X))
    np.testing.assert_array_equal(copy.predict_proba(X), model.predict_proba(X))
    assert copy.score(X, lasa.target) == model.score(X, lasa.target)
    np.testing.assert_array_equal(copy.A_, model.A_)
    np.testing.assert_array_equal(copy.attractor_, model.attractor_)
    np.testing.assert_array_equal(copy.lyapunov_matrix_, model.lyapunov_matrix_)
    assert copy.stability_margin_ == model.stability_margin_
    x0 = X[:3]
    np.testing.assert_array_equal(copy.simulate(x0, dt=0.02, n_steps=200),
                                  model.simulate(x0, dt=0.02, n_steps=200))
    np.testing.assert_array_equal(copy.velocity_at(X[5]), model.velocity_at(X[5]))
    if hasattr(model, "score_samples"):
        np.testing.assert_array_equal(copy.score_samples(X, lasa.target),
                                      model.score_samples(X, lasa.target))


def test_fixed_attractor_hyperparameter_survives(mixture_models):
    copy = from_dict(_json_round_trip(to_dict(mixture_models["lpv_known"])))
    np.testing.assert_array_equal(copy.attractor, [0.0, 0.0])


def test_rebuilt_model_can_be_refitted(mixture_models, lasa):
    copy = from_dict(to_dict(mixture_models["lpv"]))
    refit = copy.fit(lasa.data, lasa.target)
    np.testing.assert_allclose(refit.predict(lasa.data),
                               mixture_models["lpv"].predict(lasa.data))


@pytest.mark.parametrize("name", ["lpv", "seds"])
def test_numpy_evaluator_matches_predict(mixture_models, lasa, name):
    model = mixture_models[name]
    d = _json_round_trip(to_dict(model))
    X = lasa.data[::7]
    np.testing.assert_allclose(policy_velocity(d, X), model.predict(X), rtol=1e-10,
                               atol=1e-10)
    np.testing.assert_allclose(policy_velocity(d, X[0]), model.predict(X[:1])[0],
                               rtol=1e-10, atol=1e-10)


def test_external_scheduling_round_trip():
    rng = np.random.default_rng(0)
    state = rng.uniform(-1, 1, size=(300, 2))
    alpha = rng.uniform(-1, 1, size=(300, 1))
    X = np.hstack([state, alpha])
    y = -state * (1.5 + alpha)
    for scheduling, mode in (("auto", "extra_columns"), ("all", "all_columns")):
        model = StableLPVRegressor(n_components=2, scheduling=scheduling,
                                   random_state=0).fit(X, y)
        d = _json_round_trip(to_dict(model))
        assert d["scheduling"] == mode
        assert d["n_features_in"] == 3 and d["n_state"] == 2
        np.testing.assert_array_equal(from_dict(d).predict(X), model.predict(X))
        np.testing.assert_allclose(policy_velocity(d, X), model.predict(X), rtol=1e-10,
                                   atol=1e-10)


def test_one_dimensional_target_round_trip():
    rng = np.random.default_rng(1)
    x = rng.uniform(-2, 2, size=(200, 1))
    model = StableLPVRegressor(n_components=2, random_state=0).fit(x, -x[:, 0])
    d = _json_round_trip(to_dict(model))
    assert d["output_1d"] is True
    copy = from_dict(d)
    assert copy.predict(x).shape == (200,)
    np.testing.assert_array_equal(copy.predict(x), model.predict(x))


def test_sequencer_round_trip_is_exact(sequencer):
    model, seq = sequencer
    d = _json_round_trip(to_dict(model))
    assert d["estimator"] == "HMMLPVSequencer"
    assert len(d["policy"]["subtasks"]) == 3
    assert d["policy"]["topology"] == model.topology
    copy = from_dict(d)
    X, y, ids = seq.data, seq.target, seq.sequence_ids
    np.testing.assert_array_equal(copy.predict(X, ids), model.predict(X, ids))
    np.testing.assert_array_equal(copy.predict_proba(X, ids), model.predict_proba(X, ids))
    np.testing.assert_array_equal(copy.predict_subtasks(X, ids),
                                  model.predict_subtasks(X, ids))
    assert copy.score(X, y, ids) == model.score(X, y, ids)
    assert copy.bic(X, y, ids) == model.bic(X, y, ids)
    for attr in ("attractors_", "A_", "termination_covariances_", "startprob_", "transmat_"):
        np.testing.assert_array_equal(getattr(copy, attr), getattr(model, attr))
    assert copy.stability_margin_ == model.stability_margin_
    if hasattr(model, "lyapunov_matrices_"):
        np.testing.assert_array_equal(copy.lyapunov_matrices_, model.lyapunov_matrices_)
    for s, block in enumerate(d["policy"]["subtasks"]):
        np.testing.assert_array_equal(block["lyapunov_matrix"], copy.lyapunov_matrices_[s])
    x0 = _starts(seq)[:2]
    for a, b in zip(copy.simulate(x0, dt=0.02, n_steps=600),
                    model.simulate(x0, dt=0.02, n_steps=600)):
        np.testing.assert_array_equal(a, b)


def test_sequence_controller_reproduces_simulate(sequencer):
    model, seq = sequencer
    d = _json_round_trip(to_dict(model))
    x0 = _starts(seq)[:2]
    dt, n_steps = 0.02, 800
    rng = np.random.default_rng(0)
    push = np.zeros((len(x0), n_steps, 2))
    push[:, 100::200] = rng.normal(0.0, 5.0, size=push[:, 100::200].shape)
    traj, subtasks, corrected = model.simulate(x0, dt=dt, n_steps=n_steps,
                                               perturbation=push)
    controller = SequenceController(d)
    assert_controller_replays(controller, x0, dt, push, traj, subtasks, corrected, 1e-8)


def test_save_and_load_json(tmp_path, mixture_models, sequencer, lasa):
    model = mixture_models["lpv"]
    path = save_json(model, tmp_path / "policy.json", indent=1)
    assert path.exists()
    raw = json.loads(path.read_text())
    assert raw["schema"] == "lpv-estimators/policy"
    np.testing.assert_array_equal(load_json(path).predict(lasa.data), model.predict(lasa.data))
    assert load_json(path, as_dict=True) == _json_round_trip(to_dict(model))
    hmm, seq = sequencer
    path = save_json(to_dict(hmm), tmp_path / "sequence.json")
    np.testing.assert_array_equal(load_json(path).predict(seq.data, seq.sequence_ids),
                                  hmm.predict(seq.data, seq.sequence_ids))


def test_schema_is_plain_json(mixture_models, sequencer):
    def walk(value):
        if isinstance(value, dict):
            assert all(isinstance(k, str) for k in value)
            for v in value.values():
                walk(v)
        elif isinstance(value, list):
            for v in value:
                walk(v)
        else:
            assert value is None or isinstance(value, (bool, int, float, str))

    walk(to_dict(mixture_models["seds"]))
    walk(to_dict(sequencer[0]))


def test_rejects_bad_input(mixture_models, sequencer):
    from sklearn.exceptions import NotFittedError
    from sklearn.linear_model import LinearRegression

    with pytest.raises(TypeError, match="exports"):
        to_dict(LinearRegression())
    with pytest.raises(NotFittedError):
        to_dict(StableLPVRegressor())
    d = to_dict(mixture_models["lpv"])
    with pytest.raises(ValueError, match="schema_version"):
        from_dict({**d, "schema_version": 99})
    with pytest.raises(ValueError, match="Not an exported policy"):
        from_dict({"A": [1.0]})
    with pytest.raises(ValueError, match="SequenceController"):
        policy_velocity(to_dict(sequencer[0]), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="HMMLPVSequencer"):
        SequenceController(d)
    with pytest.raises(RuntimeError, match="reset"):
        SequenceController(to_dict(sequencer[0])).velocity(np.zeros(2), 0.01)


def test_evaluator_imports_only_numpy():
    """The reference evaluator must stay portable: numpy and the standard library."""
    source = Path(__file__).resolve().parents[1] / "lpv_estimators" / "_policy_eval.py"
    tree = ast.parse(source.read_text())
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "no relative imports"
            modules.add(node.module.split(".")[0])
    assert modules <= {"numpy", "math"}


def test_sequencer_with_external_scheduling_round_trip():
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=25, random_state=0)
    X = np.hstack([seq.data, seq.time[:, None]])        # time as a scheduling parameter
    model = HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=10, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(X, seq.target, sequence_ids=seq.sequence_ids)
    d = _json_round_trip(to_dict(model))
    assert d["scheduling"] == "extra_columns"
    copy = from_dict(d)
    np.testing.assert_array_equal(copy.predict(X, seq.sequence_ids),
                                  model.predict(X, seq.sequence_ids))
    with pytest.raises(ValueError, match="quasi-LPV"):
        copy.simulate(seq.data[0], dt=0.1, n_steps=2)


def test_feature_names_survive(lasa):
    pd = pytest.importorskip("pandas")
    X = pd.DataFrame(lasa.data, columns=["x", "y"])
    model = StableLPVRegressor(n_components=2, random_state=0).fit(X, lasa.target)
    d = _json_round_trip(to_dict(model))
    assert d["feature_names_in"] == ["x", "y"]
    copy = from_dict(d)
    np.testing.assert_array_equal(copy.feature_names_in_, model.feature_names_in_)
    np.testing.assert_array_equal(copy.predict(X), model.predict(X))


# ---------------------------------------------------------------- schema version 2: P


def _identity_margin(A):
    from lpv_estimators._lyapunov import LyapunovConstraint

    return float(LyapunovConstraint(np.shape(A)[-1]).margin(A).min())


@pytest.fixture(scope="module")
def cshape():
    return load_lasa("CShape", subsample=10)


@pytest.fixture(scope="module")
def learned_p_model(cshape):
    model = StableLPVRegressor(n_components=3, lyapunov="learned", random_state=0)
    return model.fit(cshape.data, cshape.target)


def _as_version_1(d):
    """A version-1 dictionary: the v2 one without any ``lyapunov_matrix``."""
    d = json.loads(json.dumps(d))
    d["schema_version"] = 1
    policy = d["policy"]
    for block in policy.get("subtasks", [policy]):
        del block["lyapunov_matrix"]
    return d


def test_learned_lyapunov_round_trip_is_exact(learned_p_model, cshape):
    model = learned_p_model
    P = model.lyapunov_matrix_
    assert not np.allclose(P, np.eye(2))
    # the A's are certified only in the P form: dropping P would break them
    assert _identity_margin(model.A_) < model.eps
    d = _json_round_trip(to_dict(model))
    assert d["schema_version"] == 2
    np.testing.assert_array_equal(d["policy"]["lyapunov_matrix"], P)
    copy = from_dict(d)
    np.testing.assert_array_equal(copy.lyapunov_matrix_, P)
    np.testing.assert_array_equal(copy.A_, model.A_)
    assert copy.stability_margin_ == model.stability_margin_ >= model.eps
    X = cshape.data
    np.testing.assert_array_equal(copy.predict(X), model.predict(X))
    np.testing.assert_array_equal(copy.simulate(X[:2], dt=0.05, n_steps=100),
                                  model.simulate(X[:2], dt=0.05, n_steps=100))
    np.testing.assert_allclose(policy_velocity(d, X), model.predict(X), rtol=1e-10,
                               atol=1e-10)


def test_version_1_policy_loads_with_identity(cshape, tmp_path):
    model = StableLPVRegressor(n_components=3, lyapunov="identity", random_state=0)
    model.fit(cshape.data, cshape.target)
    d1 = _as_version_1(to_dict(model))
    assert "lyapunov_matrix" not in d1["policy"]
    copy = from_dict(d1)
    np.testing.assert_array_equal(copy.lyapunov_matrix_, np.eye(2))
    np.testing.assert_array_equal(copy.A_, model.A_)
    assert copy.stability_margin_ == model.stability_margin_
    np.testing.assert_array_equal(copy.predict(cshape.data), model.predict(cshape.data))
    np.testing.assert_allclose(policy_velocity(d1, cshape.data), model.predict(cshape.data),
                               rtol=1e-10, atol=1e-10)
    path = save_json(d1, tmp_path / "v1.json")
    np.testing.assert_array_equal(load_json(path).predict(cshape.data),
                                  model.predict(cshape.data))


def test_version_1_is_verified_in_identity_form(learned_p_model):
    # a learned-P policy passed off as version 1 (P = I) fails its certificate
    with pytest.raises(ValueError, match=r"policy\['A'\].*P = I"):
        from_dict(_as_version_1(to_dict(learned_p_model)))


def test_version_1_sequence_controller(sequencer):
    model, seq = sequencer
    d2 = _json_round_trip(to_dict(model))
    d1 = _as_version_1(d2)
    np.testing.assert_array_equal(from_dict(d1).predict(seq.data, seq.sequence_ids),
                                  model.predict(seq.data, seq.sequence_ids))
    x0 = _starts(seq)[0]
    runs = []
    for d in (d1, d2):
        controller, x, path = SequenceController(d), x0, []
        controller.reset(x)
        for _ in range(300):
            x = x + 0.02 * controller.velocity(x, 0.02)
            path.append(x)
        runs.append(np.array(path))
    if np.allclose(model.lyapunov_matrices_, np.eye(2)):
        np.testing.assert_array_equal(runs[0], runs[1])


def test_rejects_forged_certificate(learned_p_model, sequencer):
    d = _json_round_trip(to_dict(learned_p_model))
    d["policy"]["lyapunov_matrix"] = np.eye(2).tolist()   # SPD, but not this model's P
    assert _identity_margin(d["policy"]["A"]) < learned_p_model.eps
    with pytest.raises(ValueError, match=r"policy\['A'\] violates .*A_c\^T P \+ P A_c"):
        from_dict(d)
    # the A's themselves forged: one component made unstable
    d = _json_round_trip(to_dict(learned_p_model))
    d["policy"]["A"][0] = (-np.asarray(d["policy"]["A"][0])).tolist()
    with pytest.raises(ValueError, match=r"policy\['A'\]"):
        from_dict(d)
    # a sequence: subtask 1 gets a P under which its A's are not certified
    d = _json_round_trip(to_dict(sequencer[0]))
    d["policy"]["subtasks"][1]["A"] = d["policy"]["subtasks"][1]["A"][:1]
    A = np.asarray(d["policy"]["subtasks"][1]["A"])[0]
    d["policy"]["subtasks"][1]["A"] = [(A - A.T + 0.01 * np.eye(2)).tolist()]
    for key in ("weights", "means", "covariances", "noise_covariances", "inverse_covariances"):
        d["policy"]["subtasks"][1][key] = d["policy"]["subtasks"][1][key][:1]
    d["policy"]["subtasks"][1]["lyapunov_matrix"] = [[1.0, 0.0], [0.0, 100.0]]
    with pytest.raises(ValueError, match=r"policy\['subtasks'\]\[1\]\['A'\] violates"):
        from_dict(d)


def test_accepts_valid_non_identity_p(cshape):
    # A + A^T is indefinite, yet A^T P + P A >= eps P for P = diag(1, 16)
    model = StableLPVRegressor(n_components=1, lyapunov="identity", random_state=0)
    model.fit(cshape.data, cshape.target)
    d = _json_round_trip(to_dict(model))
    A = np.array([[1.0, -4.0], [0.0, 1.0]])
    d["policy"]["A"] = [A.tolist()]
    with pytest.raises(ValueError, match="violates"):
        from_dict(d)
    d["policy"]["lyapunov_matrix"] = [[1.0, 0.0], [0.0, 16.0]]
    copy = from_dict(d)
    np.testing.assert_array_equal(copy.A_, [A])
    np.testing.assert_array_equal(copy.lyapunov_matrix_, np.diag([1.0, 16.0]))
    assert copy.stability_margin_ >= copy.eps


@pytest.mark.parametrize("P, message", [
    ([[1.0, 0.0], [0.0, -1.0]], "positive definite"),
    ([[1.0, 2.0], [2.0, 1.0]], "positive definite"),
    ([[0.0, 0.0], [0.0, 0.0]], "positive definite"),
    ([[1.0, 0.5], [0.0, 1.0]], "symmetric"),
    ([[1.0, 1e-6], [0.0, 1.0]], "symmetric"),
    (np.eye(3).tolist(), r"shape \(2, 2\)"),
    ([1.0, 1.0], r"shape \(2, 2\)"),
    ([[1.0, float("nan")], [float("nan"), 1.0]], "finite"),
    ([[float("inf"), 0.0], [0.0, 1.0]], "finite"),
    ([[1.0, "a"], [0.0, 1.0]], "numbers"),
    ([[1.0], [0.0, 1.0]], "numbers"),
])
def test_rejects_bad_lyapunov_matrix(learned_p_model, P, message):
    d = _json_round_trip(to_dict(learned_p_model))
    d["policy"]["lyapunov_matrix"] = P
    with pytest.raises(ValueError, match=r"policy\['lyapunov_matrix'\].*" + message):
        from_dict(d)


def test_rejects_bad_subtask_lyapunov_matrix(sequencer):
    d = _json_round_trip(to_dict(sequencer[0]))
    d["policy"]["subtasks"][2]["lyapunov_matrix"] = [[1.0, 0.0], [0.0, -1.0]]
    with pytest.raises(ValueError, match=r"policy\['subtasks'\]\[2\]\['lyapunov_matrix'\]"):
        from_dict(d)
    d = _json_round_trip(to_dict(sequencer[0]))
    del d["policy"]["subtasks"][0]["lyapunov_matrix"]       # required in version 2
    with pytest.raises(ValueError, match="missing"):
        from_dict(d)


def test_readable_versions(learned_p_model):
    d = to_dict(learned_p_model)
    for version in (0, 3, None, "2", True):
        with pytest.raises(ValueError, match="schema_version"):
            from_dict({**d, "schema_version": version})


def _learned_sequencer_or_skip():
    if "lyapunov" not in HMMLPVSequencer().get_params():
        pytest.skip("HMMLPVSequencer has no 'lyapunov' hyperparameter yet")
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=20, random_state=0)
    model = HMMLPVSequencer(n_subtasks=2, n_components=3, lyapunov="learned", random_state=0)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    if not hasattr(model, "lyapunov_matrices_"):
        pytest.skip("HMMLPVSequencer does not expose lyapunov_matrices_ yet")
    return model, seq


def test_sequence_controller_with_learned_lyapunov():
    model, seq = _learned_sequencer_or_skip()
    P = model.lyapunov_matrices_
    assert P.shape == (2, 2, 2)
    assert not np.allclose(P, np.eye(2))
    d = _json_round_trip(to_dict(model))
    copy = from_dict(d)
    np.testing.assert_array_equal(copy.lyapunov_matrices_, P)
    assert copy.stability_margin_ == model.stability_margin_ >= model.eps
    np.testing.assert_array_equal(copy.predict(seq.data, seq.sequence_ids),
                                  model.predict(seq.data, seq.sequence_ids))
    x0 = _starts(seq)[:2]
    dt, n_steps = 0.02, 600
    rng = np.random.default_rng(1)
    push = np.zeros((len(x0), n_steps, 2))
    push[:, 50::150] = rng.normal(0.0, 5.0, size=push[:, 50::150].shape)
    traj, subtasks, corrected = model.simulate(x0, dt=dt, n_steps=n_steps,
                                               perturbation=push)
    for a, b in zip(copy.simulate(x0, dt=dt, n_steps=n_steps, perturbation=push),
                    (traj, subtasks, corrected)):
        np.testing.assert_array_equal(a, b)
    assert corrected.any()                    # eq. 19 (with P) is exercised
    controller = SequenceController(d)
    np.testing.assert_array_equal(controller.lyapunov_matrices, P)
    assert_controller_replays(controller, x0, dt, push, traj, subtasks, corrected, 1e-9)
