"""The shipped JSON Schema of policy files against the package's own reader."""

import functools
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from lpv_estimators import (
    HMMLPVSequencer, PoseHMMSequencer, PoseLPVRegressor, SEDSRegressor, StableLPVRegressor,
    pose_velocities,
)
from lpv_estimators.datasets import load_lasa, make_lasa_pose_sequence, make_lasa_sequence
from lpv_estimators.export import check_policy, from_dict, json_schema, load_json_schema, to_dict
from lpv_estimators.export.schema_file import document

from .test_export import _as_version_1, _get, _json_round_trip, _set

jsonschema = pytest.importorskip("jsonschema")
pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")


def _pose_fit():
    """A pose policy on a LASA shape in the plane z = 0, turning to its goal orientation."""
    lasa = load_lasa("Angle", subsample=20)
    X, ids = [], []
    for k in np.unique(lasa.sequence_ids):
        p = lasa.data[lasa.sequence_ids == k] / 100.0
        s = np.linspace(1.0, 0.0, len(p))[:, None]
        q = (Rotation.from_rotvec([0.2, 0.1, 0.3])
             * Rotation.from_rotvec(s * [0.6, -0.4, 0.9 + 0.1 * k])).as_quat()
        X.append(np.hstack([p, np.zeros((len(p), 1)), q]))
        ids.append(np.full(len(p), k))
    X, ids = np.vstack(X), np.concatenate(ids)
    y = pose_velocities(X, lasa.dt * 20, ids)
    return PoseLPVRegressor(n_components=2, random_state=0).fit(X, y, ids)


@pytest.fixture(scope="module")
def policies():
    """Exported dictionaries of every estimator and policy kind (each valid for the reader)."""
    lasa = load_lasa("Angle", subsample=20)
    X, y, ids = lasa.data, lasa.target, lasa.sequence_ids
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=25, random_state=0)
    periodic = make_lasa_sequence(["Angle", "CShape"], periodic=True, subsample=25,
                                  random_state=0)
    extra = np.hstack([X, X[:, :1] ** 2 / 100.0])
    pose_seq = make_lasa_pose_sequence(["Angle", "CShape"], subsample=25, random_state=0)
    models = {
        "lpv": StableLPVRegressor(n_components=2, warp=None, random_state=0).fit(X, y),
        "lpv_identity": StableLPVRegressor(n_components=2, lyapunov="identity", warp=None,
                                           random_state=0).fit(X, y),
        "lpv_warped": StableLPVRegressor(n_components=2, warp=3, random_state=0)
        .fit(X, y, sequence_ids=ids),
        "lpv_extra_columns": StableLPVRegressor(n_components=2, scheduling="auto",
                                                warp=None, random_state=0).fit(extra, y),
        "lpv_1d": StableLPVRegressor(n_components=2, warp=None, random_state=0)
        .fit(X[:, :1], y[:, 0]),
        "seds": SEDSRegressor(n_components=2, max_iter=100, random_state=0).fit(X, y),
        "hmm": HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=30, random_state=0)
        .fit(seq.data, seq.target, sequence_ids=seq.sequence_ids),
        "hmm_periodic": HMMLPVSequencer(n_subtasks=2, n_components=2, topology="periodic",
                                        max_iter=30, random_state=0)
        .fit(periodic.data, periodic.target, sequence_ids=periodic.sequence_ids),
        "pose": _pose_fit(),
        "pose_sequence": PoseHMMSequencer(n_subtasks=2, n_components=2, max_iter=20,
                                          random_state=0)
        .fit(pose_seq.data, pose_seq.target, sequence_ids=pose_seq.sequence_ids),
    }
    dicts = {name: _json_round_trip(to_dict(m)) for name, m in models.items()}
    dicts["lpv_version_1"] = _as_version_1(dicts["lpv_identity"])
    dicts["hmm_version_1"] = _as_version_1(dicts["hmm"])
    for d in dicts.values():
        from_dict(d)
    return dicts


@functools.lru_cache(maxsize=1)
def _validator():
    return jsonschema.Draft202012Validator(load_json_schema())


@pytest.fixture(scope="module")
def validator():
    return _validator()


def _accepted_by_reader(d, certificate=True):
    try:
        check_policy(d, certificate=certificate)
    except ValueError:
        return False
    return True


def test_the_document_is_a_draft_2020_12_schema():
    jsonschema.Draft202012Validator.check_schema(load_json_schema())


def test_the_shipped_file_is_the_generated_document():
    """``policy.schema.json`` is what ``json_schema()`` builds from the reader's constants
    (regenerate it with ``python -m lpv_estimators.export > policy.schema.json``)."""
    from importlib import resources
    shipped = resources.files("lpv_estimators.export").joinpath("policy.schema.json")
    assert shipped.read_text("utf-8") == document()
    assert load_json_schema() == json_schema()
    printed = subprocess.run([sys.executable, "-W", "error", "-m", "lpv_estimators.export"],
                             capture_output=True, text=True, check=True)
    assert printed.stdout == document() and not printed.stderr


def test_every_exported_policy_is_valid(policies, validator):
    for name, d in policies.items():
        errors = [e.message for e in validator.iter_errors(d)]
        assert not errors, (name, errors[:3])


@pytest.mark.parametrize("path, value", [
    (("schema_version",), 4),
    (("schema_version",), True),
    (("estimator",), "GaussianMixture"),
    (("n_state",), 1.5),
    (("n_state",), 0),
    (("output_1d",), 1),
    (("hyperparameters", "eps"), 0.0),
    (("hyperparameters", "eps"), "1e-3"),
    (("fit_info", "n_iter"), -1),
    (("fit_info", "converged"), "yes"),
    (("policy", "weights"), [0.5, -0.5]),
    (("policy", "A", 0, 0, 0), True),
    (("policy", "A", 0, 0, 0), None),
    (("policy", "A", 0, 0), 1.0),
    (("policy", "time_scale"), 0.0),
    (("scheduling",), "everything"),
])
def test_structural_faults_are_rejected_by_both(policies, validator, path, value):
    d = _json_round_trip(policies["lpv"])
    _set(d, path, value)
    assert not validator.is_valid(d)
    assert not _accepted_by_reader(d)


@pytest.mark.parametrize("name, fault", [
    ("hmm", lambda d: d.pop("simulation")),
    ("lpv", lambda d: d.update(simulation={"eps_corr": 1.0, "min_rate": 0.0,
                                           "switch_tol": 0.1})),
    ("hmm", lambda d: d["simulation"].update(switch_tol=1.0)),
    ("hmm", lambda d: d["policy"].update(topology="star")),
    ("lpv_warped", lambda d: d["policy"]["warp"]["widths"].__setitem__(0, -1.0)),
    ("lpv_version_1", lambda d: d["policy"].update(warp=d["policy"].get("warp", {}))),
    ("seds", lambda d: d["policy"].pop("joint_means")),
    ("pose", lambda d: d.update(schema_version=2)),
    ("pose", lambda d: d["policy"]["orientation"].update(
        warp={"centers": [], "widths": [], "displacements": []})),
    ("pose", lambda d: d["policy"].update(goal_quaternion=[0.0, 0.0, 1.0])),
    ("pose_sequence", lambda d: d.pop("simulation")),
    ("pose_sequence", lambda d: d.update(schema_version=2)),
    ("pose_sequence", lambda d: d["policy"]["goal_quaternions"][1].pop()),
    ("pose_sequence", lambda d: d["policy"].pop("orientation_termination_precisions")),
    ("pose_sequence", lambda d: d["policy"]["orientations"][0].update(
        warp={"centers": [], "widths": [], "displacements": []})),
    ("pose_sequence", lambda d: d["policy"]["positions"][1].update(
        warp={"centers": [], "widths": [], "displacements": []})),
    ("pose_sequence", lambda d: d["policy"].update(topology="star")),
])
def test_faults_of_each_estimator_are_rejected_by_both(policies, validator, name, fault):
    d = _json_round_trip(policies[name])
    fault(d)
    assert not validator.is_valid(d)
    assert not _accepted_by_reader(d)


@pytest.mark.parametrize("name", ["lpv", "seds", "hmm"])
def test_a_policy_of_many_components_is_valid(policies, name):
    """Every component repeated 125 times (C = 250: more components than a state or
    scheduling dimension may have): still one the reader accepts, and valid."""
    d = _json_round_trip(policies[name])
    for block in d["policy"].get("subtasks", [d["policy"]]):
        C = len(block["weights"])
        for key, value in block.items():
            if key in ("warp", "lyapunov_matrix", "attractor", "time_scale"):
                continue
            block[key] = [item for item in value for _ in range(125)]
        block["weights"] = [1.0 / (125 * C)] * (125 * C)
    d["hyperparameters"]["n_components"] = 125 * len(policies[name]["policy"].get(
        "subtasks", [policies[name]["policy"]])[0]["weights"])
    assert _accepted_by_reader(d)
    assert _validator().is_valid(d), next(iter(_validator().iter_errors(d))).message


def _paths(node, prefix=()):
    """Every path (keys and list indices) into a JSON document, the root excepted."""
    items = (node.items() if isinstance(node, dict)
             else enumerate(node) if isinstance(node, list) else ())
    for key, child in items:
        yield prefix + (key,)
        yield from _paths(child, prefix + (key,))


_NAMES = ["lpv", "lpv_warped", "lpv_1d", "seds", "hmm", "hmm_periodic", "pose",
          "lpv_version_1"]
_TYPE_FAULTS = ["delete", "unknown key", "string", "bool", "null", "object", "wrap"]


def _mutated(d, path, fault):
    d = _json_round_trip(d)
    parent, key = _get(d, path[:-1]), path[-1]
    if fault == "delete":
        if isinstance(parent, list):  # a shape, not a type: the reader's business
            return None
        del parent[key]
    elif fault == "unknown key":
        target = parent[key]
        if not isinstance(target, dict):
            return None
        target["unexpected"] = 1.0
    else:
        parent[key] = {"string": "1.0", "bool": True, "null": None, "object": {},
                       "wrap": [parent[key]]}[fault]
    return d


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_schema_and_reader_agree_on_type_faults(policies, data):
    """A key deleted or added, or a value replaced by one of another JSON type or wrapped in
    a list, anywhere: the schema and the numpy reader's structural checks accept or reject
    the file alike (a deleted ``time_scale`` may break the certificate, which is the
    reader's; the hyperparameters but ``eps`` are :func:`from_dict`'s)."""
    name = data.draw(st.sampled_from(_NAMES))
    paths = list(_paths(policies[name]))
    path = paths[data.draw(st.integers(0, len(paths) - 1))]
    d = _mutated(policies[name], path, data.draw(st.sampled_from(_TYPE_FAULTS)))
    if d is None:
        return
    assert _validator().is_valid(d) == _accepted_by_reader(d, certificate=False), path


@settings(max_examples=100, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_file_the_reader_accepts_is_valid(policies, data):
    """Any number of the file scaled or negated: where the reader (shapes, definiteness,
    sums, certificate) still accepts it, the schema does (it is never stricter)."""
    name = data.draw(st.sampled_from(_NAMES))
    d = _json_round_trip(policies[name])
    numbers = [p for p in _paths(d) if isinstance(_get(d, p), float)]
    path = numbers[data.draw(st.integers(0, len(numbers) - 1))]
    factor = data.draw(st.sampled_from([-1.0, 0.0, 0.5, 2.0, 1e6]))
    _set(d, path, _get(d, path) * factor)
    if _accepted_by_reader(d):
        assert _validator().is_valid(d), path
