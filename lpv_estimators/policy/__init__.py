"""What a fitted model evaluates, in numpy and the standard library only.

The estimators' fitted ``policy_`` objects (``fitted``: eq. 6 and the
termination of eq. 14; ``warped``: the warp around eq. 6; ``pose`` and
``pose_sequence``: pose policies), their rollouts (``rollout``;
``sequence_rollout``: eq. 15-19) and the Lyapunov constraint objects
(``lyapunov``) live here, beside the schema of exported policies (``schema``:
its constants and limits, and their validation) and its reference evaluator
(``evaluator``, ``pose_controller``), whose public names this package
re-exports. Nothing here imports scikit-learn or scipy, nor the rest of the
package: a controller copies this folder under a name of its own (see
:doc:`/api`, "The numpy-only evaluator").
"""

from .evaluator import SequenceController, lyapunov_matrix, mixture_velocity, scheduling_vector
from .lyapunov import whitened_margins
from .pose_controller import PoseSequenceController
from .schema import (
    MAX_ALPHA, MAX_COMPONENTS, MAX_FEATURES, MAX_NUMBERS, MAX_STATE, MAX_SUBTASKS,
    MAX_WARP_STEPS, READABLE_VERSIONS, SCHEMA, SCHEMA_VERSION, check_policy, check_schema,
)
from .sequence import transition_matrix

__all__ = [
    "MAX_ALPHA", "MAX_COMPONENTS", "MAX_FEATURES", "MAX_NUMBERS", "MAX_STATE", "MAX_SUBTASKS",
    "MAX_WARP_STEPS", "PoseSequenceController", "READABLE_VERSIONS", "SCHEMA", "SCHEMA_VERSION",
    "SequenceController",
    "check_policy", "check_schema", "lyapunov_matrix", "mixture_velocity", "scheduling_vector",
    "transition_matrix", "whitened_margins",
]
