"""The LASA benchmark's per-fit cache: one JSON file per task, keyed on the code.

``CACHE_DIR/<shape>__<condition>__C<C>__<protocol>__sub<k>__seed<s>.json``
holds the task's CSV row and the *code key* it was computed with:
:func:`code_key` hashes the installed ``lpv_estimators`` (its version, the
bytes of every ``.py`` file under the package, sorted by path, and the
versions of the libraries a fit runs on: numpy, scipy, scikit-learn, osqp,
qpsolvers) together with the bytes of the benchmark modules that compute a row
(``ROW_MODULES``). A cached row is reused only under the same key; any change
of the package or of how a row is computed makes the old files stale, and the
fits are run again. (The statistics, the summary and the figures are computed
from the rows on every run, so editing them does not invalidate fits.)

The process that runs the benchmark (not a worker) writes each file as soon
as its fit comes back, atomically, so an interrupted run (local or on a
cluster) resumes where it stopped and the workers need no shared file system.
"""

import functools
import hashlib
import json
import os
from importlib import metadata
from pathlib import Path

CACHE_VERSION = 3  # the layout of a cache file
# The benchmark modules whose code determines a row (run_task and what it calls).
ROW_MODULES = ("lasa_tasks.py", "lasa_rollouts.py", "lasa_cache.py", "checks.py")
DEPENDENCIES = ("numpy", "scipy", "scikit-learn", "osqp", "qpsolvers")


def _version(dist):
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def hash_sources(root):
    """SHA-256 of every ``.py`` file under ``root``: relative path and bytes, sorted by path."""
    root = Path(root)
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py"), key=lambda p: p.relative_to(root).as_posix()):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def package_fingerprint():
    """``(version, hash)`` of the ``lpv_estimators`` this process imports.

    The hash covers every ``.py`` file of the package (relative path and
    bytes, in sorted order) and the versions of ``DEPENDENCIES``. A worker
    computes it once per process; the benchmark compares it with its own, so
    a cluster worker with other code cannot fill the cache.
    """
    import lpv_estimators

    h = hashlib.sha256(hash_sources(Path(lpv_estimators.__file__).resolve().parent).encode())
    for dist in DEPENDENCIES:
        h.update(f"{dist}=={_version(dist)}\0".encode())
    return lpv_estimators.__version__, h.hexdigest()


def code_key():
    """The cache key of this checkout: ``"<version>-<12 hex digits>"``.

    The hash combines :func:`package_fingerprint` with the bytes of
    ``ROW_MODULES`` in this folder.
    """
    version, package_hash = package_fingerprint()
    h = hashlib.sha256(package_hash.encode())
    here = Path(__file__).resolve().parent
    for name in ROW_MODULES:
        h.update(name.encode() + b"\0" + (here / name).read_bytes() + b"\0")
    return f"{version}-{h.hexdigest()[:12]}"


def task_key(task):
    """The file stem of one task: every field of the task, readable."""
    return (f"{task['shape']}__{task['condition']}__C{task['C']:02d}__{task['protocol']}"
            f"__sub{task['subsample']}__seed{task['seed']}")


def cache_path(task, cache_dir):
    return Path(cache_dir) / f"{task_key(task)}.json"


def store(task, row, cache_dir, key):
    """Write ``row`` as the cached result of ``task`` under the code key ``key`` (atomic)."""
    path = cache_path(task, cache_dir)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(dict(row, cache_version=CACHE_VERSION, code_key=key)))
    os.replace(tmp, path)  # an interrupted write never leaves a half file


def load(task, cache_dir, key):
    """``(row, status)``: status ``"reused"`` (row is the cached one), ``"missing"`` or
    ``"stale"`` (a file from another code key or layout, or unreadable; row is None)."""
    path = cache_path(task, cache_dir)
    if not path.exists():
        return None, "missing"
    try:
        row = json.loads(path.read_text())
    except ValueError:
        return None, "stale"
    if row.pop("cache_version", None) != CACHE_VERSION or row.pop("code_key", None) != key:
        return None, "stale"
    return row, "reused"
