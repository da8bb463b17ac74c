"""Pose policies on real robot tasks: PoseLPVRegressor next to SE(3) LPV-DS (se3_lpvds).

Protocol, per task (defaults of both; the goal pose learned by us, given to
se3_lpvds as the first demonstration's last pose, as its pipeline does):

* **data**: ``--kinesthetic FILE`` adds se3_lpvds's ``dataset/demo/all.mat``
  (a kinesthetic demonstration with time stamps, the rest before the motion
  cut, every 5th sample); ``--clfd DIR``: the four RoboTasks9 tasks of se3_lpvds's
  ``dataset/clfd`` (9 kinesthetic demos x 1,000 poses, cm), pre-processed as
  its pipeline intends (``peers/se3_lpvds_pose.preprocess_clfd``: positions
  smoothed, every 4th sample, each demo moved to the common end pose);
  twists by :func:`lpv_estimators.pose_velocities` (ours) and by its own
  ``compute_output`` (theirs). Without ``--clfd``: LASA shapes with a tool
  orientation that turns 120 degrees as the remaining path shrinks (runs
  anywhere, no peer data needed);
* **rollouts** from every demo's start over the demo's length (ours RK4,
  theirs their own ``_step``), at the data's sampling step: ``dtw_mm``
  (median over demos of the position DTW, mm) and ``angle_deg`` (median over
  demos of the median geodesic angle between rollout and demo at equal time);
* **arrival**: from the demo starts and from 5 random starts 150 mm and
  170 degrees from the goal, 3 demo durations: ``home_demos`` and
  ``home_random`` count the rollouts within 2 mm and 1 degree of the model's
  goal (``worst_mm``, ``worst_deg``: the farthest);
* ``goal_mm`` / ``goal_deg``: the learned goal against the demos' common end;
  ``fit_s`` (median of ``--repeats`` fits), ``twist_us`` (one ``velocity_at``;
  theirs: one ``_step``), ``certified`` (ours: both LMIs, checked here).

``--se3-lpvds REPO`` (a checkout of SunannnSun/se3_lpvds; cvxpy and clarabel
installed, MOSEK replaced by Clarabel) adds the peer in the same run. Writes
``pose_tasks.csv``, ``pose_tasks.md`` and ``pose_tasks.png`` to ``--out``.

Usage::

    python benchmarks/pose_tasks.py                                # LASA poses, ~1 min
    python benchmarks/pose_tasks.py --clfd SE3/dataset/clfd --se3-lpvds SE3 \\
        --out docs/results/pose_tasks                              # ~4 min
    python benchmarks/pose_tasks.py --clfd SE3/dataset/clfd --warp auto --repeats 1
                                           # the position part warped, ~1 min
    python benchmarks/pose_tasks.py --clfd SE3/dataset/clfd --scheduling pose
                                           # orientation activations of the pose
    python benchmarks/pose_tasks.py --clfd SE3/dataset/clfd --lyapunov likelihood
                                           # another Lyapunov form of the position part
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import itertools  # noqa: E402
import statistics  # noqa: E402
import timeit  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from common.checks import certified, path_dtw, timed_fit  # noqa: E402
from peers.se3_lpvds_pose import CLFD_TASKS, fit_and_rollout, preprocess_clfd  # noqa: E402

from lpv_estimators import PoseLPVRegressor, pose_velocities  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402
from lpv_estimators.policy.rotations import (  # noqa: E402
    quaternion_angle, quaternion_multiply, rotation_exp,
)

SEED = 0
HOME_MM, HOME_DEG, HOME_DURATIONS = 2.0, 1.0, 3
RANDOM_MM, RANDOM_DEG, N_RANDOM = 150.0, 170.0, 5
LASA_POSE_SHAPES = ("CShape", "GShape", "Sshape", "Angle")
LASA_TURN = np.radians(120) * np.array([0.2, 0.3, 1.0]) / np.linalg.norm([0.2, 0.3, 1.0])


def clfd_tasks(folder, names=CLFD_TASKS, every=4):
    """``(name, demos, times, mm_per_unit)``: demos are (T, 7) pose arrays (cm)."""
    for name in names:
        positions, quaternions, times = preprocess_clfd(np.load(Path(folder) / f"{name}.npy"),
                                                        every=every)
        yield name, [np.hstack(pq) for pq in zip(positions, quaternions)], times, 10.0


def lasa_pose_tasks(names=LASA_POSE_SHAPES, every=4):
    """LASA positions on the plane z = 0; the tool turns as the remaining path shrinks."""
    for name in names:
        lasa = load_lasa(name, subsample=every)
        demos, times = [], []
        for k in np.unique(lasa.sequence_ids):
            rows = lasa.sequence_ids == k
            p = np.c_[lasa.data[rows], np.zeros(rows.sum())]
            step = np.linalg.norm(np.diff(p, axis=0), axis=1)
            remaining = np.r_[np.cumsum(step[::-1])[::-1], 0.0] / step.sum()
            demos.append(np.hstack([p, rotation_exp(remaining[:, None] * LASA_TURN)]))
            times.append(lasa.time[rows] - lasa.time[rows][0])
        yield "LASA " + name, demos, times, 1.0


def kinesthetic_task(path, every=5):
    """se3_lpvds's ``dataset/demo/all.mat``: kinesthetic demonstrations with time stamps (m).

    Every ``every``-th sample (as se3_lpvds's loader); the rest before the motion is cut
    where the position first leaves the start by 2% of the largest distance it gets from
    it (the rule of the "Your own demonstrations" page), in positions and orientations.
    """
    import scipy.io

    cells = scipy.io.loadmat(path)["data_ee_pose"]
    demos, times = [], []
    for k in range(cells.shape[1]):
        raw = np.asarray(cells[0, k]["pose"][0, 0], dtype=float)
        p, q, t = 1000.0 * raw[:3].T, raw[3:7].T, raw[-1]
        away = np.linalg.norm(p - p[0], axis=1)
        first = int(np.argmax(away > 0.02 * away.max()))
        demos.append(np.hstack([p, q / np.linalg.norm(q, axis=1, keepdims=True)])[first::every])
        times.append(t[first::every] - t[first])
    yield "kinesthetic", demos, times, 1.0


def random_starts(goal, mm_per_unit, rng):
    """``N_RANDOM`` poses ``RANDOM_MM`` and ``RANDOM_DEG`` from the goal, random directions."""
    directions = rng.normal(size=(2, N_RANDOM, 3))
    directions /= np.linalg.norm(directions, axis=2, keepdims=True)
    positions = goal[:3] + RANDOM_MM / mm_per_unit * directions[0]
    turns = rotation_exp(np.radians(RANDOM_DEG) * directions[1])
    return np.hstack([positions, quaternion_multiply(goal[3:], turns)])


def path_metrics(demos, rollouts, long_rollouts, goal, end, mm_per_unit):
    """DTW, orientation error along the path, arrival, goal error (see the module doc)."""
    dtw = [mm_per_unit * path_dtw(d[:, :3], r[:, :3]) for d, r in zip(demos, rollouts)]
    angle = [np.degrees(np.median(quaternion_angle(d[:, 3:], r[:, 3:])))
             for d, r in zip(demos, rollouts)]
    last = long_rollouts[:, -1]
    mm = mm_per_unit * np.linalg.norm(last[:, :3] - goal[:3], axis=1)
    deg = np.degrees(quaternion_angle(last[:, 3:], goal[3:]))
    home = (mm <= HOME_MM) & (deg <= HOME_DEG)
    n = len(demos)  # the demos' starts first, then the random ones
    return dict(dtw_mm=statistics.median(dtw), angle_deg=statistics.median(angle),
                home_demos=f"{int(home[:n].sum())}/{n}",
                home_random=f"{int(home[n:].sum())}/{len(home) - n}",
                worst_mm=float(np.max(mm)), worst_deg=float(np.max(deg)),
                goal_mm=mm_per_unit * float(np.linalg.norm(goal[:3] - end[:3])),
                goal_deg=float(np.degrees(quaternion_angle(goal[3:], end[3:]))))


def run_ours(name, demos, times, mm_per_unit, repeats, rng_seed, params=None):
    X = np.vstack(demos)
    ids = np.repeat(np.arange(len(demos)), [len(d) for d in demos])
    y = np.vstack([pose_velocities(d, t) for d, t in zip(demos, times)])
    fit_times = []
    for _ in range(repeats):
        model, seconds = timed_fit(PoseLPVRegressor(random_state=SEED, **(params or {})), X, y,
                                   ids)
        fit_times.append(seconds)
    dt = float(np.median(np.diff(times[0])))
    starts = np.array([d[0] for d in demos])
    length = max(len(d) for d in demos)
    paths = model.simulate(starts, dt=dt, n_steps=length - 1, method="rk4")
    rollouts = [p[:len(d)] for p, d in zip(paths, demos)]
    far = np.vstack([starts, random_starts(demos[0][-1], mm_per_unit,
                                           np.random.default_rng(rng_seed))])
    long = model.simulate(far, dt=dt, n_steps=HOME_DURATIONS * (length - 1), method="rk4")
    pose = X[len(X) // 3]
    model.velocity_at(pose)
    twist_us = 1e6 * min(timeit.repeat(lambda: model.velocity_at(pose), number=200,
                                       repeat=5)) / 200
    defaults = PoseLPVRegressor().get_params()
    given = ", ".join(f"{k}={v!r}" for k, v in (params or {}).items() if v != defaults[k])
    method = f"PoseLPVRegressor({given})" if given else "PoseLPVRegressor"
    row = dict(task=name, method=method, fit_s=statistics.median(fit_times),
               twist_us=twist_us, certified=certified(model),
               **path_metrics(demos, rollouts, long, model.attractor_, demos[0][-1],
                              mm_per_unit))
    return row, rollouts, model


def run_peer(repo, name, demos, times, mm_per_unit, repeats, rng_seed):
    length = max(len(d) for d in demos)
    far = np.vstack([[d[0] for d in demos], random_starts(demos[0][-1], mm_per_unit,
                                                          np.random.default_rng(rng_seed))])
    fit_times = []
    for k in range(repeats):
        out = fit_and_rollout(repo, [d[:, :3] for d in demos], [d[:, 3:] for d in demos],
                              times, starts=far if k == 0 else None,
                              n_steps=HOME_DURATIONS * (length - 1))
        fit_times.append(out["fit_time"])
        if k == 0:
            first = out
    row = dict(task=name, method="se3_lpvds", fit_s=statistics.median(fit_times),
               twist_us=1e6 * first["velocity_time"], certified="",
               **path_metrics(demos, first["rollouts"], first["start_rollouts"],
                              first["goal"], demos[0][-1], mm_per_unit))
    return row, first["rollouts"]


COLUMNS = ("task", "method", "fit_s", "dtw_mm", "angle_deg", "home_demos", "home_random",
           "worst_mm", "worst_deg", "goal_mm", "goal_deg", "twist_us", "certified")


def write_table(rows, out):
    with open(out / "pose_tasks.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    fmt = {"fit_s": "{:.2f}", "dtw_mm": "{:.0f}", "angle_deg": "{:.2f}", "worst_mm": "{:.3g}",
           "worst_deg": "{:.3g}", "goal_mm": "{:.2f}", "goal_deg": "{:.2f}",
           "twist_us": "{:.0f}"}
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(fmt.get(k, "{}").format(row[k]) for k in COLUMNS)
                     + " |")
    ours = [r for r in rows if r["method"].startswith("PoseLPVRegressor")]
    peer = {r["task"]: r for r in rows if r["method"] == "se3_lpvds"}
    if peer:
        lines += ["", "Ratios, ours / se3_lpvds, per task (DTW, angle along the path, fit):"]
        for r in ours:
            p = peer[r["task"]]
            lines.append(f"- {r['task']}: DTW {r['dtw_mm'] / p['dtw_mm']:.2f}x, angle "
                         f"{r['angle_deg'] / p['angle_deg']:.2f}x, fit "
                         f"{r['fit_s'] / p['fit_s']:.2f}x")
    (out / "pose_tasks.md").write_text("\n".join(lines) + "\n")
    return "\n".join(lines)


def draw(task, ours, peer, model, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_angle_to_goal, plot_pose_paths

    name, demos, times, _ = task
    fig = plt.figure(figsize=(11, 4.5), dpi=80)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    every = max(len(demos[0]) // 6, 1)
    plot_pose_paths(np.array(demos), ax=ax3, color="0.6", label="demonstrations",
                    frame_every=every)
    plot_pose_paths(np.array(ours), ax=ax3, color="tab:green", label="PoseLPVRegressor",
                    frame_every=every, goal=model.attractor_)
    dt = float(np.median(np.diff(times[0])))
    plot_angle_to_goal(np.array(demos), model.attractor_, dt=dt, ax=ax2, color="0.6",
                       label="demonstrations")
    plot_angle_to_goal(np.array(ours), model.attractor_, dt=dt, ax=ax2, color="tab:green",
                       label="PoseLPVRegressor")
    if peer is not None:
        plot_pose_paths(np.array(peer), ax=ax3, color="tab:orange", label="se3_lpvds",
                        frame_every=every * 100)
        plot_angle_to_goal(np.array(peer), model.attractor_, dt=dt, ax=ax2,
                           color="tab:orange", label="se3_lpvds")
    ax3.set_title(f"{name}: rollouts from the demos' starts")
    ax2.set_xlabel("time (s)")
    ax2.legend(fontsize=8)
    ax3.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "pose_tasks.png")
    plt.close(fig)


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clfd", type=Path, help="se3_lpvds's dataset/clfd folder")
    parser.add_argument("--kinesthetic", type=Path,
                        help="se3_lpvds's dataset/demo/all.mat (added to the tasks)")
    parser.add_argument("--se3-lpvds", type=Path, help="a checkout of SunannnSun/se3_lpvds")
    parser.add_argument("--repeats", type=int, default=3, help="fits per task (median time)")
    parser.add_argument("--tasks", nargs="*",
                        help="a subset of the tasks (clfd names, or LASA shapes)")
    parser.add_argument("--warp", choices=["none", "auto"], default="none",
                        help="the position part's warp (default: none, the estimator's)")
    parser.add_argument("--scheduling", choices=["position", "pose"], default="position",
                        help="the orientation system's activations: of the position (default, "
                             "the estimator's) or of the pose")
    parser.add_argument("--lyapunov", choices=["learned", "likelihood", "identity"],
                        default="learned",
                        help="the position part's Lyapunov form (default: learned, the "
                             "estimator's)")
    parser.add_argument("--orientation-lyapunov", choices=["identity", "learned", "likelihood"],
                        default="identity",
                        help="the orientation part's Lyapunov form (default: identity, the "
                             "estimator's)")
    parser.add_argument("--n-components", type=int, default=7,
                        help="n_components of both parts (default: 7, the estimator's)")
    parser.add_argument("--out", type=Path, default=Path("pose_tasks_results"))
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.clfd:
        tasks = clfd_tasks(args.clfd, [t for t in CLFD_TASKS if t in (args.tasks or CLFD_TASKS)])
    else:
        shapes = LASA_POSE_SHAPES if args.tasks is None else [
            t for t in args.tasks if t in lasa_shape_names()]
        tasks = lasa_pose_tasks(shapes)
    if args.kinesthetic:
        tasks = itertools.chain(tasks, kinesthetic_task(args.kinesthetic))
    rows, figure = [], None
    for k, task in enumerate(tasks):
        row, ours, model = run_ours(*task, args.repeats, rng_seed=k,
                                    params={"warp": None if args.warp == "none" else "auto",
                                            "scheduling": args.scheduling,
                                            "lyapunov": args.lyapunov,
                                            "orientation_lyapunov": args.orientation_lyapunov,
                                            "n_components": args.n_components})
        rows.append(row)
        peer = None
        if args.se3_lpvds is not None:
            peer_row, peer = run_peer(args.se3_lpvds, *task, args.repeats, rng_seed=k)
            rows.append(peer_row)
        print(f"{task[0]}: " + ", ".join(
            f"{r['method']} DTW {r['dtw_mm']:.0f} mm, angle {r['angle_deg']:.2f} deg, "
            f"home {r['home_demos']} + {r['home_random']}, fit {r['fit_s']:.2f} s" for r in rows[-(1 + (peer is not None)):]),
            flush=True)
        if figure is None:
            figure = (task, ours, peer, model)
    print(write_table(rows, args.out))
    try:
        draw(*figure, args.out)
    except ImportError:
        print("matplotlib is not installed: no figure")
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
