"""Checks of JSON values in a policy file: keys, numbers, choices, nested arrays, SPD stacks.

Each check names the field it refuses (``ValueError``) and never repairs
anything; :mod:`.schema` builds the validation of a whole policy from them.
"""

import math

import numpy as np

# relative tolerances of the value checks (a file holds exact floats; these
# only absorb the rounding of a writer that recomputes a value)
_SUM_TOL = 1e-9           # weights, startprob: |sum - 1| <= 1e-9
_SYM_TOL = 1e-9           # |M - M^T| <= 1e-9 max |M|, per matrix


def _name(where, key):
    """The field name of ``key`` inside the container ``where`` (``""``: top level)."""
    return f"{where}[{key!r}]" if where else key


def _check_keys(obj, where, required, optional=()):
    """``obj`` is a dict with every required key and no unknown key."""
    if not isinstance(obj, dict):
        raise ValueError(f"{where} must be a JSON object (a dict), got {type(obj).__name__}.")
    for key in required:
        if key not in obj:
            raise ValueError(f"{_name(where, key)} is missing (a required key).")
    unknown = [k for k in obj if k not in required and k not in optional]
    if unknown:
        shown = ", ".join(repr(k) for k in unknown[:5]) + (", ..." if len(unknown) > 5 else "")
        raise ValueError(f"{where or 'The policy'} has unknown key(s) {shown}; unknown keys "
                         "are rejected.")


def _is_real(value):
    return isinstance(value, (int, float, np.integer, np.floating)) \
        and not isinstance(value, (bool, np.bool_))


def _real(value, field, *, low=None, high=None, closed=True):
    """A finite number (not a bool), optionally in ``[low, high]`` (or the open interval)."""
    if not _is_real(value):
        raise ValueError(f"{field} must be a number, got {type(value).__name__}.")
    try:
        value = float(value)
    except OverflowError:
        value = math.inf
    if not math.isfinite(value):
        raise ValueError(f"{field} must be finite, got {value!r}.")
    below = low is not None and (value < low if closed else value <= low)
    above = high is not None and (value > high if closed else value >= high)
    if below or above:
        if high is None:
            bound = f"{'>=' if closed else '>'} {low:g}"
        else:
            lo, hi = ("[", "]") if closed else ("(", ")")
            bound = f"in {lo}{low:g}, {high:g}{hi}"
        raise ValueError(f"{field} must be {bound}, got {value!r}.")
    return value


def _integer(value, field, low, high):
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field} must be an integer, got {type(value).__name__}.")
    if not low <= value <= high:
        raise ValueError(f"{field} must be in [{low}, {high}], got {value!r}.")
    return int(value)


def _choice(value, field, options):
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{field} must be one of {', '.join(map(repr, options))}, got "
                         f"{value!r}.")
    return value


def _boolean(value, field):
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field} must be true or false, got {type(value).__name__}.")
    return bool(value)


def _length(value, field, low, high, what):
    """The length of a list field, checked against ``[low, high]`` before conversion."""
    if isinstance(value, np.ndarray) and value.ndim >= 1:
        size = value.shape[0]
    elif isinstance(value, (list, tuple)):
        size = len(value)
    else:
        raise ValueError(f"{field} must be a list, got {type(value).__name__}.")
    if not low <= size <= high:
        raise ValueError(f"{field} has {size} {what}; the limit is [{low}, {high}].")
    return size


_NUMBER_TYPES = {}


def _number_type(t):
    ok = _NUMBER_TYPES.get(t)
    if ok is None:
        ok = issubclass(t, (int, float, np.integer, np.floating)) \
            and not issubclass(t, (bool, np.bool_))
        _NUMBER_TYPES[t] = ok
    return ok


def float_array(value, shape, field):
    """``value`` as a finite float64 array of exactly ``shape``, or a ValueError.

    The nesting is walked level by level against the expected shape (so the
    work is bounded by ``shape``, a wrong depth is reported, and nothing
    recurses); only numbers (not bools, strings or None) are accepted as
    leaves. The conversion is ``np.array(..., dtype=float64)``: exact.
    """
    described = f"({', '.join(map(str, shape))}{',' if len(shape) == 1 else ''})"

    def fail(found):
        raise ValueError(f"{field} must be a nested list of numbers of shape {described}; "
                         f"{found}.")

    level = [value]
    for depth, size in enumerate(shape):
        below = []
        for node in level:
            if isinstance(node, np.ndarray):
                if node.dtype.kind not in "iuf" or node.shape != tuple(shape[depth:]):
                    fail(f"found an array of shape {node.shape} and dtype {node.dtype} "
                         f"at depth {depth}")
                node = node.tolist()
            if not isinstance(node, (list, tuple)):
                fail(f"found {type(node).__name__} where a list was expected (depth {depth})")
            if len(node) != size:
                fail(f"found a list of length {len(node)} at depth {depth}")
            below.extend(node)
        level = below
    bad = [t for t in set(map(type, level)) if not _number_type(t)]
    if bad:
        fail(f"found {bad[0].__name__} where a number was expected (depth {len(shape)})")
    try:
        array = np.array(level, dtype=np.float64).reshape(shape)
    except OverflowError:
        raise ValueError(f"{field} must be finite (a number overflows float64).") from None
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{field} must be finite.")
    return array


def _probabilities(value, shape, field, *, positive):
    p = float_array(value, shape, field)
    if positive and not np.all(p > 0):
        raise ValueError(f"{field} must be positive (every weight > 0).")
    if not np.all(p >= 0):
        raise ValueError(f"{field} must be non-negative.")
    total = float(np.sum(p))
    if not abs(total - 1.0) <= _SUM_TOL:
        raise ValueError(f"{field} must sum to 1 (to {_SUM_TOL:g}), got {total!r}; it is "
                         "rejected, not renormalised.")
    return p


def _has_cholesky(S):
    try:
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return False
    return True


def _spd(value, shape, field):
    """A stack (or one) of finite, symmetric, positive definite matrices."""
    M = float_array(value, shape, field)
    stack = M.reshape((-1,) + M.shape[-2:])
    T = np.swapaxes(stack, -1, -2)
    scale = np.max(np.abs(stack), axis=(1, 2))
    asymmetric = np.max(np.abs(stack - T), axis=(1, 2)) > _SYM_TOL * scale
    sym = 0.5 * (stack + T)
    definite = np.linalg.eigvalsh(sym)[:, 0] > 0
    if definite.all():                          # and a Cholesky factor: what is evaluated
        try:
            np.linalg.cholesky(sym)
        except np.linalg.LinAlgError:
            definite = np.array([_has_cholesky(S) for S in sym])
    for k in np.flatnonzero(asymmetric | ~definite)[:1]:
        item = field if M.ndim == 2 else f"{field}[{k}]"
        if asymmetric[k]:
            raise ValueError(f"{item} must be symmetric (to {_SYM_TOL:g} relative).")
        if not definite[k]:
            raise ValueError(f"{item} must be positive definite.")
    return M
