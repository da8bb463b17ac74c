"""Reproduce the LASA evaluation of Medina & Billard (CoRL 2017, §2.4, Fig. 1 and Fig. 2).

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

``--full`` runs all 26 shapes with C in {1, 3, 5, 7, 10, 15, 20, 25} for the
``all7`` protocol and C=7 for ``split`` (``--split-c-values``); ``--seds-c-values``
restricts SEDS to part of that grid (a SEDS fit takes about a minute at C=25 on a
shared core, see docs/results.rst for the committed run's grid). It runs in parallel on
every core (``--n-jobs``) through :class:`joblib.Parallel`, printing progress
with an ETA. Every finished fit is cached as one JSON file under
``OUT/cache/`` (or ``--cache-dir``; keyed by shape, condition, C, protocol, subsample and seed),
so an interrupted run resumes where it stopped; delete the directory to
recompute.

On a cluster, run the same tasks through a joblib backend, e.g. dask::

    from dask.distributed import Client
    import joblib
    import lasa_benchmark
    client = Client("scheduler-address:8786")
    client.upload_file("benchmarks/lasa_benchmark.py")  # workers import it too
    with joblib.parallel_config(backend="dask"):
        lasa_benchmark.main(["--full", "--out", "results/"])

(``main`` only opens its own ``joblib.Parallel``; an enclosing
``parallel_config`` selects the backend; the cache directory must then be on
a file system the workers share.)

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
import csv  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import joblib  # noqa: E402
import numpy as np  # noqa: E402

from lpv_estimators import SEDSRegressor, StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402
from lpv_estimators.metrics import (  # noqa: E402
    attractor_error, dtw_distance, swept_error_area, velocity_rmse,
)

QUICK_SHAPES = ["Angle", "CShape", "GShape", "Sshape"]
QUICK_C = [3, 7]
FULL_C = [1, 3, 5, 7, 10, 15, 20, 25]
FIG2_SHAPES = ["Angle", "CShape", "GShape", "Sshape"]
FIG2_C = 7
FIG2_CONDITIONS = ["SEDS-unknown", "LPV-EM-unknown", "LPV-EM-P-unknown"]  # the rows of Fig. 2
FIG2_LABELS = {"SEDS-unknown": "likelihood", "LPV-EM-unknown": "identity P",
               "LPV-EM-P-unknown": "learned P"}
PROTOCOLS = {"all7": (range(7), range(7)), "split": (range(4), range(4, 7))}
# condition -> (method, attractor known?, SEDS objective, LPV-EM lyapunov form)
CONDITIONS = {
    "SEDS-known": ("SEDS", True, "mse", None),
    "SEDS-unknown": ("SEDS", False, "likelihood", None),
    "LPV-EM-known": ("LPV-EM", True, None, "identity"),
    "LPV-EM-unknown": ("LPV-EM", False, None, "identity"),
    "LPV-EM-P-known": ("LPV-EM", True, None, "learned"),
    "LPV-EM-P-unknown": ("LPV-EM", False, None, "learned"),
    "SEDS-unknown-mse": ("SEDS", False, "mse", None),
}
# The paper's four conditions: its claims are evaluated on these.
PAPER_CONDITIONS = ["SEDS-known", "SEDS-unknown", "LPV-EM-known", "LPV-EM-unknown"]
MAIN_CONDITIONS = PAPER_CONDITIONS + ["LPV-EM-P-known", "LPV-EM-P-unknown"]
# learned-P condition -> its identity-form counterpart
LEARNED_VS_IDENTITY = {"LPV-EM-P-known": "LPV-EM-known", "LPV-EM-P-unknown": "LPV-EM-unknown"}
ROLLOUT_HORIZON = 10.0  # convergence: integrate on (LSODA) for this many demo durations
CONVERGENCE_TOL = 1.0  # mm from the model's attractor
ARRIVAL_HORIZON = 20.0  # arrival ratio: Euler rollouts for at most this many demo durations
FAR_DISTANCE = 150.0  # mm beyond the training states' bounding box
CACHE_VERSION = 2

FIELDS = [
    "shape", "condition", "method", "attractor_known", "objective", "C", "protocol",
    "subsample", "seed", "n_train", "n_test", "velocity_error", "velocity_error_train",
    "attractor_error", "attractor_x", "attractor_y", "fit_time", "n_iter", "fit_converged",
    "stability_margin", "eps", "certified", "dtw_mean", "dtw_normalized_mean", "sea_mean",
    "n_rollouts", "n_rollouts_converged", "rollouts_converged", "final_distance_max",
    "final_goal_distance_max", "arrival_ratio_max", "far_starts_converged",
    "far_final_distance_max", "lyapunov", "n_warnings", "error",
]


_LASA_CACHE = {}


def _lasa(shape, subsample):
    # A plain dict, not functools.lru_cache: loky pickles __main__ functions by
    # value, and an lru_cache wrapper defined in __main__ does not unpickle.
    key = (shape, subsample)
    if key not in _LASA_CACHE:
        _LASA_CACHE[key] = load_lasa(shape, subsample=subsample)
    return _LASA_CACHE[key]


def make_estimator(condition, C, attractor, seed):
    """The estimator of one condition (``attractor`` is the true goal)."""
    method, known, objective, lyapunov = CONDITIONS[condition]
    att = np.asarray(attractor, dtype=float) if known else None
    if method == "SEDS":
        return SEDSRegressor(n_components=C, attractor=att, objective=objective,
                             random_state=seed)
    return StableLPVRegressor(n_components=C, attractor=att, lyapunov=lyapunov,
                              random_state=seed)


def _demos(lasa, which):
    out = []
    for k in which:
        m = lasa.sequence_ids == k
        out.append((lasa.data[m], lasa.target[m], lasa.time[m]))
    return out


def _velocity_fn(model):
    # The fitted policy's batched velocity (the quasi-LPV dynamics that
    # ``simulate`` integrates) skips predict's per-call input validation, which
    # dominates for a handful of states per step.
    policy = model.policy_
    if not policy.is_quasi_lpv:
        return model.predict
    return lambda x: policy.velocity(x, x)


def rollouts(model, demos):
    """RK4 rollouts from every demo's start, each at its own time step, for its length.

    Returns a list of arrays, one ``(len(demo), n_state)`` rollout per demo.
    ``simulate`` takes one time step for all starts; LASA demos of one shape
    have time steps up to 40% apart, hence this per-row integrator.
    """
    f = _velocity_fn(model)
    x = np.array([d[0][0] for d in demos], dtype=float)
    dt = np.array([float(np.median(np.diff(d[2]))) for d in demos])[:, None]
    n = max(len(d[0]) for d in demos)
    path = np.empty((n, len(demos), x.shape[1]))
    path[0] = x
    with np.errstate(all="ignore"):
        for t in range(1, n):
            k1 = f(x)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            if not np.all(np.isfinite(x)):
                x = np.where(np.isfinite(x), x, np.inf)
            path[t] = x
    return [path[:len(d[0]), i] for i, d in enumerate(demos)]


def _settle(model, x0, horizon, stop_within=None):
    """Integrate from ``x0`` (n_starts, n) for ``horizon`` seconds (LSODA); the end states.

    With ``stop_within`` (mm), integration stops early once every state is
    within that distance of the model's attractor.
    """
    from scipy.integrate import solve_ivp

    f = _velocity_fn(model)
    shape = np.shape(x0)
    if not np.all(np.isfinite(x0)):
        return np.full(shape, np.inf)
    events = None
    if stop_within is not None:
        goal = np.asarray(model.attractor_, dtype=float)

        def arrived(t, z):
            return np.max(np.linalg.norm(z.reshape(shape) - goal, axis=1)) - stop_within
        arrived.terminal = True
        events = arrived
    with np.errstate(all="ignore"):
        sol = solve_ivp(lambda t, z: f(z.reshape(shape)).ravel(), (0.0, horizon),
                        np.ravel(x0), method="LSODA", rtol=1e-6, atol=1e-6, events=events)
    if not sol.success:
        return np.full(shape, np.inf)
    return sol.y[:, -1].reshape(shape)


def arrival_ratios(model, demos, *, tol=CONVERGENCE_TOL, horizon=ARRIVAL_HORIZON):
    """Per demo: first arrival within ``tol`` mm of the model's attractor / the demo's duration.

    Explicit Euler from the demo's start at the demo's own median time step,
    for at most ``horizon`` demo durations (``inf`` if not there by then).
    """
    f = _velocity_fn(model)
    goal = np.asarray(model.attractor_, dtype=float)
    x = np.array([d[0][0] for d in demos], dtype=float)
    dt = np.array([float(np.median(np.diff(d[2]))) for d in demos])
    duration = np.array([float(d[2][-1] - d[2][0]) for d in demos])
    max_steps = np.ceil(horizon * duration / dt).astype(int)
    arrival = np.full(len(demos), np.inf)
    done = np.linalg.norm(x - goal, axis=1) < tol
    arrival[done] = 0.0
    with np.errstate(all="ignore"):
        for k in range(1, int(max_steps.max()) + 1):
            if done.all():
                break
            x = x + dt[:, None] * f(x)
            dist = np.linalg.norm(x - goal, axis=1)
            new = ~done & (dist < tol) & (k <= max_steps)
            arrival[new] = k * dt[new]
            done |= new | (k >= max_steps) | ~np.isfinite(dist)
    return arrival / duration


def far_starts(X_train, distance=FAR_DISTANCE):
    """The 3 far starts: ``distance`` mm from the training states' bounding box.

    Right of the box at mid height, above it at mid width, and beyond its
    lower-left corner on the diagonal (further dimensions at the box centre).
    """
    lo, hi = np.min(X_train, axis=0), np.max(X_train, axis=0)
    mid = 0.5 * (lo + hi)
    starts = np.tile(mid, (3, 1))
    starts[0, 0] = hi[0] + distance
    starts[1, 1] = hi[1] + distance
    starts[2, :2] = lo[:2] - distance / np.sqrt(2.0)
    return starts


def far_start_metrics(model, X_train, demos):
    """Convergence of the 3 far starts (LSODA, ``ROLLOUT_HORIZON`` longest-demo durations)."""
    horizon = ROLLOUT_HORIZON * max(float(d[2][-1] - d[2][0]) for d in demos)
    ends = _settle(model, far_starts(X_train), horizon, stop_within=0.5 * CONVERGENCE_TOL)
    final = np.linalg.norm(ends - model.attractor_, axis=1)
    final = np.where(np.isfinite(final), final, np.inf)
    return dict(far_starts_converged=bool(np.all(final < CONVERGENCE_TOL)),
                far_final_distance_max=float(final.max()))


def rollout_metrics(model, demos):
    """DTW, swept area and convergence of rollouts from the demos' starts."""
    paths = rollouts(model, demos)
    dtws, dtwn, seas = [], [], []
    for (x, _, _), path in zip(demos, paths):
        if np.all(np.isfinite(path)):
            dtws.append(dtw_distance(x, path))
            dtwn.append(dtws[-1] / (2 * len(x)))
            seas.append(swept_error_area(x, path))
        else:
            dtws.append(np.inf), dtwn.append(np.inf), seas.append(np.inf)
    horizon = ROLLOUT_HORIZON * max(float(d[2][-1] - d[2][0]) for d in demos)
    ends = _settle(model, np.array([p[-1] for p in paths]), horizon)
    final = np.linalg.norm(ends - model.attractor_, axis=1)
    goal = np.linalg.norm(ends, axis=1)
    final = np.where(np.isfinite(final), final, np.inf)
    ok = final < CONVERGENCE_TOL
    arrival = arrival_ratios(model, demos)
    return dict(
        dtw_mean=float(np.mean(dtws)), dtw_normalized_mean=float(np.mean(dtwn)),
        sea_mean=float(np.mean(seas)), n_rollouts=len(ok), n_rollouts_converged=int(ok.sum()),
        rollouts_converged=bool(ok.all()), final_distance_max=float(final.max()),
        final_goal_distance_max=float(np.where(np.isfinite(goal), goal, np.inf).max()),
        arrival_ratio_max=float(np.max(arrival)),
    )


def run_task(task):
    """Fit one (shape, condition, C, protocol) and measure it; returns a CSV row."""
    shape, condition, C, protocol, subsample, seed = (
        task[k] for k in ("shape", "condition", "C", "protocol", "subsample", "seed"))
    method, known, objective, lyapunov = CONDITIONS[condition]
    lasa = _lasa(shape, subsample)
    train_ids, test_ids = PROTOCOLS[protocol]
    tr = np.isin(lasa.sequence_ids, list(train_ids))
    te = np.isin(lasa.sequence_ids, list(test_ids))
    row = dict(task, method=method, attractor_known=known, objective=objective or "",
               lyapunov=lyapunov or "identity", n_train=int(tr.sum()), n_test=int(te.sum()),
               error="")
    model = make_estimator(condition, C, lasa.attractor, seed)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            model.fit(lasa.data[tr], lasa.target[tr])
            fit_time = time.perf_counter() - t0
        row.update(
            fit_time=fit_time, n_warnings=len(caught),
            velocity_error=velocity_rmse(lasa.target[te], model.predict(lasa.data[te])),
            velocity_error_train=velocity_rmse(lasa.target[tr], model.predict(lasa.data[tr])),
            attractor_error=attractor_error(lasa.attractor, model.attractor_),
            attractor_x=float(model.attractor_[0]), attractor_y=float(model.attractor_[1]),
            n_iter=int(getattr(model, "n_iter_", -1)),
            fit_converged=bool(getattr(model, "converged_", False)),
            stability_margin=float(model.stability_margin_), eps=float(model.eps),
            certified=bool(model.stability_margin_ >= model.eps),
        )
        test_demos = _demos(lasa, test_ids)
        row.update(rollout_metrics(model, test_demos))
        row.update(far_start_metrics(model, lasa.data[tr], test_demos))
    except Exception as exc:  # a failed fit is a result, not a crash
        row["error"] = f"{type(exc).__name__}: {exc}"[:300]
    return row


def task_key(task):
    return (f"{task['shape']}__{task['condition']}__C{task['C']:02d}__{task['protocol']}"
            f"__sub{task['subsample']}__seed{task['seed']}")


def run_and_cache(task, cache_dir):
    row = run_task(task)
    path = Path(cache_dir) / f"{task_key(task)}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(dict(row, cache_version=CACHE_VERSION)))
    os.replace(tmp, path)  # atomic: an interrupted write never leaves a half file
    return row


def load_cached(task, cache_dir):
    path = Path(cache_dir) / f"{task_key(task)}.json"
    if not path.exists():
        return None
    try:
        row = json.loads(path.read_text())
    except ValueError:
        return None
    if row.pop("cache_version", None) != CACHE_VERSION:
        return None
    return row


def make_tasks(shapes, c_values, split_c_values, protocols, subsample, seed, mse_unknown_c,
               seds_c_values=None):
    tasks = []
    for protocol in protocols:
        cs = c_values if protocol == "all7" else split_c_values
        for shape in shapes:
            for C in cs:
                conds = list(MAIN_CONDITIONS)
                if C in mse_unknown_c:
                    conds.append("SEDS-unknown-mse")
                if protocol == "all7" and seds_c_values is not None \
                        and C not in seds_c_values:
                    conds = [c for c in conds if not c.startswith("SEDS")]
                for condition in conds:
                    tasks.append(dict(shape=shape, condition=condition, C=int(C),
                                      protocol=protocol, subsample=subsample, seed=seed))
    return tasks


def _expected_cost(task):
    # SEDS is ~5-10x slower and grows ~C^1.5; used only to start long fits first.
    w = 6.0 if task["condition"].startswith("SEDS") else 1.0
    return w * task["C"] ** 1.5


def _fmt_time(s):
    return str(datetime.timedelta(seconds=int(round(s))))


def run_tasks(tasks, cache_dir, n_jobs, log=print):
    """Run (or load from cache) every task, in parallel; returns the rows."""
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    rows, todo = [], []
    for task in tasks:
        row = load_cached(task, cache_dir)
        (rows.append(row) if row is not None else todo.append(task))
    if rows:
        log(f"{len(rows)} of {len(tasks)} fits loaded from the cache {cache_dir}")
    if not todo:
        return rows
    todo.sort(key=_expected_cost, reverse=True)
    n_workers = joblib.cpu_count() if n_jobs in (None, -1) else n_jobs
    log(f"running {len(todo)} fits on {n_workers} worker(s)")
    t0 = time.perf_counter()
    parallel = joblib.Parallel(n_jobs=n_jobs, return_as="generator_unordered")
    done_cost, total_cost = 0.0, sum(_expected_cost(t) for t in todo)
    for k, row in enumerate(parallel(joblib.delayed(run_and_cache)(t, cache_dir)
                                     for t in todo), 1):
        rows.append(row)
        done_cost += _expected_cost(row)
        elapsed = time.perf_counter() - t0
        eta = elapsed * (total_cost - done_cost) / max(done_cost, 1e-9)
        status = f"FAILED ({row['error']})" if row.get("error") else f"{row['fit_time']:.2f} s"
        log(f"[{k:4d}/{len(todo)}] {100 * k / len(todo):5.1f}%  elapsed {_fmt_time(elapsed)}"
            f"  eta ~{_fmt_time(eta)}  {row['shape']} {row['condition']} C={row['C']}"
            f" {row['protocol']}: {status}")
    return rows


def write_csv(rows, path):
    order = {c: i for i, c in enumerate(CONDITIONS)}
    rows = sorted(rows, key=lambda r: (r["protocol"] != "all7", r["shape"],
                                       order[r["condition"]], r["C"]))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})


# --------------------------------------------------------------------------- analysis

def _values(rows, key, **match):
    out = []
    for r in rows:
        if all(r.get(k) == v for k, v in match.items()) and not r.get("error"):
            v = r.get(key)
            if v is not None and v != "":
                out.append(float(v))
    return np.array(out)


def _paired(rows, key, cond_a, cond_b, **match):
    """Paired values of ``key`` for two conditions, matched on shape, C and protocol."""
    index = {}
    for r in rows:
        if r.get("error") or not all(r.get(k) == v for k, v in match.items()):
            continue
        index[(r["shape"], r["C"], r["protocol"], r["condition"])] = float(r[key])
    a, b = [], []
    for (s, C, p, c), v in index.items():
        if c == cond_a and (s, C, p, cond_b) in index:
            a.append(v)
            b.append(index[(s, C, p, cond_b)])
    return np.array(a), np.array(b)


def _med_iqr(v, fmt="{:.2f}", keep_inf=False):
    """Median [interquartile range]; non-finite values are dropped unless ``keep_inf``.

    With ``keep_inf`` (the arrival ratio, where inf means "never arrived"),
    +inf counts as the largest value and a quantile that reaches it prints inf.
    """
    if keep_inf:
        v = np.where(np.isposinf(v), 1e300, v) if len(v) else v
    v = v[np.isfinite(v)] if len(v) else v
    if len(v) == 0:
        return "n/a"
    q = np.percentile(v, [25, 50, 75])
    q1, q2, q3 = (fmt.format(x) if x < 1e299 else "inf" for x in q)
    return f"{q2} [{q1}, {q3}]"


def _wilcoxon_p(a, b):
    try:
        from scipy.stats import wilcoxon
        d = a - b
        if len(d) < 6 or np.all(d == 0):
            return float("nan")
        return float(wilcoxon(a, b).pvalue)
    except Exception:
        return float("nan")


def _fmt_p(p):
    return "n/a (too few pairs)" if not np.isfinite(p) else f"{p:.1g}"


def evaluate_claims(rows):
    """The paper's four claims, each with the evidence and a verdict."""
    claims = []
    p1 = [r for r in rows if r["protocol"] == "all7" and not r.get("error")]
    cs = sorted({r["C"] for r in p1})

    # (1) attractor known: SEDS has the lowest velocity error.
    wins, details = 0, []
    for C in cs:
        med = {c: np.median(_values(p1, "velocity_error", condition=c, C=C))
               for c in PAPER_CONDITIONS
               if len(_values(p1, "velocity_error", condition=c, C=C))}
        if "SEDS-known" not in med:
            continue
        best = min(med, key=med.get)
        wins += best == "SEDS-known"
        details.append(f"C={C}: {best} ({med[best]:.2f})" + (
            "" if best == "SEDS-known" else
            f", SEDS-known {med.get('SEDS-known', float('nan')):.2f}"))
    a, b = _paired(p1, "velocity_error", "SEDS-known", "LPV-EM-known")
    frac = float(np.mean(a < b)) if len(a) else float("nan")
    share = wins / max(len(details), 1)
    verdict = ("supported" if share >= 0.75 and frac >= 0.6 else
               "partly supported" if share >= 0.5 or frac >= 0.5 else "not supported")
    claims.append(dict(
        claim="(1) With the attractor known, SEDS has the lowest velocity error.",
        verdict=verdict,
        evidence=(f"SEDS-known has the lowest median velocity error at {wins} of {len(details)} "
                  f"C values ({'; '.join(details)}); per (shape, C) it beats LPV-EM-known in "
                  f"{100 * frac:.0f}% of {len(a)} pairs (Wilcoxon p={_fmt_p(_wilcoxon_p(a, b))})."),
    ))

    # (2) LPV-EM unknown almost as accurate as known.
    a, b = _paired(p1, "velocity_error", "LPV-EM-unknown", "LPV-EM-known")
    ratio = a / b if len(a) else np.array([np.nan])
    med_r = float(np.median(ratio))
    q1, q3 = np.percentile(ratio, [25, 75])
    verdict = ("supported" if abs(med_r - 1) <= 0.05 and q3 <= 1.15 else
               "partly supported" if abs(med_r - 1) <= 0.15 else "not supported")
    claims.append(dict(
        claim="(2) LPV-EM with unknown attractor is almost as accurate as with it known.",
        verdict=verdict,
        evidence=(f"velocity error ratio unknown/known, paired over {len(a)} (shape, C): median "
                  f"{med_r:.3f} (IQR {q1:.3f}-{q3:.3f}, max {np.max(ratio):.2f}); "
                  f"threshold for 'almost as accurate': median within 5%."),
    ))

    # (3) LPV-EM trains significantly faster than SEDS.
    parts, ratios, pvals = [], [], []
    for att in ("known", "unknown"):
        a, b = _paired(p1, "fit_time", f"SEDS-{att}", f"LPV-EM-{att}")
        if not len(a):
            continue
        r = a / b
        ratios.append(r)
        pvals.append(_wilcoxon_p(a, b))
        parts.append(f"attractor {att}: SEDS/LPV-EM time ratio median {np.median(r):.1f}x "
                     f"(IQR {np.percentile(r, 25):.1f}-{np.percentile(r, 75):.1f}), LPV-EM "
                     f"faster in {100 * np.mean(r > 1):.0f}% of {len(r)} pairs, "
                     f"Wilcoxon p={_fmt_p(pvals[-1])}")
    allr = np.concatenate(ratios) if ratios else np.array([np.nan])
    sig = all(np.isfinite(p) and p < 0.01 for p in pvals) if pvals else False
    verdict = ("supported" if np.median(allr) >= 2 and np.mean(allr > 1) >= 0.8 and sig else
               "partly supported" if np.median(allr) > 1 else "not supported")
    by_c = []
    for C in cs:
        s = _values(p1, "fit_time", condition="SEDS-unknown", C=C)
        lp = _values(p1, "fit_time", condition="LPV-EM-unknown", C=C)
        if len(s) and len(lp):
            by_c.append(f"C={C}: {np.median(s) / np.median(lp):.1f}x")
    claims.append(dict(
        claim="(3) LPV-EM trains significantly faster than SEDS.",
        verdict=verdict,
        evidence="; ".join(parts) + ". Median-time ratio (unknown attractor) by C: "
                 + ", ".join(by_c) + ".",
    ))

    # (4) attractor unknown: LPV-EM's attractor error clearly lower than SEDS's.
    a, b = _paired(p1, "attractor_error", "LPV-EM-unknown", "SEDS-unknown")
    am, bm = _paired(p1, "attractor_error", "LPV-EM-unknown", "SEDS-unknown-mse")
    p = _wilcoxon_p(a, b)
    verdict = ("supported" if len(a) and np.median(a) <= 0.5 * np.median(b)
               and np.mean(a < b) >= 0.8 and np.isfinite(p) and p < 0.01 else
               "partly supported" if len(a) and np.median(a) < np.median(b) else
               "not supported")
    ev = (f"median attractor error LPV-EM-unknown {np.median(a):.2f} mm vs SEDS-unknown "
          f"(likelihood) {np.median(b):.2f} mm over {len(a)} (shape, C) pairs; LPV-EM lower in "
          f"{100 * np.mean(a < b):.0f}% (Wilcoxon p={_fmt_p(p)})") if len(a) else "no data"
    if len(am):
        ev += (f"; vs SEDS-unknown-mse {np.median(bm):.2f} mm at the same (shape, C) "
               f"(LPV-EM {np.median(am):.2f} mm; lower in {100 * np.mean(am < bm):.0f}% "
               f"of {len(am)})")
    claims.append(dict(
        claim="(4) With the attractor unknown, LPV-EM's attractor error is clearly lower "
              "than SEDS's.",
        verdict=verdict, evidence=ev + ".",
    ))

    # A further statement of §2.4 (not one of the four): attractor unknown, LPV-EM's
    # velocity error is clearly lower than SEDS's (the paper's SEDS minimized the MSE).
    parts = []
    for other in ("SEDS-unknown", "SEDS-unknown-mse"):
        a, b = _paired(p1, "velocity_error", "LPV-EM-unknown", other)
        if len(a):
            parts.append(f"vs {other}: LPV-EM-unknown median {np.median(a):.2f} vs "
                         f"{np.median(b):.2f} mm/s, lower in {100 * np.mean(a < b):.0f}% of "
                         f"{len(a)} pairs")
    am, bm = _paired(p1, "velocity_error", "LPV-EM-unknown", "SEDS-unknown-mse")
    if len(am):
        verdict = ("supported" if np.mean(am < bm) >= 0.8 else
                   "partly supported" if np.mean(am < bm) >= 0.5 else "not supported")
    else:
        verdict = "not tested"
    claims.append(dict(
        claim="(extra, §2.4) With the attractor unknown, LPV-EM's velocity error is clearly "
              "lower than SEDS-mse's.",
        verdict=verdict, evidence="; ".join(parts) + "." if parts else "no data.",
    ))
    return claims


def _table(rows, protocol, C, conditions):
    lines = ["| condition | velocity error (mm/s) | attractor error (mm) | fit time (s) | "
             "DTW (mm) | swept area (mm²) | arrival ratio | certified | "
             "all rollouts converged | far starts converged | failed |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in conditions:
        sel = [r for r in rows if r["protocol"] == protocol and r["C"] == C
               and r["condition"] == c]
        ok = [r for r in sel if not r.get("error")]
        if not sel:
            continue

        def v(key):
            return np.array([float(r[key]) for r in ok])
        cert = sum(_truthy(r["certified"]) for r in ok)
        conv = sum(_truthy(r["rollouts_converged"]) for r in ok)
        far = sum(_truthy(r.get("far_starts_converged")) for r in ok)
        lines.append(
            f"| {c} | {_med_iqr(v('velocity_error'))} | "
            f"{_med_iqr(v('attractor_error')) if not CONDITIONS[c][1] else '0 (given)'} | "
            f"{_med_iqr(v('fit_time'), '{:.3g}')} | {_med_iqr(v('dtw_mean'), '{:.0f}')} | "
            f"{_med_iqr(v('sea_mean'), '{:.0f}')} | "
            f"{_med_iqr(v('arrival_ratio_max'), keep_inf=True)} | "
            f"{cert}/{len(ok)} | {conv}/{len(ok)} | {far}/{len(ok)} | {len(sel) - len(ok)} |")
    return lines


def _truthy(v):
    # Rows come as Python values (fits, cache) or as CSV strings.
    return v is True or (isinstance(v, str) and v == "True")


LVI_METRICS = [("dtw_mean", "DTW (mm)", "{:.0f}"), ("sea_mean", "swept area (mm²)", "{:.0f}"),
               ("velocity_error", "velocity error (mm/s)", "{:.2f}"),
               ("attractor_error", "attractor error (mm)", "{:.2f}"),
               ("fit_time", "fit time (s)", "{:.3g}"),
               ("arrival_ratio_max", "arrival ratio", "{:.2f}")]


def learned_vs_identity(rows):
    """Paired comparison of the learned-P conditions with their identity-form counterparts.

    One dict per (protocol, pair, metric): medians of both forms over the
    (shape, C) pairs, the share of pairs where the learned form is lower, and
    the paired Wilcoxon p-value.
    """
    out = []
    for protocol in PROTOCOLS:
        for learned, identity in LEARNED_VS_IDENTITY.items():
            for key, label, fmt in LVI_METRICS:
                if key == "attractor_error" and CONDITIONS[learned][1]:
                    continue  # 0 by construction
                a, b = _paired(rows, key, learned, identity, protocol=protocol)
                fin = np.isfinite(a) & np.isfinite(b)  # pairs with a diverged/never-arrived value
                # are left out (and counted out of "pairs")
                a, b = a[fin], b[fin]
                if not len(a):
                    continue
                out.append(dict(protocol=protocol, learned=learned, identity=identity,
                                key=key, label=label, fmt=fmt, n=len(a),
                                median_identity=float(np.median(b)),
                                median_learned=float(np.median(a)),
                                learned_lower=float(np.mean(a < b)),
                                p=_wilcoxon_p(a, b)))
    return out


def _lvi_table(rows):
    lines = ["| protocol | learned vs identity | metric | identity median | learned median | "
             "learned lower in | pairs | Wilcoxon p |", "|---|---|---|---|---|---|---|---|"]
    for d in learned_vs_identity(rows):
        lines.append(
            f"| {d['protocol']} | {d['learned']} vs {d['identity']} | {d['label']} | "
            f"{d['fmt'].format(d['median_identity'])} | {d['fmt'].format(d['median_learned'])} | "
            f"{100 * d['learned_lower']:.0f}% | {d['n']} | {_fmt_p(d['p'])} |")
    return lines


def _by_c_table(rows, key, conditions, fmt):
    cs = sorted({r["C"] for r in rows if r["protocol"] == "all7"})
    lines = ["| condition | " + " | ".join(f"C={C}" for C in cs) + " |",
             "|---|" + "---|" * len(cs)]
    for c in conditions:
        cells = []
        for C in cs:
            v = _values(rows, key, condition=c, C=C, protocol="all7")
            cells.append(fmt.format(np.median(v)) if len(v) else "")
        if any(cells):
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return lines


def write_summary(rows, path, *, command, args, wall_time, machine):
    shapes = sorted({r["shape"] for r in rows})
    cs = sorted({r["C"] for r in rows if r["protocol"] == "all7"})
    seds_cs = sorted({r["C"] for r in rows if r["protocol"] == "all7"
                      and r["condition"] == "SEDS-known"})
    split_cs = sorted({r["C"] for r in rows if r["protocol"] == "split"})
    table_c = 7 if 7 in cs else cs[len(cs) // 2]
    n_fail = sum(bool(r.get("error")) for r in rows)
    out = [
        "# LASA benchmark: LPV-EM vs SEDS (Medina & Billard 2017, §2.4)", "",
        f"- command: `{command}`",
        f"- date: {datetime.datetime.now().isoformat(timespec='minutes')}; machine: {machine}",
        f"- wall time of this invocation: {_fmt_time(wall_time)} (cached fits are not re-run); "
        f"sum of all fit times {_fmt_time(sum(float(r.get('fit_time') or 0) for r in rows))}",
        f"- {len(shapes)} shapes, subsample={args.subsample} (samples kept: one in "
        f"{args.subsample}), seed {args.seed}; "
        f"C in {cs} (protocol all7; SEDS at C in {seds_cs}), C in {split_cs} (protocol split); "
        f"{len(rows)} fits, {n_fail} failed",
        "- conditions: SEDS-known (objective mse, as in the paper), SEDS-unknown (objective "
        "likelihood: SEDS-mse is poorly posed with the attractor unknown), LPV-EM-known, "
        "LPV-EM-unknown (lyapunov='identity', the paper's A + A^T >= eps I), LPV-EM-P-known, "
        "LPV-EM-P-unknown (lyapunov='learned': A^T P + P A >= eps P with P learned); "
        + (f"SEDS-unknown-mse at C in {sorted(set(args.mse_unknown_c))} for comparison"
         if args.mse_unknown_c else "SEDS-unknown-mse not run"),
        f"- rollouts: RK4 from each test demo's start at its own time step for its duration "
        f"(DTW, swept area); convergence = within {CONVERGENCE_TOL} mm of the model's "
        f"attractor after {ROLLOUT_HORIZON:g} demo durations",
        f"- arrival ratio: Euler rollout from each test demo's start at its own median time "
        f"step, first time within {CONVERGENCE_TOL} mm of the model's attractor / the demo's "
        f"duration, max over demos (inf: not within {ARRIVAL_HORIZON:g} durations)",
        f"- far starts: 3 starts {FAR_DISTANCE:g} mm from the training states' bounding box "
        f"(right of it, above it, beyond its lower-left corner), LSODA for "
        f"{ROLLOUT_HORIZON:g} demo durations; converged = all within {CONVERGENCE_TOL} mm of "
        f"the model's attractor",
        "- cells: median [interquartile range] over shapes", "",
        f"## Protocol all7 (train and test on all 7 demos), C={table_c}", "",
        *_table(rows, "all7", table_c, CONDITIONS), "",
    ]
    if split_cs:
        sc = 7 if 7 in split_cs else split_cs[0]
        out += [f"## Protocol split (train on demos 1-4, test on demos 5-7), C={sc}", "",
                *_table(rows, "split", sc, CONDITIONS), ""]
    out += ["## Median velocity error (mm/s) against C, protocol all7", "",
            *_by_c_table(rows, "velocity_error", CONDITIONS, "{:.2f}"), "",
            "## Median fit time (s) against C, protocol all7", "",
            *_by_c_table(rows, "fit_time", CONDITIONS, "{:.3g}"), "",
            "## Median attractor error (mm) against C, protocol all7", "",
            *_by_c_table(rows, "attractor_error",
                         [c for c in CONDITIONS if not CONDITIONS[c][1]], "{:.2f}"), "",
            "## Learned vs identity Lyapunov function (paired over shape and C)", "",
            "LPV-EM with lyapunov='learned' against the same condition with "
            "lyapunov='identity', matched on shape, C and protocol; median over the pairs, the "
            "share of pairs where the learned form is lower, and the paired Wilcoxon "
            "signed-rank p-value.", "",
            *_lvi_table(rows), "",
            "## The paper's four claims (identity-form LPV-EM)", ""]
    for cl in evaluate_claims(rows):
        out += [f"**{cl['claim']}** — *{cl['verdict']}*. {cl['evidence']}", ""]
    fails = [r for r in rows if r.get("error")]
    if fails:
        out += ["## Failed fits", ""] + [
            f"- {r['shape']} {r['condition']} C={r['C']} {r['protocol']}: {r['error']}"
            for r in fails] + [""]
    not_conv = [r for r in rows if not r.get("error") and not _truthy(r["rollouts_converged"])]
    out += ["## Rollouts that did not converge", "",
            f"{len(not_conv)} fits have at least one rollout that does not end within "
            f"{CONVERGENCE_TOL} mm of the model's attractor."]
    by_cond = {}
    for r in not_conv:
        by_cond.setdefault(r["condition"], []).append(r)
    for c, rs in by_cond.items():
        worst = max(rs, key=lambda r: r["final_distance_max"])
        out.append(f"- {c}: {len(rs)} fits; worst {worst['shape']} C={worst['C']} "
                   f"{worst['protocol']}, {worst['final_distance_max']:.3g} mm")
    not_far = [r for r in rows if not r.get("error")
               and not _truthy(r.get("far_starts_converged"))]
    out += ["", "## Far starts that did not converge", "",
            f"{len(not_far)} fits have at least one of the 3 far starts not within "
            f"{CONVERGENCE_TOL} mm of the model's attractor after {ROLLOUT_HORIZON:g} demo "
            "durations."]
    by_cond = {}
    for r in not_far:
        by_cond.setdefault(r["condition"], []).append(r)
    for c, rs in by_cond.items():
        worst = max(rs, key=lambda r: float(r["far_final_distance_max"]))
        out.append(f"- {c}: {len(rs)} fits; worst {worst['shape']} C={worst['C']} "
                   f"{worst['protocol']}, {float(worst['far_final_distance_max']):.3g} mm")
    out.append("")
    Path(path).write_text("\n".join(out))


# --------------------------------------------------------------------------- figures

COLORS = {"SEDS-known": "tab:red", "SEDS-unknown": "tab:orange", "LPV-EM-known": "tab:blue",
          "LPV-EM-unknown": "tab:cyan", "LPV-EM-P-known": "tab:olive",
          "LPV-EM-P-unknown": "tab:green", "SEDS-unknown-mse": "tab:brown"}


def figure1(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p1 = [r for r in rows if r["protocol"] == "all7" and not r.get("error")]
    cs = sorted({r["C"] for r in p1})
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    panels = [("velocity_error", "velocity error (mm/s)", MAIN_CONDITIONS, False),
              ("fit_time", "training time (s)", MAIN_CONDITIONS, True),
              ("attractor_error", "attractor error (mm)",
               ["SEDS-unknown", "LPV-EM-unknown", "LPV-EM-P-unknown"], True)]
    for ax, (key, label, conds, logy) in zip(axes, panels):
        for c in conds:
            med, lo, hi, xs = [], [], [], []
            for C in cs:
                v = _values(p1, key, condition=c, C=C)
                v = v[np.isfinite(v)]
                if len(v):
                    q = np.percentile(v, [25, 50, 75])
                    xs.append(C), lo.append(q[0]), med.append(q[1]), hi.append(q[2])
            if xs:
                ax.plot(xs, med, "o-", color=COLORS[c], label=c, ms=4)
                ax.fill_between(xs, lo, hi, color=COLORS[c], alpha=0.18)
        ax.set_xlabel("number of components C")
        ax.set_ylabel(label)
        if logy:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    n_shapes = len({r["shape"] for r in p1})
    fig.suptitle(f"LASA, {n_shapes} shapes, all 7 demos: median and interquartile range "
                 "over shapes")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figure2(shapes, path, *, subsample, seed, C=FIG2_C, rows=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = FIG2_CONDITIONS
    fig, axes = plt.subplots(len(conds), len(shapes), figsize=(4 * len(shapes), 4 * len(conds)),
                             squeeze=False)
    for j, shape in enumerate(shapes):
        lasa = _lasa(shape, subsample)
        lo, hi = lasa.data.min(0), lasa.data.max(0)
        pad = 0.15 * (hi - lo)
        gx = np.linspace(lo[0] - pad[0], hi[0] + pad[0], 80)
        gy = np.linspace(lo[1] - pad[1], hi[1] + pad[1], 80)
        GX, GY = np.meshgrid(gx, gy)
        grid = np.column_stack([GX.ravel(), GY.ravel()])
        for i, c in enumerate(conds):
            ax = axes[i, j]
            model = make_estimator(c, C, lasa.attractor, seed)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(lasa.data, lasa.target)
            V = model.predict(grid)
            ax.streamplot(gx, gy, V[:, 0].reshape(GX.shape), V[:, 1].reshape(GX.shape),
                          color="0.6", density=1.1, linewidth=0.6, arrowsize=0.7)
            for k in range(7):
                x = lasa.data[lasa.sequence_ids == k]
                ax.plot(x[:, 0], x[:, 1], color="k", lw=1.0, alpha=0.6)
            for path_k in rollouts(model, _demos(lasa, range(7))):
                ax.plot(path_k[:, 0], path_k[:, 1], color=COLORS[c], lw=1.2)
            ax.plot(*lasa.attractor, "k+", ms=14, mew=2, label="true attractor")
            ax.plot(*model.attractor_, "*", color="magenta", ms=13, mec="k",
                    label="estimated attractor")
            err = attractor_error(lasa.attractor, model.attractor_)
            ax.set_title(f"{shape}: {c} ({FIG2_LABELS[c]})\nC={C}, attractor error "
                         f"{err:.2f} mm", fontsize=9)
            ax.set_xlim(gx[0], gx[-1])
            ax.set_ylim(gy[0], gy[-1])
            ax.set_aspect("equal", adjustable="box")
            ax.tick_params(labelsize=7)
            ax.set_xlabel("x (mm)", fontsize=8)
            ax.set_ylabel("y (mm)", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle("Streamlines (grey), demos (black), rollouts from the demo starts (colour), "
                 "attractor unknown", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


# --------------------------------------------------------------------------- main

def machine_description():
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
1 mm after 10 demo durations). See the module docstring for details.

outputs in --out: lasa_results.csv, summary.md, fig1_lasa_vs_C.png,
fig2_streamlines.png, cache/ (one JSON file per fit; delete to recompute).

examples:
  python benchmarks/lasa_benchmark.py                    # quick: 4 shapes, C in {3, 7}, ~2 min
  python benchmarks/lasa_benchmark.py --full --out results/
  python benchmarks/lasa_benchmark.py --full --c-values 7 --split-c-values 7 --out /tmp/lasa_c7
  python benchmarks/lasa_benchmark.py --shapes Angle --c-values 2 --protocols all7
"""


def parse_args(argv):
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true",
                      help="the default: shapes %s, C in %s, both protocols, every main "
                           "condition" % (QUICK_SHAPES, QUICK_C))
    mode.add_argument("--full", action="store_true",
                      help="all 26 single shapes, C in %s (split protocol: C=7)" % FULL_C)
    parser.add_argument("--shapes", nargs="+", metavar="SHAPE",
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
                        help="parallel worker processes (joblib); -1: every core (default)")
    parser.add_argument("--out", default="lasa_benchmark_results", metavar="DIR",
                        help="output folder (default: lasa_benchmark_results)")
    parser.add_argument("--cache-dir", default=None, metavar="DIR",
                        help="per-fit JSON cache (default: OUT/cache)")
    parser.add_argument("--fig2-shapes", nargs="*", default=None, metavar="SHAPE",
                        help="shapes of Fig. 2, at most 4 (default: %s, those that are run)"
                             % FIG2_SHAPES)
    parser.add_argument("--no-figures", action="store_true",
                        help="skip fig1_lasa_vs_C.png and fig2_streamlines.png")
    return parser.parse_args(argv)


def main(argv=None):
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
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = make_tasks(shapes, c_values, split_c, args.protocols, args.subsample, args.seed,
                       mse_c, args.seds_c_values)
    print(f"LASA benchmark ({'full' if full else 'quick'}): {len(shapes)} shapes, C={c_values}, "
          f"split C={split_c if 'split' in args.protocols else '-'}, {len(tasks)} fits -> {out}",
          flush=True)
    cache = Path(args.cache_dir) if args.cache_dir else out / "cache"
    rows = run_tasks(tasks, cache, args.n_jobs,
                     log=lambda s: print(s, flush=True))
    write_csv(rows, out / "lasa_results.csv")
    command = "python benchmarks/lasa_benchmark.py " + " ".join(argv)
    if not args.no_figures:
        figure1(rows, out / "fig1_lasa_vs_C.png")
        fig2 = args.fig2_shapes or [s for s in FIG2_SHAPES if s in shapes] or shapes[:4]
        fig2_c = FIG2_C if FIG2_C in c_values else max(c_values)
        figure2(fig2[:4], out / "fig2_streamlines.png", subsample=args.subsample,
                seed=args.seed, C=fig2_c)
    write_summary(rows, out / "summary.md", command=command.strip(), args=args,
                  wall_time=time.perf_counter() - t_start, machine=machine_description())
    print(f"wrote {out / 'lasa_results.csv'}, {out / 'summary.md'}"
          + ("" if args.no_figures else ", fig1_lasa_vs_C.png, fig2_streamlines.png"))
    print((out / "summary.md").read_text())
    return rows


if __name__ == "__main__":
    main()
