"""Fits, predictions and rollouts in 8 threads at once, on separate estimators.

Each job is run once serially, then all of them concurrently in a pool of 8
threads: every result must be bit-identical to the serial one, nothing may be
printed, and the process-wide state a user relies on (``sys.stdout``,
``sys.stderr``, the warnings filters, the BLAS and OpenMP thread counts) must
be what it was.
"""

import sys
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from lpv_estimators import (
    HMMLPVSequencer, PoseLPVRegressor, SEDSRegressor, StableLPVRegressor,
)
from lpv_estimators.datasets import load_lasa, make_lasa_sequence

from .conftest import lasa_with_a_turning_tool

N_THREADS = 8
SHAPES = ["Angle", "CShape", "GShape", "JShape", "Sshape", "Trapezoid", "WShape", "Worm"]


def _mixture_job(make):
    def job(k):
        lasa = load_lasa(SHAPES[k], subsample=20)
        model = make(k).fit(lasa.data, lasa.target, sequence_ids=lasa.sequence_ids)
        starts = lasa.data[[0, -1]]
        return (model.attractor_, model.A_, model.predict(lasa.data),
                model.simulate(starts, dt=0.05, n_steps=50),
                model.simulate(starts, dt=0.05, n_steps=20, method="rk4"))
    return job


def _sequencer_job(k):
    seq = make_lasa_sequence(["Angle", "CShape"], subsample=40, random_state=k)
    model = HMMLPVSequencer(n_subtasks=2, n_components=2, max_iter=8,
                            lyapunov=("identity", "learned")[k % 2], random_state=k)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    return (model.attractors_, model.A_, model.predict(seq.data, seq.sequence_ids),
            *model.simulate(seq.data[[0, -1]], dt=0.05, n_steps=50))


def _pose_job(k):
    # each part drops its own pauses and the goal's intermediate fit does not report: both
    # by switches on the parts, not by warnings filters (which concurrent fits would leave
    # changed)
    _, X, y, ids = lasa_with_a_turning_tool(SHAPES[k], subsample=20)
    model = PoseLPVRegressor(n_components=3, max_iter=30, random_state=k).fit(X, y, ids)
    return (model.attractor_, model.predict(X),
            model.simulate(X[[0, -1]], dt=0.05, n_steps=20, method="rk4"))


JOBS = {
    "PoseLPVRegressor": _pose_job,
    "StableLPVRegressor": _mixture_job(lambda k: StableLPVRegressor(
        n_components=3, lyapunov=("learned", "identity")[k % 2], warp=None, random_state=k)),
    "SEDSRegressor": _mixture_job(lambda k: SEDSRegressor(
        n_components=2, max_iter=30, random_state=k)),
    "HMMLPVSequencer": _sequencer_job,
}


def _thread_counts():
    return sorted((i["internal_api"], i["prefix"], i["num_threads"]) for i in threadpool_info())


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")  # short fits
@pytest.mark.parametrize("name", sorted(JOBS))
def test_concurrent_jobs_equal_serial_and_leave_the_process_alone(name, capfd):
    job = JOBS[name]
    serial = [job(k) for k in range(N_THREADS)]
    stdout, stderr = sys.stdout, sys.stderr
    filters, counts = list(warnings.filters), _thread_counts()
    capfd.readouterr()
    with ThreadPoolExecutor(max_workers=N_THREADS) as pool:
        concurrent = list(pool.map(job, range(N_THREADS)))
    assert sys.stdout is stdout and sys.stderr is stderr
    assert warnings.filters == filters
    assert _thread_counts() == counts
    assert capfd.readouterr() == ("", "")  # no backend wrote to the terminal
    for k, (a, b) in enumerate(zip(serial, concurrent)):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y, err_msg=f"job {k}")
    # the suite runs with one BLAS thread (conftest.py): under two, concurrent fits that
    # left their own limit of one behind would show
    with threadpool_limits(2):
        counts = _thread_counts()
        with ThreadPoolExecutor(max_workers=2) as pool:
            list(pool.map(job, range(2)))
        assert _thread_counts() == counts


def _blas_counts():
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_fits_run_blas_on_one_thread_and_restore_the_count(monkeypatch):
    """A fit's small problems run on one BLAS thread whatever the process's count, and the
    count is the process's again after it (also after a fit that fails)."""
    from lpv_estimators.lpv import estimator as lpv_estimator

    seen, search = [], lpv_estimator.search_warps

    def recorded(*args):
        seen.append(_blas_counts())
        return search(*args)

    monkeypatch.setattr(lpv_estimator, "search_warps", recorded)
    lasa = load_lasa("Angle", subsample=20)
    with threadpool_limits(2):
        before = _blas_counts()
        assert max(before) == 2
        StableLPVRegressor(n_components=3, warp=None, random_state=0).fit(lasa.data, lasa.target)
        assert seen and max(seen[0]) == 1 and _blas_counts() == before
        with pytest.raises(ValueError):
            StableLPVRegressor(attractor=[0.0]).fit(lasa.data, lasa.target)
        assert _blas_counts() == before


@pytest.fixture
def blas_uncontrolled():
    """Two BLAS threads and no thread in control of the count (threadpoolctl lets one
    thread at a time change a process-wide OpenBLAS count; the suite's conftest left the
    main thread in control), then the suite's setting again."""
    import threadpoolctl

    clear = getattr(getattr(threadpoolctl, "OpenBLASController", None),
                    "clear_controlling_thread", lambda force: None)
    clear(force=True)
    threadpool_limits(2, user_api="blas")
    clear(force=True)
    yield
    clear(force=True)
    threadpool_limits(1)


def test_overlapping_fit_blocks_share_the_one_thread_limit(blas_uncontrolled):
    """Two blocks in two threads, neither waiting for the other, the first to start ends
    first: one BLAS thread until the second ends, then the count found before the first;
    afterwards another thread's own limit works."""
    import threading

    from lpv_estimators._core.threads import fitting_on_one_thread

    before = _blas_counts()
    assert max(before) == 2
    first_in, second_in, first_out, second_out = (threading.Event() for _ in range(4))
    seen = {}

    def first():
        with fitting_on_one_thread():
            first_in.set()
            assert second_in.wait(10)  # the second entered while the first runs
            seen["both"] = _blas_counts()
        first_out.set()
        assert second_out.wait(10)  # alive until the second ends, as a pool's thread is

    def second():
        assert first_in.wait(10)
        with fitting_on_one_thread():
            second_in.set()
            assert first_out.wait(10)
            seen["second alone"] = _blas_counts()
        seen["after both"] = _blas_counts()
        second_out.set()

    def own_limit():
        with threadpool_limits(3, user_api="blas"):
            seen["own limit"] = _blas_counts()

    workers = [threading.Thread(target=f) for f in (first, second)]
    for t in workers:
        t.start()
    for t in workers:
        t.join(20)
    assert max(seen["both"]) == 1 and max(seen["second alone"]) == 1
    assert seen["after both"] == before and _blas_counts() == before
    other = threading.Thread(target=own_limit)
    other.start()
    other.join(20)
    assert max(seen["own limit"]) == 3 and _blas_counts() == before
