"""Fit time and threads: one BLAS thread per fit against BLAS's default, and ``n_jobs``.

Every fit of the package runs its BLAS on one thread
(``lpv_estimators._core.threads.fitting_on_one_thread``). This script measures
what that buys on this machine: the same fits with the limit and with it
switched off (BLAS's own default thread count, which is what a user who sets
no ``OPENBLAS_NUM_THREADS`` had before), the median of ``--repeats`` runs each,
alternated. Unlike the other benchmarks it leaves the BLAS environment
variables alone. It also times ``StableLPVRegressor(n_jobs=2)`` against
``n_jobs=None`` (the default ``warp="auto"`` search: its candidates and
held-out folds in joblib's worker processes; the models are the same).
``--beside-blas`` runs all of it while another process multiplies matrices
with BLAS's default threads (a second job on the same machine).

Workloads: LASA shapes (every 2nd sample, defaults), ds-opt's 3-D KUKA
demonstrations (``--kuka DIR``, the ``3D_*.mat`` files; ``warp=None`` and the
defaults), a RoboTasks9 pose task (``--clfd DIR``, se3_lpvds's
``dataset/clfd``).

Usage::

    python benchmarks/fit_threads.py                       # LASA only, ~2 min
    python benchmarks/fit_threads.py --kuka DS_OPT/datasets --clfd SE3/dataset/clfd \\
        --out docs/results/fit_threads [--beside-blas]
"""

import argparse
import statistics
import subprocess
import sys
import time
import warnings
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info

from lpv_estimators import PoseLPVRegressor, StableLPVRegressor, pose_velocities
from lpv_estimators._core import threads
from lpv_estimators.datasets import load_lasa

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common.dsopt_data import kuka_tasks  # noqa: E402
from common.lasa_rollouts import stack_demos  # noqa: E402

LASA_SHAPES = ("Angle", "Sshape", "WShape")
KUKA_TASKS = ("3D_Cshape_bottom", "3D_viapoint_1")
CLFD_TASK = "openbox"


@contextmanager
def blas_default():
    """Fits without the package's one-thread limit (BLAS's default count)."""
    limit, users = threads.fitting_on_one_thread, _users()
    for module in users:
        module.fitting_on_one_thread = nullcontext
    try:
        yield
    finally:
        for module in users:
            module.fitting_on_one_thread = limit


def _users():
    """The estimator modules that fit under the limit."""
    from lpv_estimators.hmm import estimator as hmm
    from lpv_estimators.lpv import estimator as lpv
    from lpv_estimators.pose import estimator as pose, sequencer
    from lpv_estimators.seds import estimator as seds
    return [hmm, lpv, pose, sequencer, seds]


def median_fit(make, X, y, ids, repeats, context):
    times = []
    for _ in range(repeats):
        with context():
            model = make()
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(X, y, sequence_ids=ids)
            times.append(time.perf_counter() - start)
    return statistics.median(times), model


def workloads(args):
    for name in args.shapes:
        lasa = load_lasa(name, subsample=2)
        yield f"LASA {name}", "defaults", lambda **k: StableLPVRegressor(random_state=0, **k), \
            lasa.data, lasa.target, lasa.sequence_ids
    if args.kuka:
        tasks = kuka_tasks(args.kuka)
        for name in KUKA_TASKS:
            demos = tasks[name]
            X, y, ids = stack_demos(demos)
            yield f"KUKA {name}", "warp=None", lambda **k: StableLPVRegressor(
                random_state=0, warp=None, **k), X, y, ids
            if args.kuka_defaults and name == KUKA_TASKS[0]:  # 15-30 s per fit
                yield f"KUKA {name}", "defaults", lambda **k: StableLPVRegressor(
                    random_state=0, **k), X, y, ids
    if args.clfd:
        from pose_tasks import clfd_tasks
        for name, demos, times, _ in clfd_tasks(args.clfd, [CLFD_TASK]):
            X = np.vstack(demos)
            ids = np.concatenate([np.full(len(d), k) for k, d in enumerate(demos)])
            y = pose_velocities(X, np.concatenate(times), ids)
            yield f"pose {name}", "defaults", lambda **k: PoseLPVRegressor(
                random_state=0, **k), X, y, ids


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="*", default=list(LASA_SHAPES))
    parser.add_argument("--kuka", metavar="DIR", help="folder of ds-opt's 3D_*.mat files")
    parser.add_argument("--clfd", metavar="DIR", help="se3_lpvds's dataset/clfd folder")
    parser.add_argument("--repeats", type=int, default=3, help="fits per cell (median)")
    parser.add_argument("--no-jobs", action="store_true", help="skip the n_jobs=2 column")
    parser.add_argument("--kuka-defaults", action="store_true",
                        help="also the KUKA task with the defaults (15-30 s per fit)")
    parser.add_argument("--beside-blas", action="store_true",
                        help="while another process runs BLAS with its default threads")
    parser.add_argument("--out", type=Path, help="folder for fit_threads.md")
    args = parser.parse_args()
    other = subprocess.Popen([sys.executable, "-c", BUSY]) if args.beside_blas else None
    try:
        text = run(args)
    finally:
        if other is not None:
            other.kill()
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        name = "fit_threads_beside_blas.md" if args.beside_blas else "fit_threads.md"
        (args.out / name).write_text(text)
        print(f"wrote {args.out / name}")


#: the other job of ``--beside-blas``: matrix products on BLAS's default threads
BUSY = ("import numpy as np\nA = np.random.default_rng(0).normal(size=(400, 400))\n"
        "while True:\n    A = np.tanh(A @ A)")


def run(args):
    counts = sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
    beside = " beside another process's BLAS" if args.beside_blas else ""
    lines = [f"# Fit time{beside}: one BLAS thread per fit, BLAS's default, and n_jobs=2", "",
             f"BLAS default thread count here: {counts}; median of {args.repeats} fits.", "",
             "| data | estimator | BLAS default s | one thread s (package) | speed-up | "
             "n_jobs=2 s | same model |", "|---|---|---|---|---|---|---|"]
    for label, what, make, X, y, ids in workloads(args):
        default_s, _ = median_fit(make, X, y, ids, args.repeats, blas_default)
        one_s, model = median_fit(make, X, y, ids, args.repeats, nullcontext)
        jobs_s, same = "", ""
        if not args.no_jobs and "pose" not in label:
            jobs_s, parallel = median_fit(lambda: make(n_jobs=2), X, y, ids, args.repeats,
                                          nullcontext)
            same = bool(np.array_equal(parallel.predict(X), model.predict(X)))
            jobs_s = f"{jobs_s:.2f}"
        lines.append(f"| {label} | {what} | {default_s:.2f} | {one_s:.2f} | "
                     f"{default_s / one_s:.2f}x | {jobs_s} | {same} |")
        print(lines[-1], flush=True)
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
