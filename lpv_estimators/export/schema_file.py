"""The policy file format as a JSON Schema document (draft 2020-12).

A controller outside Python validates a policy file with any standard JSON
Schema validator against ``policy.schema.json``, shipped in this package
(``python -m lpv_estimators.export`` prints it). The document is
built here from the constants and key lists of
:mod:`lpv_estimators.policy.schema`, the reader's own, so the two cannot
disagree on a key, a readable version or a size limit; a test keeps the
shipped file equal to :func:`json_schema`.

JSON Schema states the structure: every key (required and optional, no
unknown ones), every type (a number is never a bool or a string, also inside
arrays), the nesting depth of every array, the allowed strings and versions,
the signs and open intervals of scalars, and the size limits. What it cannot
state is left to :func:`~lpv_estimators.policy.schema.check_policy` (numpy
only) and :func:`~lpv_estimators.export.from_dict`: shapes relative to each
other (``n``, ``C``, ``m``, ``S``), symmetry and definiteness, sums to 1,
the topology's ``transmat``, the attractors' equalities and the stability
certificate. A file the reader accepts is valid under the schema; one the
schema rejects, the reader rejects too. (JSON Schema's ``"integer"`` is any
number with no fractional part: ``7.0`` passes it, the reader wants ``7``.)

Examples
--------
>>> from lpv_estimators.export import json_schema
>>> schema = json_schema()
>>> schema["$schema"]
'https://json-schema.org/draft/2020-12/schema'
>>> schema["properties"]["schema_version"]["enum"]
[1, 2, 3]
"""

import copy
import json
from importlib import resources

from ..policy.schema import (
    MAX_COMPONENTS, MAX_FEATURES, MAX_STATE, MAX_SUBTASKS, MAX_WARP_STEPS, READABLE_VERSIONS,
    POSE_ESTIMATORS, SCHEMA, SEQUENCE_ESTIMATORS, _ESTIMATORS, _SCHEDULING, _TOPOLOGIES,
    _block_arrays, _fit_info_keys,
)

__all__ = ["SCHEMA_FILE", "document", "json_schema", "load_json_schema"]

#: The shipped document's file name, inside ``lpv_estimators/export``.
SCHEMA_FILE = "policy.schema.json"
_ID = "urn:lpv-estimators:policy"

_NUMBER = {"type": "number"}
_POSITIVE = {"type": "number", "exclusiveMinimum": 0}
_NON_NEGATIVE = {"type": "number", "minimum": 0}


def _array(items, low, high):
    return {"type": "array", "items": items, "minItems": low, "maxItems": high}


# the nested arrays of a block: a vector of a state, scheduling or joint dimension (n,
# m <= MAX_FEATURES, 2 n), a square matrix of such a dimension, ``rows`` of such vectors,
# one per component (``means``, ``joint_means``), a stack of C square matrices
_LONGEST = max(MAX_FEATURES, 2 * MAX_STATE)
_DEFS = {
    "vector": _array(_NUMBER, 1, _LONGEST),
    "matrix": _array({"$ref": "#/$defs/vector"}, 1, _LONGEST),
    "rows": _array({"$ref": "#/$defs/vector"}, 1, MAX_COMPONENTS),
    "stack": _array({"$ref": "#/$defs/matrix"}, 1, MAX_COMPONENTS),
    "weights": _array(_POSITIVE, 1, MAX_COMPONENTS),
    "warp": {
        "type": "object",
        "description": "Phi = psi_K o ... o psi_1, psi_j(y) = y + exp(-rho_j^2 |y - c_j|^2) "
                       "v_j, with rho_j |v_j| < exp(1/2) / sqrt(2)",
        "properties": {
            "centers": _array({"$ref": "#/$defs/vector"}, 0, MAX_WARP_STEPS),
            "widths": _array(_POSITIVE, 0, MAX_WARP_STEPS),
            "displacements": _array({"$ref": "#/$defs/vector"}, 0, MAX_WARP_STEPS),
        },
        "required": ["centers", "widths", "displacements"],
        "additionalProperties": False,
    },
}
# every key a block may have (a key the reader adds and this map lacks fails the build)
_BLOCK_FIELDS = {
    key: {"$ref": f"#/$defs/{kind}"} for key, kind in {
        "attractor": "vector", "A": "stack", "lyapunov_matrix": "matrix",
        "weights": "weights", "means": "rows", "covariances": "stack",
        "noise_covariances": "stack", "inverse_covariances": "stack", "joint_means": "rows",
        "joint_covariances": "stack", "warp": "warp"}.items()
}
_BLOCK_FIELDS["time_scale"] = _POSITIVE


def _block(estimator, version, *, warp=True):
    """A mixture block of ``estimator`` in ``version`` (:func:`_block_arrays`' keys)."""
    required, optional = _block_arrays(estimator, version)
    optional = [key for key in optional if warp or key != "warp"]
    properties = {key: _BLOCK_FIELDS[key] for key in required + optional}
    return {"type": "object", "properties": properties, "required": required,
            "additionalProperties": False}


def _sequence(version):
    block = _block("HMMLPVSequencer", version)
    return {
        "type": "object",
        "properties": {
            "topology": {"enum": list(_TOPOLOGIES)},
            "subtasks": _array(block, 1, MAX_SUBTASKS),
            "termination_means": {"$ref": "#/$defs/matrix"},
            "termination_covariances": _array({"$ref": "#/$defs/matrix"}, 1, MAX_SUBTASKS),
            "startprob": _array(_NON_NEGATIVE, 1, MAX_SUBTASKS),
            "transmat": _array(_array(_NON_NEGATIVE, 1, MAX_SUBTASKS), 1, MAX_SUBTASKS),
        },
        "required": ["topology", "subtasks", "termination_means", "termination_covariances",
                     "startprob", "transmat"],
        "additionalProperties": False,
    }


def _pose(version):
    return {
        "type": "object",
        "properties": {
            "goal_quaternion": _array(_NUMBER, 4, 4),
            "position": _block("StableLPVRegressor", version),
            "orientation": _block("StableLPVRegressor", version, warp=False),
        },
        "required": ["goal_quaternion", "position", "orientation"],
        "additionalProperties": False,
    }


def _pose_sequence(version):
    sequence = _sequence(version)
    properties = dict(sequence["properties"])
    del properties["subtasks"]
    properties.update(
        positions=_array(_block("StableLPVRegressor", version, warp=False), 1, MAX_SUBTASKS),
        goal_quaternions=_array(_array(_NUMBER, 4, 4), 1, MAX_SUBTASKS),
        orientations=_array(_block("StableLPVRegressor", version, warp=False), 1,
                            MAX_SUBTASKS),
        orientation_termination_precisions=_array({"$ref": "#/$defs/matrix"}, 1,
                                                  MAX_SUBTASKS))
    return {"type": "object", "properties": properties, "required": list(properties),
            "additionalProperties": False}


def _fit_info(estimator):
    types = {"n_iter": {"type": "integer", "minimum": 0}, "converged": {"type": "boolean"},
             "max_repair": _NON_NEGATIVE}
    keys = _fit_info_keys(estimator)
    return {"type": "object", "properties": {key: types.get(key, _NUMBER) for key in keys},
            "required": keys, "additionalProperties": False}


def _estimator_rules(estimator, versions, defs):
    """What the top level must hold for ``estimator``, one rule per readable version;
    the blocks they name are added to ``defs``."""
    sequence = estimator in SEQUENCE_ESTIMATORS
    pose = estimator in POSE_ESTIMATORS
    defs[f"fit_info_{estimator}"] = _fit_info(estimator)
    common = {
        "scheduling": {"enum": list(_SCHEDULING[estimator])},
        "fit_info": {"$ref": f"#/$defs/fit_info_{estimator}"},
    }
    if pose:  # a pose [p, q]: 7 columns, twists of 6
        common.update(n_state={"const": 7}, n_features_in={"const": 7},
                      output_1d={"const": False})
    kinds = {"HMMLPVSequencer": ("sequence", _sequence), "PoseLPVRegressor": ("pose", _pose),
             "PoseHMMSequencer": ("pose_sequence", _pose_sequence)}
    prefix, make = kinds.get(estimator, (estimator, lambda v: _block(estimator, v)))
    rules = []
    for version in versions:
        name = f"{prefix}_v{version}"
        defs[name] = make(version)
        rules.append({"if": {"properties": {"estimator": {"const": estimator},
                                            "schema_version": {"const": version}}},
                      "then": {"properties": {**common, "policy": {"$ref": f"#/$defs/{name}"}},
                               **({"required": ["simulation"]} if sequence else
                                  {"not": {"required": ["simulation"]}})}})
    return rules


def json_schema():
    """The JSON Schema (draft 2020-12) of an exported policy, as a new dict.

    Returns
    -------
    dict
        The document shipped as ``policy.schema.json``.
    """
    rules, defs = [], dict(_DEFS)
    for estimator in _ESTIMATORS:
        versions = [3] if estimator in POSE_ESTIMATORS else list(READABLE_VERSIONS)
        rules += _estimator_rules(estimator, versions, defs)
    # a 1-D target has one state dimension
    rules.append({"if": {"properties": {"output_1d": {"const": True}}, "required": ["output_1d"]},
                  "then": {"properties": {"n_state": {"const": 1}}}})
    # a pose policy is written in version 3 only
    rules.append({"if": {"properties": {"estimator": {"enum": list(POSE_ESTIMATORS)}}},
                  "then": {"properties": {"schema_version": {"const": 3}}}})
    return copy.deepcopy({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": _ID,
        "title": "lpv-estimators policy",
        "description": "A stable motion policy exported by lpv_estimators.export.to_dict "
                       "(docs/export.rst). The structure only: shapes relative to each "
                       "other, definiteness, sums and the stability certificate are "
                       "checked by the package's reader.",
        "type": "object",
        "properties": {
            "schema": {"const": SCHEMA},
            "schema_version": {"enum": list(READABLE_VERSIONS)},
            "estimator": {"enum": list(_ESTIMATORS)},
            "package_version": {"type": "string"},
            "n_state": {"type": "integer", "minimum": 1, "maximum": MAX_STATE},
            "n_features_in": {"type": "integer", "minimum": 1, "maximum": MAX_FEATURES},
            "scheduling": {"enum": sorted({m for modes in _SCHEDULING.values()
                                           for m in modes})},
            "output_1d": {"type": "boolean"},
            "feature_names_in": _array({"type": "string"}, 1, MAX_FEATURES),
            "hyperparameters": {"type": "object", "properties": {"eps": _POSITIVE},
                                "required": ["eps"]},
            "fit_info": {"type": "object"},
            "policy": {"type": "object"},
            "simulation": {
                "type": "object",
                "properties": {"eps_corr": _POSITIVE, "min_rate": _NON_NEGATIVE,
                               "switch_tol": {"type": "number", "exclusiveMinimum": 0,
                                              "exclusiveMaximum": 1}},
                "required": ["eps_corr", "min_rate", "switch_tol"],
                "additionalProperties": False,
            },
        },
        "required": ["schema", "schema_version", "estimator", "package_version", "n_state",
                     "n_features_in", "scheduling", "output_1d", "hyperparameters",
                     "fit_info", "policy"],
        "additionalProperties": False,
        "allOf": rules,
        "$defs": defs,
    })


def load_json_schema():
    """The shipped ``policy.schema.json``, parsed.

    Returns
    -------
    dict
        Equal to :func:`json_schema` (a test keeps it so).
    """
    return json.loads(resources.files(__package__).joinpath(SCHEMA_FILE).read_text("utf-8"))


def document():
    """The shipped file's text: :func:`json_schema`, indented, one trailing newline.

    Returns
    -------
    str
    """
    return json.dumps(json_schema(), indent=2) + "\n"

