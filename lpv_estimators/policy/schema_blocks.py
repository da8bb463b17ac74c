"""The blocks of a policy file: a mixture block's arrays, its warp, their certificates.

:func:`~lpv_estimators.policy.schema.check_policy` reads every mixture block
(an LPV system, a SEDS model, one subtask of a sequence, one part of a pose
policy) through these functions: which arrays a block carries in each schema
version, how many numbers they hold (counted before any conversion), their
conversion and checks (shapes, signs, symmetric positive definite
covariances, a Lyapunov matrix that can certify anything), and the exact
certificate of a block and of its warp.
"""

import numpy as np

from .json_values import (
    _check_keys, _length, _name, _probabilities, _real, _spd, float_array,
)
from .lyapunov import check_certificate
from .warp import STEP_BOUND, TranslationWarp

__all__ = ["MAX_WARP_STEPS", "check_block_certificate", "check_warp_certificate"]

#: Largest number of steps of a warp (schema version 3).
MAX_WARP_STEPS = 10_000
_MAX_CONDITION = 1e12     # lambda_max(P) / lambda_min(P): beyond it, no certificate


def _block_arrays(estimator, version):
    required = ["attractor", "A", "weights", "means", "covariances"]
    if version >= 2:
        required.append("lyapunov_matrix")
    if estimator == "SEDSRegressor":
        required += ["joint_means", "joint_covariances"]
    else:
        required += ["noise_covariances", "inverse_covariances"]
    # "time_scale": the unit of time in which eps is dimensionless (default 1);
    # a version-1 block may carry the (then validated) "lyapunov_matrix"
    optional = ["time_scale"] + (["lyapunov_matrix"] if version == 1 else [])
    if version >= 3 and estimator == "StableLPVRegressor":
        optional.append("warp")  # x_dot = J_Phi(x)^{-1} f(Phi(x)), f this block
    return required, optional


_WARP_KEYS = ["centers", "widths", "displacements"]


def _warp_steps(block, where):
    """The number of steps of a block's warp (0 without), checked before any conversion."""
    if "warp" not in block:
        return 0
    field = _name(where, "warp")
    _check_keys(block["warp"], field, _WARP_KEYS)
    return _length(block["warp"]["widths"], _name(field, "widths"), 0, MAX_WARP_STEPS,
                   "warp steps")


def _check_warp(warp, where, n, K):
    """Convert and check a warp block: shapes, finite, ``rho_j > 0``."""
    field = _name(where, "warp")
    if K == 0:
        for key in _WARP_KEYS:
            if warp[key] != []:
                raise ValueError(f"{_name(field, key)} must be an empty list (no steps).")
        return TranslationWarp.identity(n)
    widths = float_array(warp["widths"], (K,), _name(field, "widths"))
    if np.any(widths <= 0):
        raise ValueError(f"{_name(field, 'widths')} must be positive.")
    return TranslationWarp(float_array(warp["centers"], (K, n), _name(field, "centers")),
                           widths, float_array(warp["displacements"], (K, n),
                                                _name(field, "displacements")))


def check_warp_certificate(warp, where):
    """Every step ``rho_j |v_j| < exp(1/2) / sqrt(2)`` (strictly): ``Phi`` is invertible."""
    slack = warp.slack()
    if slack.size and not slack.min() > 0:
        j = int(np.argmin(slack))
        raise ValueError(
            f"{_name(where, 'warp')} step {j} violates its invertibility bound: rho |v| = "
            f"{(1 - slack[j]) * STEP_BOUND:.6g} >= exp(1/2) / sqrt(2) = {STEP_BOUND:.6g}.")


def _block_numbers(estimator, C, n, m):
    count = n + C * n * n + n * n + C + C * m + C * m * m
    if estimator == "SEDSRegressor":
        return count + C * 2 * n + C * 4 * n * n
    return count + 2 * C * n * n


def _check_block(block, where, estimator, n, m, C):
    """Convert and check the arrays of one mixture block (keys already checked)."""
    out = {"where": where}
    out["attractor"] = float_array(block["attractor"], (n,), _name(where, "attractor"))
    out["A"] = float_array(block["A"], (C, n, n), _name(where, "A"))
    if "lyapunov_matrix" in block:
        P = _spd(block["lyapunov_matrix"], (n, n), _name(where, "lyapunov_matrix"))
        w = np.linalg.eigvalsh(0.5 * (P + P.T))
        if w[-1] > _MAX_CONDITION * w[0]:
            raise ValueError(f"{_name(where, 'lyapunov_matrix')} is too ill-conditioned "
                             f"(condition number {w[-1] / w[0]:.3g} > {_MAX_CONDITION:g}) "
                             "to certify anything.")
        out["lyapunov_matrix"] = P
    out["weights"] = _probabilities(block["weights"], (C,), _name(where, "weights"),
                                    positive=True)
    out["means"] = float_array(block["means"], (C, m), _name(where, "means"))
    out["covariances"] = _spd(block["covariances"], (C, m, m), _name(where, "covariances"))
    if estimator == "SEDSRegressor":
        out["joint_means"] = float_array(block["joint_means"], (C, 2 * n),
                                          _name(where, "joint_means"))
        out["joint_covariances"] = _spd(block["joint_covariances"], (C, 2 * n, 2 * n),
                                        _name(where, "joint_covariances"))
    else:
        for key in ("noise_covariances", "inverse_covariances"):
            out[key] = _spd(block[key], (C, n, n), _name(where, key))
    out["time_scale"] = (_real(block["time_scale"], _name(where, "time_scale"), low=0.0,
                               closed=False)
                         if "time_scale" in block else 1.0)
    if "warp" in block:
        out["warp"] = _check_warp(block["warp"], where, n, _warp_steps(block, where))
    return out


def check_block_certificate(block, n, eps):
    """``A_c^T P + P A_c >= (eps / time_scale) P`` for every ``c``, and the warp's bounds.

    :func:`~lpv_estimators.policy.lyapunov.check_certificate`, the check of
    every fit: the evaluator and ``from_dict`` accept the same files.
    """
    where = block["where"]
    form = ("A_c + A_c^T >= eps I (schema version 1: P = I)"
            if "lyapunov_matrix" not in block else None)
    margin = check_certificate(block["A"], block.get("lyapunov_matrix"), eps,
                               time_scale=block["time_scale"], where=where, form=form)
    if "warp" in block:
        check_warp_certificate(block["warp"], where)
    return margin
