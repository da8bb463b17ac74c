"""The learned attractor where the demonstrations creep, stop early, or one part waits.

LPV-EM learns the attractor from the inverse dynamics (eq. 12), where a slow
sample far from the goal counts as much as any. The estimators keep LPV-EM's
attractor only where the demonstrations head for it at least
``ATTRACTOR_APPROACH_FRACTION`` as directly as for their mean end
(:func:`lpv_estimators.lpv.heading.heads_for`); else they fit again with the
mean end as the attractor, with a warning. This script measures that check
against the code before it (``unchecked``: ``ATTRACTOR_APPROACH_FRACTION =
-inf``, LPV-EM's attractor always kept), on data built three ways:

* **LASA with slow starts** (``StableLPVRegressor``, every 2nd sample, C=7):
  before each demonstration a creep towards its start along its first
  velocity, ``fraction`` as many samples again at ``speed`` times the RMS
  speed, for every ``--creeps fraction:speed``, with ``warp=None`` and with the
  default warp (``--lasa-auto``, the first creep only; ``--shapes`` a subset).
  Error: the attractor's distance from the shape's (mm).
* **pose recordings cut short** (``PoseLPVRegressor``; ``--clfd DIR``: the
  four RoboTasks9 tasks of se3_lpvds's ``dataset/clfd`` as ``pose_tasks.py``
  prepares them; ``--kinesthetic FILE``: its ``dataset/demo/all.mat``): every
  demonstration cut at each ``--keep`` fraction of its samples. Error: the
  goal pose against the uncut demonstrations' common end (the first one's
  last pose).
* **LASA as recorded** (``--lasa-grid``): the paper reproduction's fits with
  the attractor unknown (``lasa_benchmark.py --full``: C in 1, 3, 5, ..., 25, both Lyapunov
  forms, all demonstrations, and C=7 on demonstrations 1-4), each checked;
  the ones refitted are fitted again unchecked. Written to
  ``attractor_heading_grid.csv``, summarized in the table.
* **a pose part that waits** (always): six demonstrations of a known pose
  system, sampled at random times, in which the tool is carried, then turned
  (``turn last``: the turn gated by the distance to the goal position, as a
  pour) or turned, then carried (``carry last``), ``--seeds`` seeds, cut at the
  ``--keep`` fractions. Error: against the known goal pose.

Columns: ``ends_mm`` / ``ends_deg`` (median distance of the demonstrations'
last states from the goal: what a goal at their mean end errs by, about),
``error_mm`` / ``error_deg`` (as checked) and ``unchecked_mm`` /
``unchecked_deg``, ``refit`` (the parts fitted again with the mean end),
``fit_s``. Writes ``attractor_heading.csv`` and ``attractor_heading.md`` to
``--out``.

Usage::

    python benchmarks/attractor_heading.py --shapes Angle CShape     # ~1 min
    python benchmarks/attractor_heading.py --lasa-auto --lasa-grid --clfd SE3/dataset/clfd \\
        --kinesthetic SE3/dataset/demo/all.mat --out docs/results/attractor_heading  # ~20 min
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import itertools  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from common.lasa_tasks import FULL_C, PROTOCOLS  # noqa: E402
from pose_tasks import clfd_tasks, kinesthetic_task  # noqa: E402

from lpv_estimators import PoseLPVRegressor, StableLPVRegressor, pose_velocities  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402
from lpv_estimators.lpv import heading  # noqa: E402
from lpv_estimators.policy.rotations import quaternion_angle  # noqa: E402

SEED = 0
KEEP = (1.0, 0.9, 0.8, 0.7, 0.6)
CREEPS = ("0.3:0.01", "0.1:0.01", "0.6:0.003", "0.3:0.03")
GOAL_P = np.array([0.4, -0.2, 0.3])
GOAL_R = Rotation.from_rotvec([0.3, -0.5, 0.8])
COLUMNS = ("data", "task", "setting", "ends_mm", "ends_deg", "error_mm", "error_deg",
           "unchecked_mm", "unchecked_deg", "refit", "fit_s")


def with_slow_starts(lasa, fraction, speed):
    """``(X, y, ids)``: each demonstration after a creep towards its start."""
    rms = np.sqrt(np.mean(np.sum(lasa.target ** 2, axis=1)))
    X, y, ids = [], [], []
    for k in np.unique(lasa.sequence_ids):
        rows = lasa.sequence_ids == k
        x, v = lasa.data[rows], lasa.target[rows]
        n = int(fraction * len(x))
        creep = speed * rms * v[0] / np.linalg.norm(v[0])
        X += [x[0] - creep * lasa.dt * np.arange(n, 0, -1)[:, None], x]
        y += [np.repeat(creep[None], n, axis=0), v]
        ids.append(np.full(n + len(x), k))
    return np.vstack(X), np.vstack(y), np.concatenate(ids)


def one_part_first(last, seed, duration=6.0, n_samples=150):
    """``(demos, times, goal, mm_per_unit)`` of the known pose system (positions in m).

    ``p_dot = -K (p - p*)``, ``u_dot = -2 u`` in the chart at the goal, one of
    them gated by how far the other is from its goal (``last="turn"``: the
    turn waits for the carry; ``"carry"``: the other way round).
    """
    rng = np.random.default_rng(seed)
    K = np.array([[1.2, 0.8, 0.0], [-0.6, 1.0, 0.3], [0.0, -0.2, 0.9]])

    def field(_, s):
        p, u = s[:3] - GOAL_P, s[3:]
        if last == "turn":
            return np.r_[-K @ p, -2.0 * np.exp(-(p @ p) / 0.09) * u]
        return np.r_[-np.exp(-(u @ u) / 0.09) * K @ p, -2.0 * u]

    demos, times = [], []
    for _ in range(6):
        start = np.r_[GOAL_P + rng.uniform(-1, 1, 3), [0.0, 1.4, 0.0] + rng.normal(0, 0.1, 3)]
        t = np.sort(np.r_[0.0, rng.uniform(0, duration, n_samples - 1)])
        sol = solve_ivp(field, (0, duration), start, t_eval=t, rtol=1e-10, atol=1e-12)
        demos.append(np.hstack([sol.y[:3].T, (GOAL_R * Rotation.from_rotvec(sol.y[3:].T))
                                .as_quat()]))
        times.append(t)
    return demos, times, np.r_[GOAL_P, GOAL_R.as_quat()], 1000.0


def _fit(make, X, y, ids, unchecked):
    """``(model, seconds, refitted parts)`` of ``make().fit(X, y, ids)``."""
    fraction = heading.ATTRACTOR_APPROACH_FRACTION
    heading.ATTRACTOR_APPROACH_FRACTION = -np.inf if unchecked else fraction
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            start = time.perf_counter()
            model = make().fit(X, y, ids)
            seconds = time.perf_counter() - start
    finally:
        heading.ATTRACTOR_APPROACH_FRACTION = fraction
    texts = [str(w.message) for w in caught if " LPV-EM learned, " in str(w.message)]
    parts = [part for part in ("position", "orientation", "attractor")
             if any(t.startswith(f"The {'' if part == 'attractor' else 'goal '}{part}")
                    for t in texts)]
    return model, seconds, "+".join(parts) or "-"


def _pose_errors(pose, goal, mm_per_unit):
    return (mm_per_unit * float(np.linalg.norm(pose[:3] - goal[:3])),
            float(np.degrees(quaternion_angle(pose[3:], goal[3:]))))


def lasa_row(name, fraction, speed, warp):
    lasa = load_lasa(name, subsample=2)
    X, y, ids = with_slow_starts(lasa, fraction, speed)

    def make():
        return StableLPVRegressor(n_components=7, warp=warp, random_state=SEED)

    model, seconds, refit = _fit(make, X, y, ids, unchecked=False)
    before = _fit(make, X, y, ids, unchecked=True)[0]
    ends = [np.linalg.norm(lasa.data[lasa.sequence_ids == k][-1] - lasa.attractor)
            for k in np.unique(lasa.sequence_ids)]
    return dict(data=f"LASA, warp={warp}", task=name, setting=f"creep {fraction}:{speed}",
                ends_mm=float(np.median(ends)), ends_deg=np.nan,
                error_mm=float(np.linalg.norm(model.attractor_ - lasa.attractor)),
                error_deg=np.nan,
                unchecked_mm=float(np.linalg.norm(before.attractor_ - lasa.attractor)),
                unchecked_deg=np.nan, refit=refit, fit_s=seconds)


def grid_rows(shapes):
    """The paper grid's fits with the attractor unknown, on LASA as recorded."""
    rows = []
    for name in shapes:
        lasa = load_lasa(name, subsample=2)
        for protocol, cs in (("all7", FULL_C), ("split", [7])):
            train = np.isin(lasa.sequence_ids, list(PROTOCOLS[protocol][0]))
            for C, lyapunov in itertools.product(cs, ("identity", "learned")):
                def make():
                    return StableLPVRegressor(n_components=C, lyapunov=lyapunov, warp=None,
                                              random_state=SEED)

                model, seconds, refit = _fit(make, lasa.data[train], lasa.target[train], None,
                                             unchecked=False)
                error = float(np.linalg.norm(model.attractor_ - lasa.attractor))
                before = error if refit == "-" else float(np.linalg.norm(_fit(
                    make, lasa.data[train], lasa.target[train], None, unchecked=True)[0]
                    .attractor_ - lasa.attractor))
                rows.append(dict(shape=name, protocol=protocol, C=C, lyapunov=lyapunov,
                                 refit=refit, error_mm=error, unchecked_mm=before,
                                 fit_s=seconds))
                if refit != "-":
                    print(f"grid: {name} {protocol} C={C} {lyapunov} refitted: {before:.2f} "
                          f"-> {error:.2f} mm", flush=True)
    return rows


def pose_row(data, name, demos, times, goal, mm_per_unit, keep):
    cut = [d[:max(10, int(keep * len(d)))] for d in demos]
    cut_times = [t[:len(d)] for t, d in zip(times, cut)]
    X = np.vstack(cut)
    ids = np.repeat(np.arange(len(cut)), [len(d) for d in cut])
    y = np.vstack([pose_velocities(d, t) for d, t in zip(cut, cut_times)])

    def make():
        return PoseLPVRegressor(random_state=SEED)

    model, seconds, refit = _fit(make, X, y, ids, unchecked=False)
    before = _fit(make, X, y, ids, unchecked=True)[0]
    ends = np.array([_pose_errors(d[-1], goal, mm_per_unit) for d in cut])
    error = _pose_errors(model.attractor_, goal, mm_per_unit)
    unchecked = _pose_errors(before.attractor_, goal, mm_per_unit)
    return dict(data=data, task=name, setting=f"keep {keep}",
                ends_mm=float(np.median(ends[:, 0])), ends_deg=float(np.median(ends[:, 1])),
                error_mm=error[0], error_deg=error[1], unchecked_mm=unchecked[0],
                unchecked_deg=unchecked[1], refit=refit, fit_s=seconds)


def _cell(mm, deg):
    return f"{mm:.2f}" if np.isnan(deg) else f"{mm:.2f}, {deg:.2f}"


def write_table(rows, out, grid=()):
    with open(out / "attractor_heading.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    if grid:
        with open(out / "attractor_heading_grid.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(grid[0]))
            writer.writeheader()
            writer.writerows(grid)
    lines = ["| data | task | setting | demos' ends (mm, deg) | checked | unchecked | refit | "
             "fit s |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['data']} | {r['task']} | {r['setting']} | "
                     f"{_cell(r['ends_mm'], r['ends_deg'])} | "
                     f"{_cell(r['error_mm'], r['error_deg'])} | "
                     f"{_cell(r['unchecked_mm'], r['unchecked_deg'])} | {r['refit']} | "
                     f"{r['fit_s']:.2f} |")
    lines += ["", "Per data set: fits refitted; median error checked / unchecked (mm; "
              "degrees for poses); fits whose error grew by more than 1 mm or 0.1 degree:", ""]
    for data in dict.fromkeys(r["data"] for r in rows):
        group = [r for r in rows if r["data"] == data]
        worse = sum(r["error_mm"] > r["unchecked_mm"] + 1.0
                    or (not np.isnan(r["error_deg"])
                        and r["error_deg"] > r["unchecked_deg"] + 0.1) for r in group)
        text = (f"- {data}: {sum(r['refit'] != '-' for r in group)}/{len(group)} refitted; "
                f"median {statistics.median(r['error_mm'] for r in group):.2f} / "
                f"{statistics.median(r['unchecked_mm'] for r in group):.2f} mm")
        if not np.isnan(group[0]["error_deg"]):
            text += (f", {statistics.median(r['error_deg'] for r in group):.2f} / "
                     f"{statistics.median(r['unchecked_deg'] for r in group):.2f} deg")
        lines.append(text + f"; worse: {worse}")
    if grid:
        refitted = [g for g in grid if g["refit"] != "-"]
        lines.append(f"- LASA as recorded, the paper grid: {len(refitted)}/{len(grid)} "
                     "refitted" + "".join(
                         f"; {g['shape']} {g['protocol']} C={g['C']} {g['lyapunov']} "
                         f"{g['unchecked_mm']:.2f} -> {g['error_mm']:.2f} mm" for g in refitted))
    (out / "attractor_heading.md").write_text("\n".join(lines) + "\n")
    return "\n".join(lines)


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="*", choices=lasa_shape_names(),
                        help="LASA shapes (default: all 26)")
    parser.add_argument("--creeps", nargs="*", default=list(CREEPS),
                        help="LASA creeps, fraction:speed (default: %(default)s)")
    parser.add_argument("--lasa-auto", action="store_true",
                        help="also the default warp, with the first creep")
    parser.add_argument("--lasa-grid", action="store_true",
                        help="also the paper grid's fits on LASA as recorded")
    parser.add_argument("--clfd", type=Path, help="se3_lpvds's dataset/clfd folder")
    parser.add_argument("--kinesthetic", type=Path, help="se3_lpvds's dataset/demo/all.mat")
    parser.add_argument("--seeds", type=int, default=3,
                        help="seeds of each pose system whose one part waits (default: 3)")
    parser.add_argument("--keep", type=float, nargs="+", default=list(KEEP),
                        help="fractions of each pose demonstration kept")
    parser.add_argument("--out", type=Path, default=Path("attractor_heading_results"),
                        help="folder of the CSV and the table")
    return parser


def _print(r):
    print(f"{r['data']:20s} {r['task']:22s} {r['setting']:16s} ends "
          f"{_cell(r['ends_mm'], r['ends_deg']):>14s}  checked "
          f"{_cell(r['error_mm'], r['error_deg']):>14s}  unchecked "
          f"{_cell(r['unchecked_mm'], r['unchecked_deg']):>14s}  refit {r['refit']}",
          flush=True)


def main(argv=None):
    args = build_parser().parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    shapes = args.shapes if args.shapes is not None else lasa_shape_names()
    creeps = [tuple(float(v) for v in c.split(":")) for c in args.creeps]
    rows = []
    lasa_runs = [(None, c) for c in creeps] + ([("auto", creeps[0])] if args.lasa_auto
                                               and creeps else [])
    for (warp, (fraction, speed)), name in itertools.product(lasa_runs, shapes):
        rows.append(lasa_row(name, fraction, speed, warp))
        _print(rows[-1])
    pose = []
    if args.clfd:
        pose += [("RoboTasks9, cut", name, demos, times, demos[0][-1], mm)
                 for name, demos, times, mm in clfd_tasks(args.clfd)]
    if args.kinesthetic:
        pose += [("kinesthetic, cut", name, demos, times, demos[0][-1], mm)
                 for name, demos, times, mm in kinesthetic_task(args.kinesthetic)]
    for last, seed in itertools.product(("turn", "carry"), range(args.seeds)):
        pose.append((f"pose, {last} last", f"seed {seed}") + one_part_first(last, seed))
    for task, keep in itertools.product(pose, args.keep):
        rows.append(pose_row(*task, keep))
        _print(rows[-1])
    grid = grid_rows(shapes) if args.lasa_grid else []
    print(write_table(rows, args.out, grid))
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
