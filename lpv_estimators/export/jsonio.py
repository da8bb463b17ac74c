"""Policy files: :func:`save_json` and the hardened reader :func:`load_json`."""

import json
from numbers import Integral
from pathlib import Path

from .reader import _validated, from_dict
from .writer import to_dict

__all__ = ["MAX_BYTES", "load_json", "save_json"]

#: Default ``max_bytes`` of :func:`load_json`: larger files are rejected unread.
MAX_BYTES = 64 * 2**20


def save_json(model, path, *, indent=None):
    """Write a fitted policy (or an exported dictionary) to a JSON file.

    Parameters
    ----------
    model : estimator or dict
        A fitted estimator (exported with :func:`to_dict`) or a dictionary
        that :func:`to_dict` returned.
    path : str or path-like
    indent : int or None, default=None
        Passed to :func:`json.dump`; floats are written with 17 significant
        digits, so the file reproduces the model exactly.

    Returns
    -------
    pathlib.Path
        The path written.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.export import load_json, save_json
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, size=(200, 2))
    >>> model = StableLPVRegressor(n_components=2, random_state=0).fit(X, -X)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = save_json(model, pathlib.Path(tmp) / "policy.json")
    ...     copy = load_json(path)
    >>> bool(np.array_equal(copy.predict(X), model.predict(X)))
    True
    """
    if isinstance(model, dict):
        _validated(model)           # never write a file that load_json would reject
        d = model
    else:
        d = to_dict(model)
    path = Path(path)
    with path.open("w", encoding="utf-8") as f:
        json.dump(d, f, indent=indent, allow_nan=False)
    return path


def _reject_constant(name):
    raise ValueError(f"The file contains {name}; a policy holds finite numbers only.")


def _unique_keys(pairs):
    d = {}
    for key, value in pairs:
        if key in d:
            raise ValueError(f"The file repeats the key {key!r} in one object; a policy "
                             "file must not (readers would disagree on its value).")
        d[key] = value
    return d


def load_json(path, *, as_dict=False, max_bytes=MAX_BYTES):
    """Read a policy written by :func:`save_json` (an untrusted input).

    The work is bounded before anything is parsed: a file larger than
    ``max_bytes`` is rejected unread (and at most ``max_bytes + 1`` bytes are
    ever read). The text must be UTF-8 JSON without ``NaN`` / ``Infinity``
    constants or repeated keys; a malformed, or too deeply nested, file
    raises ``ValueError`` (never ``RecursionError``). The dictionary is then
    validated completely, as :func:`from_dict` does, also with
    ``as_dict=True``.

    Parameters
    ----------
    path : str or path-like
    as_dict : bool, default=False
        Return the (validated) dictionary instead of a fitted estimator.
    max_bytes : int, default=MAX_BYTES
        Largest accepted file size in bytes (64 MiB by default).

    Returns
    -------
    estimator or dict
        The fitted estimator rebuilt by :func:`from_dict`, or the dictionary.

    Raises
    ------
    ValueError
        If the file is too large, not UTF-8, not JSON, too deeply nested, or
        not a valid policy (see :func:`from_dict`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.export import load_json, save_json
    >>> X = np.random.default_rng(0).uniform(-1, 1, size=(200, 2))
    >>> model = StableLPVRegressor(n_components=2, random_state=0).fit(X, -X)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = save_json(model, pathlib.Path(tmp) / "policy.json")
    ...     d = load_json(path, as_dict=True)
    >>> d["estimator"], len(d["policy"]["weights"])
    ('StableLPVRegressor', 2)
    """
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, Integral) or max_bytes < 1:
        raise ValueError(f"max_bytes must be a positive int, got {max_bytes!r}.")
    path = Path(path)
    size = path.stat().st_size
    if size > max_bytes:
        raise ValueError(f"{path} has {size} bytes, more than max_bytes={max_bytes}; it is "
                         "not read.")
    with path.open("rb") as f:
        data = f.read(max_bytes + 1)    # a file that grew, or a device, stops here
    if len(data) > max_bytes:
        raise ValueError(f"{path} has more than max_bytes={max_bytes} bytes; it is not read.")
    try:
        d = json.loads(data.decode("utf-8"), object_pairs_hook=_unique_keys,
                       parse_constant=_reject_constant)
    except UnicodeDecodeError as e:
        raise ValueError(f"{path} is not UTF-8 text: {e}") from None
    except RecursionError:
        raise ValueError(f"{path} is nested too deeply to be a policy.") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON: {e}") from None
    except ValueError as e:             # NaN / Infinity, repeated keys, huge integers
        raise ValueError(f"{path}: {e}") from None
    if as_dict:
        _validated(d)
        return d
    return from_dict(d)
