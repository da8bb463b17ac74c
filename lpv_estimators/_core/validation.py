"""Input checks shared by every estimator of the package."""


import numpy as np
from sklearn.utils.validation import check_array, validate_data

from .threads import sklearn_lock

__all__ = [
    "check_attractor",
    "check_dynamics_data",
    "check_features",
    "check_sequence_ids",
    "check_states",
    "check_velocities",
    "split_state_alpha",
]


def check_dynamics_data(estimator, X, y, *, min_samples=1):
    """Validate ``X`` and the velocities ``y`` for fitting.

    Returns ``X`` (2-D float), ``Y`` (2-D float) and whether ``y`` was 1-D.
    The first ``Y.shape[1]`` columns of ``X`` are the state.
    """
    with sklearn_lock():
        X, y = validate_data(
            estimator, X, y, multi_output=True, y_numeric=True, dtype=np.float64,
            ensure_min_samples=max(min_samples, 1),
        )
    y = np.asarray(y, dtype=np.float64)
    y_1d = y.ndim == 1
    Y = y.reshape(-1, 1) if y_1d else y
    if Y.ndim != 2:
        raise ValueError(f"y must be 1-D or 2-D, got an array of shape {y.shape}.")
    if X.shape[1] < Y.shape[1]:
        raise ValueError(
            f"X has {X.shape[1]} columns but y has {Y.shape[1]}: the first "
            "y.shape[1] columns of X must be the state whose velocity y is."
        )
    return X, Y, y_1d


def check_features(estimator, X):
    """Validate the feature rows ``X`` of a fitted estimator (2-D float64)."""
    with sklearn_lock():
        return validate_data(estimator, X, reset=False, dtype=np.float64)


def split_state_alpha(X, n_state, scheduling):
    """Split ``X`` into the state and the scheduling parameters ``alpha``.

    ``scheduling="auto"``: extra columns are alpha; without them alpha is the
    state (quasi-LPV). ``"state"``: alpha is the state, extra columns are
    rejected. ``"all"``: alpha is every column of ``X`` (the state itself, so
    quasi-LPV, where ``X`` has no other column).
    """
    state = X[:, :n_state]
    if scheduling == "all":
        return state, (X if X.shape[1] > n_state else state)
    if scheduling == "state":
        if X.shape[1] != n_state:
            raise ValueError(
                f"scheduling='state' needs X with exactly {n_state} columns (the "
                f"state), got {X.shape[1]}."
            )
        return state, state
    return state, (X[:, n_state:] if X.shape[1] > n_state else state)


def check_attractor(attractor, n_state):
    """Validate a fixed attractor: a finite vector of length ``n_state``."""
    if isinstance(attractor, (str, bytes)):
        raise TypeError("attractor must be None or an array of floats.")
    try:
        attractor = np.asarray(attractor, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError("attractor must be None or an array of floats.") from None
    attractor = np.atleast_1d(attractor.squeeze()) if attractor.ndim > 1 else attractor
    if attractor.ndim != 1 or attractor.shape[0] != n_state:
        raise ValueError(
            f"attractor must have length {n_state} (the state dimension, "
            f"y.shape[1]), got shape {np.shape(attractor)}."
        )
    if not np.all(np.isfinite(attractor)):
        raise ValueError("attractor contains NaN or infinity.")
    return attractor


def check_velocities(y, state):
    """Validate the velocities ``y`` of validated states: ``state``'s shape, finite (2-D float)."""
    Y = np.asarray(y, dtype=np.float64)
    Y = Y.reshape(-1, 1) if Y.ndim == 1 else Y
    if Y.shape != state.shape:
        raise ValueError(f"y must have shape {state.shape}, got {np.shape(y)}.")
    if not np.all(np.isfinite(Y)):
        raise ValueError("y contains NaN or infinity.")
    return Y


def check_states(x0, n_state):
    """Validate simulation start states: returns a 2-D array (n_starts, n)."""
    with sklearn_lock():
        x0 = check_array(np.atleast_2d(np.asarray(x0, dtype=np.float64)), input_name="x0")
    if x0.shape[1] != n_state:
        raise ValueError(f"x0 must have {n_state} columns (the state), got {x0.shape[1]}.")
    return x0


def check_sequence_ids(sequence_ids, n_samples):
    """Validate sample-aligned sequence labels; return integer codes 0..D-1.

    Labels may be any hashable values; samples of one sequence must be
    contiguous (in time order). ``None`` means one sequence.

    Returns
    -------
    codes : ndarray of shape (n_samples,)
    starts : ndarray of shape (n_sequences + 1,)
        Boundaries: sequence k is ``slice(starts[k], starts[k + 1])``.
    """
    if sequence_ids is None:
        return np.zeros(n_samples, dtype=int), np.array([0, n_samples])
    ids = np.asarray(sequence_ids)
    if ids.ndim != 1 or ids.shape[0] != n_samples:
        raise ValueError(
            f"sequence_ids must be 1-D with one label per sample ({n_samples}), "
            f"got shape {ids.shape}."
        )
    if ids.dtype.kind == "f" and not np.all(np.isfinite(ids)):
        raise ValueError("sequence_ids contains NaN or infinity.")
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    starts = np.concatenate([[0], change, [n_samples]])
    labels = ids[starts[:-1]]
    try:
        n_unique = len(set(labels.tolist()))
    except TypeError:
        raise TypeError("sequence_ids must hold hashable labels.") from None
    if n_unique != len(labels):
        raise ValueError(
            "The samples of each sequence must be contiguous and in time order; "
            "some sequence id appears in more than one block."
        )
    codes = np.repeat(np.arange(len(labels)), np.diff(starts))
    return codes, starts
