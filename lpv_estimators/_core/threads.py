"""Code that changes process-wide state runs one thread at a time.

Fits, predictions and rollouts of separate estimators may run concurrently in
threads (a robot application, a GUI, joblib's threading backend). Two kinds
of calls change state that every thread of the process shares, and two such
calls interleaved in threads can leave it changed or give one of them the
other's setting:

* the number of BLAS threads (OpenBLAS keeps one process-wide count; see
  :func:`one_thread`);
* the warnings filters: scikit-learn's input validation (``check_array``,
  ``validate_data``), its metrics and its parallel helpers
  (``sklearn.utils.parallel``, used inside ``KMeans``, ``GaussianMixture``
  and ``NearestNeighbors``) swap ``warnings.filters`` through
  ``warnings.catch_warnings``, which is not thread-safe before Python 3.14
  (concurrent fits can leave a filter added or rebuilt).

Both take one lock. The blocks are short (validation, the k-means and GMM
initializations, SEDS's optimizer); the package's own work (EM, QP solves,
predictions, rollouts) changes nothing process-wide and runs concurrently.
"""

import sys
import threading
from contextlib import contextmanager

from threadpoolctl import ThreadpoolController

__all__ = ["one_thread", "sklearn_lock"]

_lock = threading.RLock()
_controller = [None, None]  # threadpoolctl's controller, len(sys.modules) when it was made


def _thread_pools():
    """threadpoolctl's view of the process's thread pools (call with ``_lock`` held).

    Finding them scans every loaded library, which costs a noticeable part of
    a small fit, so the controller is kept and made anew only after modules
    were imported, which is how new BLAS or OpenMP libraries get loaded.
    """
    if _controller[0] is None or _controller[1] != len(sys.modules):
        _controller[:] = ThreadpoolController(), len(sys.modules)
    return _controller[0]


@contextmanager
def sklearn_lock():
    """Run the block (a call into scikit-learn) while no other thread of the package
    runs one, or a :func:`one_thread` block."""
    with _lock:
        yield


@contextmanager
def one_thread():
    """Run the block with one BLAS and one OpenMP thread, one such block at a time.

    Small dense problems (k-means on a few thousand points, SEDS's
    optimizer) run faster without thread start-up, SEDS fits most of all.
    OpenBLAS's thread count is
    process-wide and threadpoolctl lets only one thread at a time set it,
    so concurrent blocks take turns: each runs with exactly one BLAS
    thread, which keeps its result bit-identical to a serial run, and the
    count is restored when it ends.
    """
    with _lock, _thread_pools().limit(limits=1):
        yield
