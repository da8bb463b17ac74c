"""Policy export: the schema, exact round trips, and the numpy-only evaluator."""

import ast
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from lpv_estimators import HMMLPVSequencer, SEDSRegressor, StableLPVRegressor
from lpv_estimators.datasets import load_lasa, make_lasa_sequence
from lpv_estimators.export import (
    MAX_BYTES, MAX_COMPONENTS, MAX_STATE, MAX_SUBTASKS, SCHEMA_VERSION, SequenceController,
    check_policy, from_dict, load_json, policy_velocity, save_json, to_dict,
)


def assert_controller_replays(controller, x0, dt, push, traj, subtasks, corrected, atol):
    """The numpy-only controller, stepped by hand, reproduces ``simulate``.

    Each step starts from ``simulate``'s state (the filter weights are the
    controller's own): near a hand-over the filter makes the closed loop
    locally expanding, so a free-running replay would amplify round-off.
    """
    for k, x in enumerate(x0):
        assert controller.reset(x) == subtasks[k, 0]
        steps, subs, corr = [], [], []
        for step in range(push.shape[1]):
            x = traj[k, step]
            subs.append(controller.subtask)
            steps.append(x + dt * controller.velocity(x, dt) + push[k, step])
            corr.append(controller.corrected)
        np.testing.assert_allclose(np.array(steps), traj[k, 1:], rtol=0, atol=atol)
        np.testing.assert_array_equal(subs, subtasks[k, :-1])
        np.testing.assert_array_equal(corr, corrected[k])


@pytest.fixture(scope="module")
def lasa():
    return load_lasa("Angle", subsample=10)


@pytest.fixture(scope="module")
def mixture_models(lasa):
    return {
        "lpv": StableLPVRegressor(n_components=4, random_state=0).fit(lasa.data, lasa.target),
        "lpv_known": StableLPVRegressor(n_components=3, attractor=[0.0, 0.0], warp=None,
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
    assert d["schema_version"] == SCHEMA_VERSION == 3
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


@pytest.mark.parametrize("name", sorted(
    p.stem for p in (Path(__file__).resolve().parents[1] / "lpv_estimators" / "policy").glob("*.py")))
def test_evaluator_imports_only_numpy(name):
    """The reference evaluator must stay portable: its folder ``policy/`` imports numpy,
    the standard library and its own modules (``from .x import``), nothing else."""
    source = Path(__file__).resolve().parents[1] / "lpv_estimators" / "policy" / f"{name}.py"
    tree = ast.parse(source.read_text())
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level in (0, 1), "no import from outside the folder"
            if node.level == 0:
                modules.add(node.module.split(".")[0])
    assert modules - {"numpy"} <= sys.stdlib_module_names, modules


def test_copied_evaluator_runs_alone(tmp_path, lasa):
    """The folder ``lpv_estimators/policy/`` copied under another name runs without the
    package (and without scikit-learn)."""
    import shutil
    import subprocess
    import sys

    package = Path(__file__).resolve().parents[1] / "lpv_estimators" / "policy"
    shutil.copytree(package, tmp_path / "lpv_policy", ignore=shutil.ignore_patterns("__pycache__"))
    model = StableLPVRegressor(n_components=2, warp=5, random_state=0).fit(
        lasa.data, lasa.target)
    (tmp_path / "policy.json").write_text(json.dumps(to_dict(model)))
    code = ("import json, sys; import lpv_policy as e; "
            "d = json.load(open('policy.json')); e.check_policy(d); "
            "print(repr(e.mixture_velocity(d['policy'], [1.0, 2.0]).tolist())); "
            "print('sklearn' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, check=True).stdout.split("\n")
    assert np.allclose(eval(out[0]), model.predict(np.array([[1.0, 2.0]]))[0], rtol=1e-12)
    assert out[1] == "False"


def test_sequencer_with_external_scheduling_round_trip():
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=25, random_state=0)
    X = np.hstack([seq.data, seq.time[:, None]])        # time as a scheduling parameter
    model = HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=10, random_state=0)
    model.fit(X, seq.target, sequence_ids=seq.sequence_ids)  # converges (6 iterations)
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
    from lpv_estimators.policy.lyapunov import LyapunovConstraint

    return float(LyapunovConstraint(np.shape(A)[-1]).margin(A).min())


@pytest.fixture(scope="module")
def cshape():
    return load_lasa("CShape", subsample=10)


@pytest.fixture(scope="module")
def learned_p_model(cshape):
    model = StableLPVRegressor(n_components=3, lyapunov="learned", warp=None, random_state=0)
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
    assert d["schema_version"] == 3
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
    model = StableLPVRegressor(n_components=3, lyapunov="identity", warp=None, random_state=0)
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
    d["policy"]["subtasks"][1]["weights"] = [1.0]   # a valid one-component mixture
    d["policy"]["subtasks"][1]["lyapunov_matrix"] = [[1.0, 0.0], [0.0, 100.0]]
    with pytest.raises(ValueError, match=r"policy\['subtasks'\]\[1\]\['A'\] violates"):
        from_dict(d)


def test_accepts_valid_non_identity_p(cshape):
    # A + A^T is indefinite, yet A^T P + P A >= eps P for P = diag(1, 16)
    model = StableLPVRegressor(n_components=1, lyapunov="identity", warp=None, random_state=0)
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
    for version in (0, 4, None, "2", True):
        with pytest.raises(ValueError, match="schema_version"):
            from_dict({**d, "schema_version": version})


def _learned_sequencer():
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=20, random_state=0)
    model = HMMLPVSequencer(n_subtasks=2, n_components=3, lyapunov="learned", random_state=0)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    return model, seq


def test_sequence_controller_with_learned_lyapunov():
    model, seq = _learned_sequencer()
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


# ------------------------------------------------- a policy file is untrusted input


@pytest.fixture(scope="module")
def small():
    """Exported dictionaries of three quick fits (the valid baselines of the tests below)."""
    lasa = load_lasa("Angle", subsample=20)
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=25, random_state=0)
    models = {  # every fit converges (16, 14, 53 and 15 iterations); the mixture format
        "lpv": StableLPVRegressor(n_components=2, max_iter=20, warp=None, random_state=0)
        .fit(lasa.data, lasa.target),
        "lpv_identity": StableLPVRegressor(n_components=2, lyapunov="identity", warp=None,
                                           max_iter=20, random_state=0)
        .fit(lasa.data, lasa.target),
        "seds": SEDSRegressor(n_components=2, max_iter=200, random_state=0)
        .fit(lasa.data, lasa.target),
        "hmm": HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=50, random_state=0)
        .fit(seq.data, seq.target, sequence_ids=seq.sequence_ids),
    }
    dicts = {name: _json_round_trip(to_dict(m)) for name, m in models.items()}
    for d in dicts.values():        # the baselines are valid: each test breaks one thing
        from_dict(_json_round_trip(d))
    SequenceController(_json_round_trip(dicts["hmm"]))
    return dicts


def _copy(small, name):
    return _json_round_trip(small[name])


def _get(d, path):
    for key in path:
        d = d[key]
    return d


def _set(d, path, value):
    _get(d, path[:-1])[path[-1]] = value


def _field(path):
    """The name the loader gives a field: policy['subtasks'][1]['A'], n_state, ..."""
    head, *rest = path
    return head + "".join(f"[{k!r}]" for k in rest)


def _rejected(d, *patterns):
    """from_dict raises ValueError (not KeyError, TypeError, ...) matching every pattern."""
    with pytest.raises(ValueError) as info:
        from_dict(d)
    for pattern in patterns:
        assert re.search(pattern, str(info.value)), str(info.value)
    return str(info.value)


def test_rejects_negative_eps_file(small, tmp_path):
    """The issue's file: eps=-10 and A = -I (diverges) loaded before."""
    d = _copy(small, "lpv")
    C = len(d["policy"]["weights"])
    d["hyperparameters"]["eps"] = -10
    d["policy"]["A"] = [(-np.eye(2)).tolist()] * C
    d["policy"]["lyapunov_matrix"] = np.eye(2).tolist()
    path = tmp_path / "forged.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=r"hyperparameters\['eps'\]"):
        load_json(path)
    with pytest.raises(ValueError, match=r"hyperparameters\['eps'\]"):
        load_json(path, as_dict=True)
    with pytest.raises(ValueError, match=r"hyperparameters\['eps'\]"):
        save_json(d, tmp_path / "never.json")
    assert not (tmp_path / "never.json").exists()
    # with a valid eps the same A's fail their certificate
    d["hyperparameters"]["eps"] = small["lpv"]["hyperparameters"]["eps"]
    _rejected(d, r"policy\['A'\] violates")
    # and the numpy-only controller refuses a sequence with eps <= 0
    h = _copy(small, "hmm")
    h["hyperparameters"]["eps"] = -10
    with pytest.raises(ValueError, match=r"hyperparameters\['eps'\]"):
        SequenceController(h)
    _rejected(h, r"hyperparameters\['eps'\]")


@pytest.mark.parametrize("weights, message", [
    ([-0.5, 1.5], "positive"),
    ([0.0, 1.0], "positive"),
    ([0.5, 0.4], "sum to 1"),
    ([0.5, 0.5 + 1e-6], "sum to 1"),
    ([0.5, float("nan")], "finite"),
])
@pytest.mark.parametrize("name, path", [
    ("lpv", ("policy", "weights")),
    ("seds", ("policy", "weights")),
    ("hmm", ("policy", "subtasks", 1, "weights")),
])
def test_rejects_bad_weights(small, name, path, weights, message):
    d = _copy(small, name)
    _set(d, path, weights)
    _rejected(d, re.escape(_field(path)), message)


@pytest.mark.parametrize("startprob, message", [
    ([1.2, -0.2], "non-negative"), ([0.5, 0.4], "sum to 1"), ([1.0], "shape")])
def test_rejects_bad_startprob(small, startprob, message):
    d = _copy(small, "hmm")
    d["policy"]["startprob"] = startprob
    _rejected(d, re.escape("policy['startprob']"), message)
    with pytest.raises(ValueError, match=re.escape("policy['startprob']")):
        SequenceController(d)


_ARRAY_FIELDS = [
    ("lpv", ("policy", "attractor")),
    ("lpv", ("policy", "A")),
    ("lpv", ("policy", "lyapunov_matrix")),
    ("lpv", ("policy", "means")),
    ("lpv", ("policy", "covariances")),
    ("lpv", ("policy", "noise_covariances")),
    ("lpv", ("policy", "inverse_covariances")),
    ("seds", ("policy", "joint_means")),
    ("seds", ("policy", "joint_covariances")),
    ("hmm", ("policy", "subtasks", 1, "A")),
    ("hmm", ("policy", "subtasks", 0, "means")),
    ("hmm", ("policy", "termination_means")),
    ("hmm", ("policy", "termination_covariances")),
    ("hmm", ("policy", "startprob")),
    ("hmm", ("policy", "transmat")),
]


def _first_row_holder(value):
    """The innermost list holding the first number, and its parent (or None)."""
    parent, row = None, value
    while isinstance(row[0], list):
        parent, row = row, row[0]
    return parent, row


@pytest.mark.parametrize("mutation", ["ragged", "longer", "too_deep", "too_shallow"])
@pytest.mark.parametrize("name, path", _ARRAY_FIELDS)
def test_rejects_wrong_shapes(small, name, path, mutation):
    d = _copy(small, name)
    value = _get(d, path)
    parent, row = _first_row_holder(value)
    if mutation == "ragged":
        row.pop()
    elif mutation == "longer":
        row.append(0.0)
    elif mutation == "too_deep":
        row[0] = [row[0]]
    elif parent is None:                       # too shallow, a vector: a number
        _set(d, path, row[0])
    else:                                      # too shallow: a row becomes a number
        parent[0] = row[0]
    _rejected(d, re.escape(_field(path)), r"shape \(")


def test_rejects_inconsistent_dimensions(small):
    # n_features_in must be n_state for scheduling 'state'
    d = _copy(small, "lpv")
    d["n_features_in"] = 3
    _rejected(d, "n_features_in")
    d = _copy(small, "lpv")
    d["n_features_in"] = 1                     # < n_state
    _rejected(d, "n_features_in")
    # an alpha dimension that the scheduling mode does not give
    d = _copy(small, "lpv")
    d["scheduling"] = "all_columns"            # hyperparameters say 'auto': alpha = state
    _rejected(d, "scheduling")
    d = _copy(small, "seds")
    d["scheduling"] = "extra_columns"          # SEDS is quasi-LPV
    _rejected(d, "scheduling")
    # one more component in every array but n_components says otherwise
    d = _copy(small, "lpv")
    for key, value in d["policy"].items():
        if key not in ("attractor", "lyapunov_matrix", "time_scale"):
            value.append(value[0])
    d["policy"]["weights"] = [1 / 3] * 3
    d["policy"]["weights"][0] = 1 - 2 / 3
    _rejected(d, "n_components")
    # output_1d for a two-dimensional state
    d = _copy(small, "lpv")
    d["output_1d"] = True
    _rejected(d, "output_1d")
    # subtasks against n_subtasks, feature names against n_features_in
    d = _copy(small, "hmm")
    d["hyperparameters"]["n_subtasks"] = 3
    _rejected(d, "n_subtasks")
    d = _copy(small, "lpv")
    d["feature_names_in"] = ["x"]
    _rejected(d, "feature_names_in")


_SPD_FIELDS = [
    ("lpv", ("policy", "covariances")),
    ("lpv", ("policy", "noise_covariances")),
    ("lpv", ("policy", "inverse_covariances")),
    ("seds", ("policy", "joint_covariances")),
    ("hmm", ("policy", "subtasks", 1, "covariances")),
    ("hmm", ("policy", "termination_covariances")),
]


@pytest.mark.parametrize("defect, message", [
    ("indefinite", "positive definite"), ("asymmetric", "symmetric")])
@pytest.mark.parametrize("name, path", _SPD_FIELDS)
def test_rejects_non_spd_covariance(small, name, path, defect, message):
    d = _copy(small, name)
    stack = np.asarray(_get(d, path))
    M = stack[0]
    if defect == "indefinite":
        w, V = np.linalg.eigh(M)
        stack[0] = (V * np.r_[-w[0], w[1:]]) @ V.T
        stack[0] = 0.5 * (stack[0] + stack[0].T)
    else:
        stack[0, 0, -1] += 1e-3 * np.abs(M).max()
    _set(d, path, stack.tolist())
    _rejected(d, re.escape(_field(path)), message)
    if name == "hmm":
        with pytest.raises(ValueError, match=message):
            SequenceController(d)


_TOP = ["schema", "schema_version", "estimator", "package_version", "n_state",
        "n_features_in", "scheduling", "output_1d", "hyperparameters", "fit_info", "policy"]
_FIT_INFO = ["stability_margin", "lower_bound", "n_iter", "converged"]
_BLOCK = ["attractor", "A", "weights", "means", "covariances", "lyapunov_matrix"]
_MISSING = (
    [("lpv", (k,)) for k in _TOP] + [("hmm", ("simulation",))]
    + [("lpv", ("fit_info", k)) for k in _FIT_INFO]
    + [("seds", ("fit_info", k)) for k in ("max_repair", "objective_value")]
    + [("lpv", ("policy", k)) for k in _BLOCK + ["noise_covariances", "inverse_covariances"]]
    + [("seds", ("policy", k)) for k in ("joint_means", "joint_covariances")]
    + [("hmm", ("policy", k)) for k in ("topology", "subtasks", "termination_means",
                                        "termination_covariances", "startprob", "transmat")]
    + [("hmm", ("policy", "subtasks", 1, k)) for k in _BLOCK + ["noise_covariances"]]
    + [("hmm", ("simulation", k)) for k in ("eps_corr", "min_rate", "switch_tol")]
    + [("lpv", ("hyperparameters", k)) for k in ("eps", "n_components", "random_state")]
    + [("hmm", ("hyperparameters", k)) for k in ("eps", "topology", "n_subtasks", "eps_corr")]
)


@pytest.mark.parametrize("name, path", _MISSING)
def test_missing_keys_raise_value_error(small, name, path):
    d = _copy(small, name)
    del _get(d, path[:-1])[path[-1]]
    _rejected(d, re.escape(path[-1]))
    if name == "hmm" and path[0] != "hyperparameters" or path[-1] == "eps":
        with pytest.raises(ValueError):
            SequenceController(d)


@pytest.mark.parametrize("name, path", [
    ("lpv", ()), ("lpv", ("fit_info",)), ("lpv", ("policy",)), ("seds", ("policy",)),
    ("hmm", ("policy",)), ("hmm", ("policy", "subtasks", 0)), ("hmm", ("simulation",)),
])
def test_rejects_unknown_keys(small, name, path):
    d = _copy(small, name)
    _get(d, path)["controller_gain"] = 1.0
    _rejected(d, "unknown", "controller_gain")
    d = _copy(small, name)
    if name != "hmm":
        d["simulation"] = small["hmm"]["simulation"]   # only sequences have one
        _rejected(d, "unknown", "simulation")


@pytest.mark.parametrize("name, path, value", [
    ("lpv", ("n_state",), "2"),
    ("lpv", ("n_state",), 2.0),
    ("lpv", ("n_state",), True),
    ("lpv", ("n_state",), 0),
    ("lpv", ("n_features_in",), 2.5),
    ("lpv", ("output_1d",), 0),
    ("lpv", ("output_1d",), "false"),
    ("lpv", ("scheduling",), 3),
    ("lpv", ("scheduling",), "time"),
    ("lpv", ("package_version",), 1),
    ("lpv", ("feature_names_in",), [1, 2]),
    ("lpv", ("hyperparameters",), [1, 2]),
    ("lpv", ("fit_info",), None),
    ("lpv", ("fit_info", "converged"), "yes"),
    ("lpv", ("fit_info", "n_iter"), 1.5),
    ("lpv", ("fit_info", "n_iter"), True),
    ("lpv", ("fit_info", "n_iter"), -1),
    ("lpv", ("fit_info", "lower_bound"), "-3"),
    ("lpv", ("fit_info", "stability_margin"), None),
    ("seds", ("fit_info", "max_repair"), -1.0),
    ("lpv", ("policy",), []),
    ("lpv", ("policy", "A"), "identity"),
    ("lpv", ("policy", "time_scale"), -1.0),
    ("lpv", ("policy", "time_scale"), "1"),
    ("hmm", ("policy", "topology"), 5),
    ("hmm", ("policy", "topology"), "tree"),
    ("hmm", ("policy", "subtasks"), {"0": {}}),
    ("hmm", ("policy", "subtasks", 0), [1.0]),
    ("hmm", ("simulation", "eps_corr"), "1"),
    ("hmm", ("simulation", "eps_corr"), 0.0),
    ("hmm", ("simulation", "switch_tol"), 1.0),
    ("hmm", ("simulation", "min_rate"), -0.1),
])
def test_rejects_wrong_types(small, name, path, value):
    d = _copy(small, name)
    _set(d, path, value)
    _rejected(d, re.escape(_field(path)))


@pytest.mark.parametrize("leaf", ["1.0", True, None, {"re": 1.0}])
def test_rejects_non_numbers_inside_arrays(small, leaf):
    d = _copy(small, "lpv")
    d["policy"]["A"][0][0][0] = leaf           # numpy would turn "1.0" and True into 1.0
    _rejected(d, re.escape("policy['A']"), "number")


@pytest.mark.parametrize("name, key, value, field", [
    ("lpv", "max_stretch", 2.0, "max_stretch"),
    ("lpv", "eps", True, r"hyperparameters\['eps'\]"),
    ("lpv", "eps", "0.05", r"hyperparameters\['eps'\]"),
    ("lpv", "n_components", "2", r"hyperparameters\['n_components'\]"),
    ("lpv", "n_components", 0, r"hyperparameters\['n_components'\]"),
    ("lpv", "lyapunov", "cubic", r"hyperparameters\['lyapunov'\]"),
    ("lpv", "tol", -1.0, r"hyperparameters\['tol'\]"),
    ("lpv", "random_state", True, r"hyperparameters\['random_state'\]"),
    ("lpv", "attractor", [0.0, 0.0, 0.0], r"hyperparameters\['attractor'\]"),
    ("lpv", "attractor", "origin", r"hyperparameters\['attractor'\]"),
    ("seds", "objective", "hinge", r"hyperparameters\['objective'\]"),
    ("hmm", "topology", "tree", r"hyperparameters\['topology'\]"),
    ("hmm", "eps_corr", -1.0, r"hyperparameters\['eps_corr'\]"),
])
def test_rejects_bad_hyperparameters(small, name, key, value, field):
    d = _copy(small, name)
    d["hyperparameters"][key] = value
    _rejected(d, field)


def test_hyperparameters_agree_with_the_policy(small):
    # a fixed attractor hyperparameter that is not the policy's attractor
    d = _copy(small, "lpv")
    d["hyperparameters"]["attractor"] = [1.0, 2.0]
    _rejected(d, re.escape("policy['attractor']"), "fixed")
    d["hyperparameters"]["attractor"] = list(d["policy"]["attractor"])
    from_dict(d)
    # eps_corr of the stabilizing input
    d = _copy(small, "hmm")
    d["simulation"]["eps_corr"] = 2 * d["simulation"]["eps_corr"]
    _rejected(d, re.escape("simulation['eps_corr']"))


def test_rejects_transmat_and_topology_mismatch(small):
    d = _copy(small, "hmm")
    d["policy"]["transmat"] = [[0.5, 0.5], [0.0, 1.0]]
    _rejected(d, re.escape("policy['transmat']"), "topology")
    with pytest.raises(ValueError, match="transmat"):
        SequenceController(d)
    # a consistent periodic block under a left-to-right estimator
    d = _copy(small, "hmm")
    assert d["hyperparameters"]["topology"] == "left-to-right"
    d["policy"]["topology"] = "periodic"
    d["policy"]["transmat"] = [[0.0, 1.0], [1.0, 0.0]]
    _rejected(d, re.escape("policy['topology']"))


def test_rejects_termination_means_off_the_attractors(small):
    d = _copy(small, "hmm")
    d["policy"]["termination_means"][0][0] += 1.0
    _rejected(d, re.escape("policy['termination_means']"), "attractors")
    with pytest.raises(ValueError, match="termination_means"):
        SequenceController(d)


def test_rejects_forged_certificate_in_the_controller(small):
    d = _copy(small, "hmm")
    A = d["policy"]["subtasks"][1]["A"]
    A[0] = (-np.asarray(A[0])).tolist()
    with pytest.raises(ValueError, match=r"policy\['subtasks'\]\[1\]\['A'\] violates"):
        SequenceController(d)
    _rejected(d, r"policy\['subtasks'\]\[1\]\['A'\] violates")


def test_rejects_json_constants_and_repeated_keys(small, tmp_path):
    text = json.dumps(small["lpv"])
    path = tmp_path / "nan.json"
    path.write_text(text.replace('"lower_bound": ', '"lower_bound": NaN, "x": ', 1))
    with pytest.raises(ValueError, match="NaN"):
        load_json(path)
    path.write_text(text.replace('"n_state": ', '"n_state": 3, "n_state": ', 1))
    with pytest.raises(ValueError, match="repeats the key 'n_state'"):
        load_json(path)
    path.write_bytes(b'{"schema": "\xff"}')
    with pytest.raises(ValueError, match="UTF-8"):
        load_json(path)
    path.write_text(text[:-10])
    with pytest.raises(ValueError, match="not valid JSON"):
        load_json(path)


def test_oversize_file_is_rejected_unread(small, tmp_path, monkeypatch):
    path = save_json(small["lpv"], tmp_path / "policy.json")
    size = path.stat().st_size
    assert load_json(path, max_bytes=size, as_dict=True) == small["lpv"]
    with pytest.raises(ValueError, match="max_bytes"):
        load_json(path, max_bytes=size - 1)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="max_bytes"):
            load_json(path, max_bytes=bad)
    # a file over the default limit (sparse: nothing is written or read)
    big = tmp_path / "big.json"
    with big.open("wb") as f:
        f.truncate(MAX_BYTES + 1)
    from lpv_estimators.export import jsonio

    def no_parsing(*args, **kwargs):
        raise AssertionError("an oversize file must be rejected before it is parsed")

    monkeypatch.setattr(jsonio.json, "loads", no_parsing)
    monkeypatch.setattr(jsonio.json, "load", no_parsing)
    with pytest.raises(ValueError, match="max_bytes"):
        load_json(big)


def test_many_matrices_fail_fast(small, tmp_path):
    """The issue's 5 MB file of 200,000 matrices took 18 s to fail."""
    K = 200_000
    minus_identity = [[-1.0, 0.0], [0.0, -1.0]]
    d = _copy(small, "lpv")
    d["policy"]["A"] = [minus_identity] * K           # cheap: one list, K references
    # (how fast this fails is measured in the benchmarks, not asserted here: the
    # size limits below fire before any nested list is converted to an array)
    _rejected(d, re.escape("policy['A']"), "shape")
    # every array with K components: the size limit fires before any conversion
    for key, value in d["policy"].items():
        if key not in ("attractor", "lyapunov_matrix", "time_scale", "weights"):
            d["policy"][key] = [value[0]] * K
    d["policy"]["weights"] = [1.0 / K] * K
    _rejected(d, re.escape("policy['weights']"), f"{K} components", str(MAX_COMPONENTS))
    # the same through a file of about 5 MB (built as text, without json.dumps of K items)
    e = _copy(small, "lpv")
    e["policy"]["A"] = "@A@"
    text = json.dumps(e).replace('"@A@"', "[" + ", ".join([json.dumps(minus_identity)] * K)
                                 + "]")
    path = tmp_path / "many.json"
    path.write_text(text)
    assert path.stat().st_size > 5_000_000
    with pytest.raises(ValueError, match=re.escape("policy['A']")):
        load_json(path)


def test_sizes_are_limited_before_conversion(small):
    d = _copy(small, "lpv")
    d["n_state"] = MAX_STATE + 1
    _rejected(d, "n_state", str(MAX_STATE))
    d = _copy(small, "hmm")
    d["policy"]["subtasks"] = d["policy"]["subtasks"] * (MAX_SUBTASKS // 2 + 1)
    _rejected(d, re.escape("policy['subtasks']"), str(MAX_SUBTASKS))


def test_deep_nesting_is_a_value_error(small, tmp_path):
    depth = 100_000
    e = _copy(small, "lpv")
    e["policy"]["A"] = "@A@"
    path = tmp_path / "deep.json"
    path.write_text(json.dumps(e).replace('"@A@"', "[" * depth + "]" * depth))
    with pytest.raises(ValueError, match="nested too deeply"):
        load_json(path)
    # the same nesting already in memory: the field is named, nothing recurses
    nested = 1.0
    for _ in range(depth):
        nested = [nested]
    d = _copy(small, "lpv")
    d["policy"]["A"] = nested
    _rejected(d, re.escape("policy['A']"), "shape")
    d = _copy(small, "lpv")
    d["hyperparameters"]["attractor"] = nested
    _rejected(d, re.escape("hyperparameters['attractor']"))


def test_policy_velocity_rejects_wrong_feature_count(small):
    d = _copy(small, "lpv")
    X = np.zeros((4, 2))
    assert policy_velocity(d, X).shape == (4, 2)
    for bad in (np.zeros((4, 3)), np.zeros((4, 1)), np.zeros(3), np.zeros((2, 2, 2))):
        with pytest.raises(ValueError, match="n_features_in = 2"):
            policy_velocity(d, bad)
    with pytest.raises(ValueError, match="NaN"):
        policy_velocity(d, [[np.nan, 0.0]])
    d["policy"]["weights"] = [-0.5, 1.5]
    with pytest.raises(ValueError, match="weights"):
        policy_velocity(d, X)


def test_sequence_controller_validates_its_input(small):
    for mutate in (lambda d: d["policy"].pop("startprob"),
                   lambda d: d["simulation"].update(extra=1.0),
                   lambda d: d["policy"]["subtasks"][0].update(A=[[1.0]]),
                   lambda d: d.update(n_state="2")):
        d = _copy(small, "hmm")
        mutate(d)
        with pytest.raises(ValueError):
            SequenceController(d)
    controller = SequenceController(_copy(small, "hmm"))
    with pytest.raises(ValueError, match="switch_tol"):
        SequenceController(_copy(small, "hmm"), switch_tol=1.5)
    with pytest.raises(ValueError, match="x0"):
        controller.reset(np.zeros(3))
    x0 = np.asarray(small["hmm"]["policy"]["subtasks"][0]["attractor"]) + 1.0
    controller.reset(x0)
    with pytest.raises(ValueError, match="shape"):
        controller.velocity(np.zeros(3), 0.01)
    with pytest.raises(ValueError, match="dt"):
        controller.velocity(x0, -0.01)


def test_version_1_file_without_lyapunov_hyperparameter(small):
    # version-1 files predate the 'lyapunov' hyperparameter: it is read as
    # "identity", the meaning of version 1 (P = I), not as today's default
    assert StableLPVRegressor().lyapunov != "identity"
    d = _as_version_1(small["lpv_identity"])
    del d["hyperparameters"]["lyapunov"]
    copy = from_dict(d)
    assert copy.lyapunov == "identity"
    np.testing.assert_array_equal(copy.lyapunov_matrix_, np.eye(2))
    # any other missing hyperparameter is an error, also in version 1
    del d["hyperparameters"]["tol"]
    _rejected(d, re.escape("hyperparameters['tol']"), "missing")


def test_the_evaluator_and_from_dict_apply_one_certificate_rule(learned_p_model):
    """One check (``policy.lyapunov.check_certificate``) for fits, ``from_dict`` and the
    numpy-only ``check_policy``: a file just below its eps is refused by both, one just above
    it loads in both."""
    margin = learned_p_model.stability_margin_
    for factor, ok in ((1 + 1e-10, False), (1 - 1e-10, True)):
        d = _json_round_trip(to_dict(learned_p_model))
        d["hyperparameters"]["eps"] = margin * factor
        if ok:
            check_policy(d)
            assert from_dict(d).stability_margin_ == pytest.approx(margin, rel=1e-12)
        else:
            for read in (check_policy, from_dict):
                with pytest.raises(ValueError, match=r"policy\['A'\] violates"):
                    read(d)
