"""The pieces of a segmentation, and the segmentation under a pose sequence model."""

import numpy as np

from ..hmm import passes
from ..hmm.em import emission_logs, log_start
from ..lpv.em import LPVParams
from .orientation import orientation_log_likelihood

__all__ = ["pose_labels", "subtask_pieces"]


def pose_labels(policy, orientation_models, scheduling, data):
    """The Viterbi segmentation under the pose model, shape (n_samples,).

    Emissions: the position subtasks' full emission (as Baum-Welch's) plus each
    orientation system's ``log P(omega | p, q)`` in its own chart
    (:func:`~lpv_estimators.pose.orientation.orientation_log_likelihood`);
    transitions: the pose termination.
    """
    positions, quaternions, Y, starts = data
    params = [LPVParams.from_policy(p) for p in policy.position.subtasks]
    log_b = emission_logs(positions, positions, Y[:, :3], params)[0]
    for s, (subtask, model) in enumerate(zip(policy.subtasks, orientation_models)):
        log_b[:, s] += orientation_log_likelihood(model, subtask.goal_quaternion, scheduling,
                                                  positions, quaternions, Y[:, 3:])
    log_end, log_stay = policy.termination(positions, quaternions)
    logs = passes.sequence_logs(log_b, log_end, log_stay, starts, policy.topology)
    return passes.viterbi_labels(log_start(policy.position.startprob), logs, policy.topology)


def subtask_pieces(labels, starts):
    """Each sample's piece (a run of one subtask within a demonstration) and its hand-overs.

    Returns
    -------
    piece : ndarray of shape (n,) of int
        Piece index of every sample, increasing in time.
    hands_over : ndarray of shape (n,) of bool
        The pieces' last samples that the next subtask follows in the same
        demonstration (a piece that ends with its demonstration hands over to
        nothing).
    """
    n = len(labels)
    new = np.zeros(n, dtype=bool)
    new[starts[:-1]] = True
    new[1:] |= labels[1:] != labels[:-1]
    piece = np.cumsum(new) - 1
    hands = np.zeros(n, dtype=bool)
    hands[:-1] = new[1:] & (labels[1:] != labels[:-1])
    hands[starts[1:-1] - 1] = False  # the next sample starts another demonstration
    return piece, hands
