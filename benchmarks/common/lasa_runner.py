"""Run the LASA benchmark's fits: from the cache, on local processes or on a dask cluster.

An :class:`Executor` maps a function over items and yields the results as
they finish, either

* locally through :class:`joblib.Parallel` (loky worker processes), or
* on a ``dask.distributed`` cluster (``scheduler`` = an address such as
  ``tcp://host:8786``, or ``"local"`` for a :class:`distributed.LocalCluster`
  with one single-threaded worker process per core on this machine): every
  item is one task submitted to the scheduler, largest ``priority`` first.

:func:`run_tasks` reuses what the cache holds under the current code key,
runs the rest through an executor (a worker runs :func:`lasa_tasks.execute`),
writes each result to the cache as it arrives and prints one progress line
per fit with an ETA. A row computed by other ``lpv_estimators`` code than this
process imports (a cluster worker with another installation) is refused rather
than cached.
"""

import os
import time
import uuid
from pathlib import Path

import joblib

from . import lasa_cache
from .lasa_stats import fmt_time
from .lasa_tasks import execute, expected_cost

# The modules a dask scheduler and worker import to run execute(), in dependency order.
WORKER_MODULES = ("checks.py", "lasa_cache.py", "lasa_rollouts.py", "lasa_tasks.py")
# dask configuration of the LocalCluster's workers. dask's nanny sets MALLOC_TRIM_THRESHOLD_
# (65536) in every worker's environment; that made the same fits 30-45% slower than in a loky
# worker on the machine measured (glibc then returns freed memory to the OS at once, and numpy's
# many short-lived temporaries pay for it). The sampling profiler (for the dashboard, which a
# LocalCluster here does not start) is switched off too.
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                 "distributed.worker.profile.enabled": False}


class Progress:
    """One line per finished fit: count, percentage, elapsed time and an ETA.

    The ETA extrapolates the elapsed time by :func:`expected_cost` of the fits
    still to run.
    """

    def __init__(self, todo, log):
        self.n, self.k, self.log = len(todo), 0, log
        self.total = sum(expected_cost(t) for t in todo)
        self.done = 0.0
        self.t0 = time.perf_counter()

    def update(self, row):
        self.k += 1
        self.done += expected_cost(row)
        elapsed = time.perf_counter() - self.t0
        eta = elapsed * (self.total - self.done) / max(self.done, 1e-9)
        status = f"FAILED ({row['error']})" if row.get("error") else f"fit {row['fit_time']:.2f} s"
        self.log(f"[{self.k:4d}/{self.n}] {100 * self.k / self.n:5.1f}%  elapsed "
                 f"{fmt_time(elapsed)}  eta ~{fmt_time(eta)}  {row['shape']} "
                 f"{row['condition']} C={row['C']} {row['protocol']}: {status}")


class WorkerCodeMismatch(RuntimeError):
    """A worker ran another version of lpv_estimators than this process."""


class Executor:
    """Where the fits run; a context manager (a LocalCluster is shut down on exit).

    Parameters
    ----------
    scheduler : str or None
        None: local joblib processes; ``"local"``: a LocalCluster on the loopback
        interface with ``n_jobs`` single-threaded worker processes; otherwise
        the address of a running dask scheduler; it and its workers need
        ``lpv_estimators`` installed (this folder's task modules are uploaded
        to both: the scheduler unpickles the tasks too).
    n_jobs : int
        Local worker processes (-1: one per core); ignored for an address.
    """

    def __init__(self, scheduler=None, n_jobs=-1, log=print):
        self.scheduler, self.n_jobs, self.log = scheduler, n_jobs, log
        self.cluster = self.client = None

    def __enter__(self):
        if self.scheduler is None:
            return self
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise SystemExit("--dask-scheduler needs dask.distributed: "
                             "pip install '.[distributed]'") from exc
        try:
            if self.scheduler == "local":
                with dask.config.set(WORKER_CONFIG):
                    self.cluster = LocalCluster(n_workers=self._local_workers(),
                                                threads_per_worker=1, processes=True,
                                                host="127.0.0.1", dashboard_address=None)
                self.client = Client(self.cluster)
            else:
                self.client = Client(self.scheduler, timeout="30s")
            self._upload_worker_modules()
            if self.cluster is None:
                # os.getenv is pickled by reference (a function of this module would
                # need it on the workers: only WORKER_MODULES are uploaded)
                trim = self.client.run(os.getenv, "MALLOC_TRIM_THRESHOLD_")
                if any(v is not None for v in trim.values()):
                    self.log("note: the dask workers run with MALLOC_TRIM_THRESHOLD_ set (dask's "
                             "default), which made these fits ~30% slower on the machine "
                             "measured; see docs/model_selection.rst to start workers without")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def _upload_worker_modules(self):
        """Upload the modules a task needs to the scheduler and the workers, before any task.

        The scheduler unpickles the tasks (execute() of lasa_tasks) too, so it
        needs them as much as the workers do; the worker plugin also reaches
        workers that join later. Fixed plugin names: a later run replaces the
        upload instead of adding one (Client.upload_file would register new
        plugins per call).
        """
        import tempfile
        import zipfile

        from distributed.diagnostics.plugin import SchedulerUploadFile, UploadFile

        # the modules are a package (common.lasa_tasks, ...): uploaded as one zip
        # archive, which dask puts on sys.path (a plugin reads the file when made)
        here = Path(__file__).resolve().parent
        with tempfile.TemporaryDirectory() as tmp:
            archive = Path(tmp) / f"{here.name}.zip"
            with zipfile.ZipFile(archive, "w") as z:
                for name in ("__init__.py", *WORKER_MODULES):
                    z.write(here / name, f"{here.name}/{name}")
            for plugin in (SchedulerUploadFile, UploadFile):
                self.client.register_plugin(plugin(str(archive)),
                                            name=f"lpv-estimators-benchmark-{here.name}")

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None
        return False

    def _local_workers(self):
        return joblib.cpu_count() if self.n_jobs in (None, -1) else self.n_jobs

    def describe(self):
        if self.client is None:
            return f"{self._local_workers()} local worker process(es) (joblib, loky)"
        n = len(self.client.nthreads())
        where = ("a LocalCluster" if self.cluster is not None
                 else f"the dask scheduler {self.client.scheduler.address}")
        return f"{n} dask worker(s) of {where}"

    def map_unordered(self, fn, items, priority=None, name="task"):
        """Yield ``fn(item)`` for every item, as they finish.

        ``fn`` is a function of this folder's modules; ``priority(item)``
        orders the dask queue (larger first).
        """
        items = list(items)
        if self.client is None:
            call = _from_this_folder(fn.__module__, fn.__name__)
            yield from joblib.Parallel(n_jobs=self.n_jobs, return_as="generator_unordered")(
                joblib.delayed(call)(item) for item in items)
            return
        from distributed import as_completed

        run = uuid.uuid4().hex[:8]  # keys unique per run: other clients may share the cluster
        futures = [self.client.submit(fn, item, key=f"lasa-{name}-{k}-{run}", pure=False,
                                      priority=0 if priority is None else priority(item))
                   for k, item in enumerate(items)]
        try:
            for future in as_completed(futures):
                yield future.result()
                future.release()
        finally:  # an interrupt or an error: nothing keeps running for nobody
            self.client.cancel([f for f in futures if not f.done()])


def _from_this_folder(module, name):
    """``module.name`` as a function a fresh or reused worker process can unpickle.

    A function of this folder's modules is pickled by reference; a worker
    process started before this folder was on ``sys.path`` (loky reuses its
    workers across ``joblib.Parallel`` calls) could not import it. The
    returned closure is pickled by value and puts the folder on the path first.
    """
    folder = str(Path(__file__).resolve().parents[1])  # benchmarks/, above common/

    def call(item):
        import importlib
        import sys

        if folder not in sys.path:
            sys.path.insert(0, folder)
        return getattr(importlib.import_module(module), name)(item)

    return call


def run_tasks(tasks, cache_dir, executor, *, use_cache=True, log=print):
    """Run (or reuse from the cache) every task; returns ``(rows, n_reused)``.

    ``rows`` come in no particular order. With ``use_cache=False`` the cache
    is neither read nor written.
    """
    cache_dir = Path(cache_dir)
    key = lasa_cache.code_key()
    rows, todo, stale = [], [], 0
    if use_cache:
        cache_dir.mkdir(parents=True, exist_ok=True)
        for task in tasks:
            row, status = lasa_cache.load(task, cache_dir, key)
            if row is not None:
                rows.append(row)
            else:
                todo.append(task)
                stale += status == "stale"
        log(f"cache {cache_dir.resolve()} (code key {key}): {len(rows)} of {len(tasks)} fits "
            "reused" + (f"; {stale} cached fits are stale (other code or package version) "
                        "and run again" if stale else ""))
    else:
        todo = list(tasks)
        log(f"--no-cache: all {len(tasks)} fits run; the cache is neither read nor written")
    n_reused = len(rows)
    if not todo:
        return rows, n_reused
    todo.sort(key=expected_cost, reverse=True)  # long fits first
    expected = lasa_cache.package_fingerprint()
    log(f"running {len(todo)} fits on {executor.describe()}")
    progress = Progress(todo, log)
    for task, row, fingerprint in executor.map_unordered(execute, todo, priority=expected_cost,
                                                         name="fit"):
        if fingerprint != expected:
            raise WorkerCodeMismatch(
                f"a worker ran lpv_estimators {fingerprint[0]} (code hash "
                f"{fingerprint[1][:12]}), this process imports {expected[0]} "
                f"({expected[1][:12]}): install the same code on every worker")
        if use_cache:
            lasa_cache.store(task, row, cache_dir, key)
        rows.append(row)
        progress.update(row)
    return rows, n_reused
