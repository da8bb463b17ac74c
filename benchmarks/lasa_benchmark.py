"""The main job: reproduce the LASA evaluation of Medina & Billard (CoRL 2017, §2.4, Figs. 1-2).

The paper's four conditions -- SEDS and LPV-EM, each with the attractor known
and unknown -- plus LPV-EM with a learned quadratic Lyapunov function, over a
grid of numbers of components C, on the single-pattern LASA shapes with all 7
demonstrations, every 2nd sample (``--subsample 2``, the paper-like workload).

Conditions (``condition`` column):

* ``SEDS-known`` / ``SEDS-unknown``: :class:`SEDSRegressor` with the attractor
  given / learned (objective below);
* ``LPV-EM-known`` / ``LPV-EM-unknown``: :class:`StableLPVRegressor` with
  ``lyapunov="identity"`` (``A_c + A_c^T >= eps I``, the paper's form); the
  paper's claims are evaluated on these;
* ``LPV-EM-P-known`` / ``LPV-EM-P-unknown``: :class:`StableLPVRegressor` with
  ``lyapunov="learned"`` (``V = (x - x*)^T P (x - x*)`` with ``P`` learned
  jointly with the attractor, ``A_c^T P + P A_c >= eps P``, the package's
  default); the summary compares them with the identity form, paired;
* ``SEDS-unknown-mse``: see below (C=7 only by default).

Per fit the benchmark measures

* the paper's velocity error ``mean_i ||xi_dot_i - xi_dot_hat_i||`` (mm/s),
* the attractor error ``||xi*_hat - xi*||`` (mm; 0 by construction when known),
* the training time (wall clock of ``fit``, s),
* the DTW distance (summed over the aligned path, mm) and the swept error
  area (mm^2) between rollouts from the demonstrations' starts and the
  demonstrations (the rollout is integrated with RK4 at the demo's own time
  step for the demo's duration, so point t of one is compared with point t of
  the other for the swept area),
* the stability certificate ``stability_margin_ >= eps`` and the convergence
  of every rollout: continued for ``ROLLOUT_HORIZON`` times the demo's
  duration, does it end within ``CONVERGENCE_TOL`` mm of the model's
  attractor?
* the arrival ratio (``arrival_ratio_max``): for each test demo, an explicit
  Euler rollout from the demo's start at the demo's own median time step; the
  first time it is within ``CONVERGENCE_TOL`` mm of the model's attractor,
  divided by the demo's duration; the maximum over the test demos (``inf`` if
  some rollout is not there within ``ARRIVAL_HORIZON`` = 20 durations). 1 means
  the slowest rollout arrives as fast as its demonstration;
* far starts (``far_starts_converged``, ``far_final_distance_max``): 3 starts
  at a Euclidean distance of ``FAR_DISTANCE`` = 150 mm from the bounding box
  ``[lo, hi]`` of the training states: ``(hi_x + 150, mid_y)`` (right of the
  box), ``(mid_x, hi_y + 150)`` (above it) and ``(lo_x - 150/sqrt 2,
  lo_y - 150/sqrt 2)`` (beyond its lower-left corner, on the diagonal), where
  ``mid`` is the box's centre (further state dimensions, if any, at the
  centre). They are integrated (LSODA) for ``ROLLOUT_HORIZON`` times the
  longest test demo's duration, stopping early once all are within half of
  ``CONVERGENCE_TOL``; converged = all end within ``CONVERGENCE_TOL`` mm of
  the model's attractor; ``far_final_distance_max`` is the largest end
  distance (mm).

Two protocols: ``all7`` trains and tests on all 7 demonstrations (the
paper's protocol: training error); ``split`` trains on demos 1-4 and tests on
demos 5-7 (velocity error, DTW and swept area on the held-out demos).

SEDS uses ``objective="mse"`` with the attractor known, as the paper did.
With the attractor unknown, SEDS-mse is poorly posed (the MSE barely
constrains xi*; the SEDS author measured attractor errors above 100 mm), so
the ``SEDS-unknown`` condition uses ``objective="likelihood"``; the extra
condition ``SEDS-unknown-mse`` is run at C=7 only (``--mse-unknown-c``) for
comparison.

Usage::

    python benchmarks/lasa_benchmark.py                  # --quick: 4 shapes, C in {3, 7}, ~2 min
    python benchmarks/lasa_benchmark.py --full --out results/
    python benchmarks/lasa_benchmark.py --full --c-values $(seq 1 25)  # the paper's grid
    python benchmarks/lasa_benchmark.py --shapes Angle --c-values 2 --protocols all7
    python benchmarks/lasa_benchmark.py --full --dask-scheduler tcp://scheduler-host:8786

``--full`` runs all 26 shapes with C in {1, 3, 5, 7, 10, 15, 20, 25} for the
``all7`` protocol and C=7 for ``split`` (``--split-c-values``); ``--seds-c-values``
restricts SEDS to part of that grid (a SEDS fit takes about a minute at C=25 on a
shared core, see docs/results.rst for the committed run's grid). Every fit is
one task; the tasks run in parallel on every core (``--n-jobs``) through
:class:`joblib.Parallel`, or, with ``--dask-scheduler ADDRESS``, as tasks on a
``dask.distributed`` cluster (``local``: a LocalCluster with one
single-threaded worker process per core). Results come back as they finish,
with one progress line per fit and an ETA; the CSV is the same either way
except the timing columns.

Every finished fit is cached as one JSON file under ``OUT/cache/`` (or
``--cache-dir``), written by this process as the result arrives, so an
interrupted run, local or distributed, resumes where it stopped. A cached fit
is reused only if it was computed by the same ``lpv_estimators`` version and
code and the same benchmark code (``lasa_cache.code_key``); the run says how
many fits it reused. ``--no-cache`` runs every fit and leaves the cache alone.
Its helper modules, in ``benchmarks/common/``: ``lasa_tasks`` (conditions, estimators, the grid,
one task), ``lasa_rollouts`` (rollout measures), ``lasa_cache``,
``lasa_runner`` (local or dask execution, progress), ``lasa_stats`` (paired
tests, the paper's claims), ``lasa_summary`` (CSV, summary.md),
``lasa_figures``.

Outputs in ``--out DIR``: ``lasa_results.csv`` (one row per shape, condition,
C and protocol, with a ``condition`` column), ``summary.md`` (tables and the
paper's four claims with verdicts, and the learned-vs-identity paired
comparison), ``fig1_lasa_vs_C.png`` (Fig. 1 analogue: velocity error, training
time and attractor error against C, median and interquartile range over
shapes) and ``fig2_streamlines.png`` (Fig. 2 analogue: streamlines and
estimated attractors of SEDS, LPV-EM with the identity form and LPV-EM with
the learned P, attractor unknown, C=7, four shapes).
"""

import os

# One BLAS thread per worker: the benchmark parallelizes over fits.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import joblib  # noqa: E402
import numpy as np  # noqa: E402

from common.lasa_figures import FIG2_C, FIG2_SHAPES, figure1, figure2, figure2_specs  # noqa: E402
from common.lasa_rollouts import (  # noqa: E402
    ARRIVAL_HORIZON, CONVERGENCE_TOL, FAR_DISTANCE, ROLLOUT_HORIZON, arrival_ratios,
    demo_arrays, far_starts, rollouts,
)
from common.lasa_runner import Executor, run_tasks  # noqa: E402
from common.lasa_summary import COLUMNS_HEADING, write_csv, write_summary  # noqa: E402
from common.lasa_tasks import (  # noqa: E402,F401
    CONDITIONS, FIELDS, FULL_C, MAIN_CONDITIONS, PAPER_CONDITIONS, PROTOCOLS, QUICK_C,
    QUICK_SHAPES, fit_model, make_estimator, make_tasks, run_task,
)
from lpv_estimators.datasets import lasa_shape_names  # noqa: E402

# The names other scripts and the tests use (defined in this folder's modules).
__all__ = ["main", "parse_args", "run_task", "make_tasks", "make_estimator", "rollouts",
           "arrival_ratios", "far_starts", "demo_arrays", "CONDITIONS", "PAPER_CONDITIONS",
           "MAIN_CONDITIONS", "PROTOCOLS", "FIELDS", "ROLLOUT_HORIZON", "CONVERGENCE_TOL",
           "ARRIVAL_HORIZON", "FAR_DISTANCE"]


def machine_description():
    """CPU, core count, OS and library versions of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import scipy
    import sklearn
    return (f"{cpu}, {joblib.cpu_count()} logical cores, {platform.system()} "
            f"{platform.release()}, Python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}, scikit-learn {sklearn.__version__}")


EPILOG = """\
conditions (the condition column of lasa_results.csv):
  SEDS-known        SEDSRegressor, attractor given, objective="mse" (as in the paper)
  SEDS-unknown      SEDSRegressor, attractor learned, objective="likelihood"
  LPV-EM-known      StableLPVRegressor, attractor given, lyapunov="identity" (the paper)
  LPV-EM-unknown    StableLPVRegressor, attractor learned, lyapunov="identity" (the paper)
  LPV-EM-P-known    StableLPVRegressor, attractor given, lyapunov="learned"
  LPV-EM-P-unknown  StableLPVRegressor, attractor learned, lyapunov="learned"
  SEDS-unknown-mse  SEDSRegressor, attractor learned, objective="mse" (at --mse-unknown-c)

protocols:
  all7   train and test on all 7 demonstrations (the paper's protocol)
  split  train on demos 1-4, test on demos 5-7

per-fit measures: velocity error (mm/s), attractor error (mm), fit time (s),
DTW (mm) and swept area (mm^2) of RK4 rollouts from the test demos' starts,
certificate stability_margin_ >= eps, rollout convergence (within 1 mm of the
model's attractor after 10 demo durations), arrival ratio (Euler rollouts:
first time within 1 mm of the attractor / demo duration, max over demos, inf
after 20 durations) and 3 far starts 150 mm outside the training states'
bounding box (right, above, beyond the lower-left corner; converged within
1 mm after 10 demo durations). summary.md ends with every CSV column and its
unit; the module docstring has the details.

outputs in --out (their full paths are printed at the end):
  lasa_results.csv      one row per fit (shape, condition, C, protocol)
  summary.md            tables, the paper's four claims with verdicts, the
                        learned-vs-identity comparison, the column legend
  fig1_lasa_vs_C.png    Fig. 1: velocity error, training time and attractor
                        error against C (median and IQR over shapes)
  fig2_streamlines.png  Fig. 2: streamlines, rollouts and attractors, C=7
  cache/                one JSON file per fit, keyed on the package version
                        and code (stale entries are re-run; --no-cache)

running on a dask cluster (pip install '.[distributed]'):
  dask scheduler                                  # on one machine: tcp://HOST:8786
  dask worker tcp://HOST:8786 --nworkers 8 --nthreads 1   # on each worker machine
  python benchmarks/lasa_benchmark.py --full --dask-scheduler tcp://HOST:8786
  (the scheduler and the workers need lpv_estimators installed, the same code as
  here; this folder's task modules are uploaded to them; the cache stays on this
  machine)

examples:
  python benchmarks/lasa_benchmark.py                    # quick: 104 fits, ~2 min on 2 cores
  python benchmarks/lasa_benchmark.py --full --out results/
  python benchmarks/lasa_benchmark.py --full --c-values 7 --split-c-values 7 --out /tmp/lasa_c7
  python benchmarks/lasa_benchmark.py --shapes Angle --c-values 2 --protocols all7
  python benchmarks/lasa_benchmark.py --dask-scheduler local   # quick, on a LocalCluster
"""


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true",
                      help="the default: shapes %s, C in %s, both protocols, every main "
                           "condition" % (" ".join(QUICK_SHAPES), QUICK_C))
    mode.add_argument("--full", action="store_true",
                      help="all 26 single shapes, C in %s (split protocol: C=7)" % FULL_C)
    parser.add_argument("--shapes", nargs="+", metavar="SHAPE", choices=lasa_shape_names("all"),
                        help="override the shapes (LASA names, e.g. Angle CShape)")
    parser.add_argument("--c-values", nargs="+", type=int, metavar="C",
                        help="override the C grid of the all7 protocol (quick: %s, full: %s)"
                             % (QUICK_C, FULL_C))
    parser.add_argument("--split-c-values", nargs="*", type=int, metavar="C",
                        help="C grid of the split protocol (default: --c-values in quick "
                             "mode, 7 in full mode)")
    parser.add_argument("--protocols", nargs="+", choices=list(PROTOCOLS),
                        default=list(PROTOCOLS),
                        help="protocols to run (default: both)")
    parser.add_argument("--conditions", nargs="+", choices=list(CONDITIONS), metavar="COND",
                        default=None,
                        help="run only these conditions (default: all; see below)")
    parser.add_argument("--seds-c-values", nargs="+", type=int, default=None, metavar="C",
                        help="run SEDS only at these C values of the all7 grid (default: "
                             "all); SEDS fits take ~1 min each at C=25 on a shared core")
    parser.add_argument("--mse-unknown-c", nargs="*", type=int, default=[7], metavar="C",
                        help="C values at which SEDS-unknown-mse is also run (both protocols; "
                             "default: 7; give none to skip it)")
    parser.add_argument("--subsample", type=int, default=2,
                        help="keep every k-th sample of each demonstration (default: 2)")
    parser.add_argument("--seed", type=int, default=0,
                        help="random_state of every estimator (default: 0)")
    parser.add_argument("--n-jobs", type=int, default=-1,
                        help="parallel worker processes (joblib; with --dask-scheduler local "
                             "the LocalCluster's workers); -1: every core (default)")
    parser.add_argument("--dask-scheduler", default=None, metavar="ADDRESS",
                        help="run every fit as a task on a dask.distributed cluster: a "
                             "scheduler address such as tcp://scheduler-host:8786, or 'local' "
                             "for a LocalCluster with one single-threaded worker process per "
                             "core (default: local joblib processes)")
    parser.add_argument("--out", default="lasa_benchmark_results", metavar="DIR",
                        help="output folder (default: lasa_benchmark_results)")
    parser.add_argument("--cache-dir", default=None, metavar="DIR",
                        help="per-fit JSON cache (default: OUT/cache)")
    parser.add_argument("--no-cache", action="store_true",
                        help="run every fit; neither read nor write the cache")
    parser.add_argument("--fig2-shapes", nargs="*", default=None, metavar="SHAPE",
                        help="shapes of Fig. 2, at most 4 (default: those of %s that are run)"
                             % " ".join(FIG2_SHAPES))
    parser.add_argument("--no-figures", action="store_true",
                        help="skip fig1_lasa_vs_C.png and fig2_streamlines.png")
    return parser


def parse_args(argv):
    return build_parser().parse_args(argv)


def main(argv=None):
    """Run the benchmark with command-line arguments ``argv``; returns the rows."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    t_start = time.perf_counter()
    full = args.full
    shapes = args.shapes or (lasa_shape_names("single") if full else QUICK_SHAPES)
    c_values = args.c_values or (FULL_C if full else QUICK_C)
    if args.split_c_values is not None:
        split_c = args.split_c_values
    else:
        split_c = [7] if full else c_values
    mse_c = [c for c in args.mse_unknown_c if c in c_values]
    args.mse_unknown_c = mse_c
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    tasks = make_tasks(shapes, c_values, split_c, args.protocols, args.subsample, args.seed,
                       mse_c, args.seds_c_values, conditions=args.conditions)
    if not tasks:
        raise SystemExit("no fits to run: check --conditions, --c-values and --protocols")
    print(f"LASA benchmark ({'full' if full else 'quick'}): {len(shapes)} "
          f"shape{'s' if len(shapes) != 1 else ''}, C={c_values}, "
          f"split C={split_c if 'split' in args.protocols else '-'}, {len(tasks)} fits -> {out}",
          flush=True)
    cache = Path(args.cache_dir) if args.cache_dir else out / "cache"

    def log(line):
        print(line, flush=True)

    written = [out / "lasa_results.csv", out / "summary.md"]
    with Executor(args.dask_scheduler, args.n_jobs, log=log) as executor:
        where = executor.describe()
        try:
            rows, n_reused = run_tasks(tasks, cache, executor, use_cache=not args.no_cache,
                                       log=log)
        except KeyboardInterrupt:
            if args.no_cache:
                raise SystemExit("interrupted (--no-cache: nothing was kept)") from None
            raise SystemExit(f"interrupted: the finished fits are cached in {cache.resolve()}; "
                             "run the same command again to resume") from None
        write_csv(rows, written[0])
        if not args.no_figures:
            if any(r["protocol"] == "all7" for r in rows):
                written.append(out / "fig1_lasa_vs_C.png")
                figure1(rows, written[-1])
            else:
                log("Fig. 1 skipped: it shows protocol all7, which was not run")
            fig2 = args.fig2_shapes or [s for s in FIG2_SHAPES if s in shapes] or shapes[:4]
            fig2_c = FIG2_C if FIG2_C in c_values else max(c_values)
            specs = figure2_specs(fig2[:4], C=fig2_c, subsample=args.subsample, seed=args.seed)
            log(f"fitting the {len(specs)} models of Fig. 2 on {where}")
            models = {}
            for k, (spec, model) in enumerate(
                    executor.map_unordered(fit_model, specs, name="fig2"), start=1):
                models[spec] = model
                log(f"Fig. 2: {k} of {len(specs)} models fitted")
            log("drawing Fig. 2 (streamlines of each model)")
            written.append(out / "fig2_streamlines.png")
            figure2({s: models[s] for s in specs}, written[-1], C=fig2_c,
                    subsample=args.subsample)
    command = "python benchmarks/lasa_benchmark.py " + " ".join(argv)
    write_summary(rows, written[1], command=command.strip(), args=args,
                  wall_time=time.perf_counter() - t_start, machine=machine_description(),
                  executor=where, n_reused=n_reused)
    # the summary on the console, without its glossary of the CSV's columns (in the file)
    text, heading, _ = (out / "summary.md").read_text().partition(COLUMNS_HEADING)
    print(text.rstrip() + (f"\n\n(the CSV's columns are explained in {written[1]})"
                           if heading else ""))
    print("wrote:")
    for path in written:
        print(f"  {path}")
    return rows


if __name__ == "__main__":
    main()
