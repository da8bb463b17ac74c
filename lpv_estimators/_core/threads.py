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
predictions, rollouts) runs concurrently. Fits run their BLAS on one thread
(:func:`fitting_on_one_thread`): their problems are small (matrices of a few
hundred rows at most), for which BLAS threads cost more than they give, and
a BLAS that spins its threads beside another busy process slows a fit down
many times over. That count is process-wide too, so it is set when the first
of the fits running at once starts and restored when the last one ends; the
fits themselves do not take turns.
"""

import sys
import threading
from contextlib import contextmanager

from threadpoolctl import ThreadpoolController

__all__ = ["fitting_on_one_thread", "one_thread", "sklearn_lock"]

_lock = threading.RLock()
_fits = [0, None]  # fits running now, and the limiter that restores the count after them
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


@contextmanager
def fitting_on_one_thread():
    """Run the block (a fit) with one BLAS thread, beside other such blocks.

    The count is process-wide: while any fit of the package runs, other
    code of the process also runs BLAS on one thread; the first of the fits
    running at once sets it, the last one restores what the first found
    (the measured gains are in the user guide, "Threads"). Unlike
    :func:`one_thread`, concurrent blocks run at the same time. OpenMP's
    counts, which are per thread, are left alone.

    Recent threadpoolctl releases let one thread at a time change a
    process-wide OpenBLAS count: the first to change it, until it gives that
    up. A fit gives it up at once after setting and after restoring the
    count, so the last fit to end can restore it from any thread, and other
    threads' limits work between fits; where another thread holds it (one
    that changed the count without giving it up), a fit leaves the count to
    that thread.
    """
    with _lock:
        if _fits[0] == 0:
            _fits[1] = _thread_pools().limit(limits=1, user_api="blas")
            _give_up_blas_control()
        _fits[0] += 1
    try:
        yield
    finally:
        with _lock:
            _fits[0] -= 1
            if _fits[0] == 0:
                limiter, _fits[1] = _fits[1], None
                limiter.restore_original_limits()
                _give_up_blas_control()


def _give_up_blas_control():
    """Let other threads change OpenBLAS's count again, if this thread holds that right
    (recent threadpoolctl releases; nothing to give up in older ones)."""
    import threadpoolctl

    controller = getattr(threadpoolctl, "OpenBLASController", None)
    clear = getattr(controller, "clear_controlling_thread", None)
    if clear is not None:
        clear()  # only if this thread is the one in control
