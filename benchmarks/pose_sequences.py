"""Pose task sequences: PoseHMMSequencer next to chains of single-task pose policies.

Protocol, per chained task (S subtasks, every demonstration goes through all of them):

* **data**: LASA shapes chained by :func:`lpv_estimators.datasets.make_lasa_pose_sequence`
  (positions in the plane, each subtask turning the tool to its own goal orientation;
  ``--recorded`` adds a 100 Hz clock, 0.5 mm noise, pauses, 5 mm gaps and twists
  differentiated from the noisy poses); with ``--clfd DIR``, also pairs of se3_lpvds's
  RoboTasks9 tasks (real kinesthetic demonstrations, cm, pre-processed as
  ``pose_tasks.py`` does), the second task moved rigidly so that its mean start pose is
  the first's end pose, the remaining offset of each demonstration's start blended out
  linearly in time, so every demonstration runs start -> end of task 1 -> end of task 2;
* **PoseHMMSequencer** (defaults but ``n_subtasks=S``) learns the segmentation, the goal
  poses and the hand-overs; rolled out (``simulate``) from every demonstration's start
  for its length (``dtw_mm``: median position DTW; ``angle_deg``: median over demos of
  the median geodesic angle at equal time; ``path_dtw_mm``: the DTW of the rollout up to
  its arrival at the last goal, without the steps where it waits, so a late hand-over
  does not count; ``delay_s``: the median of its hand-over times minus the demonstrations')
  and for 3 lengths (``home``: within 2 mm and
  1 degree of the last goal, from the demo starts and from 5 random starts 150 mm and
  170 degrees from the first demonstration's start); ``labels``: Viterbi against the
  true subtasks; ``goal_mm`` / ``goal_deg``: the worst subtask goal against the truth;
* **oracle chains** (given the true segmentation, which PoseHMMSequencer is not): one
  :class:`~lpv_estimators.PoseLPVRegressor` per subtask (and with ``--se3-lpvds REPO``
  one se3_lpvds model per subtask, its goal given), each run for its subtask's median
  demonstrated length, then the next from where it stopped; the last one runs on.

Writes ``pose_sequences.csv`` / ``.md`` / ``.png`` to ``--out``.

Usage::

    python benchmarks/pose_sequences.py                                   # ~2 min
    python benchmarks/pose_sequences.py --clfd SE3/dataset/clfd --se3-lpvds SE3 \\
        --out docs/results/pose_sequences                                 # ~6 min
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from common.checks import path_dtw, timed_fit  # noqa: E402
from pose_tasks import clfd_tasks, random_starts  # noqa: E402

from lpv_estimators import PoseHMMSequencer, PoseLPVRegressor, pose_velocities  # noqa: E402
from lpv_estimators.datasets import make_lasa_pose_sequence  # noqa: E402
from lpv_estimators.policy.rotations import quaternion_angle  # noqa: E402

SEED = 0
HOME_MM, HOME_DEG, HOME_LENGTHS = 2.0, 1.0, 3
LASA_CHAINS = (("Angle", "CShape", "Sshape"), ("GShape", "NShape"),
               ("Leaf_1", "Snake", "WShape"))
CLFD_CHAINS = (("openbox", "bottle2shelf"), ("pouring", "platestandingtolying"))
RECORDED = dict(rate=100.0, keep_end=False, phase="random", position_noise=0.5,
                velocities="savgol", pause=(0.0, 0.5), gap=5.0)


class Task:
    """A chained pose task: demonstrations, their times and true subtasks, the goals."""

    def __init__(self, name, demos, times, subtasks, goals, mm_per_unit, twists=None):
        self.name, self.demos, self.times, self.subtasks = name, demos, times, subtasks
        self.goals, self.mm_per_unit = np.asarray(goals), mm_per_unit
        self.X = np.vstack(demos)
        self.ids = np.repeat(np.arange(len(demos)), [len(d) for d in demos])
        self.twists = twists if twists is not None else [
            pose_velocities(d, t, window=7) for d, t in zip(demos, times)]
        self.y = np.vstack(self.twists)
        self.labels = np.concatenate(subtasks)
        self.dt = float(np.median(np.concatenate([np.diff(t) for t in times])))

    @property
    def n_subtasks(self):
        return len(self.goals)

    def segment_lengths(self):
        """The median number of samples of each subtask's piece."""
        return [int(np.median([np.sum(s == k) for s in self.subtasks]))
                for k in range(self.n_subtasks)]


def lasa_task(shapes, recorded):
    options = dict(RECORDED) if recorded else dict(subsample=10)
    seq = make_lasa_pose_sequence(list(shapes), random_state=SEED, **options)
    ids = seq.sequence_ids
    split = [np.flatnonzero(ids == k) for k in np.unique(ids)]
    demos = [seq.data[r] for r in split]
    twists = None if recorded else [seq.target[r] for r in split]
    name = "LASA " + "+".join(shapes) + (" (recorded)" if recorded else "")
    return Task(name, demos, [seq.time[r] for r in split], [seq.subtasks[r] for r in split],
                seq.attractors, 1.0, twists)


def clfd_chain(folder, names):
    """Two RoboTasks9 tasks in turn (see the module doc); cm."""
    (_, first, times, _), (_, second, _, _) = clfd_tasks(folder, names)
    end = first[0][-1]  # the first task's common end pose
    starts = np.array([d[0] for d in second])
    turn = Rotation.from_quat(end[3:]) * Rotation.from_quat(starts[:, 3:]).mean().inv()
    centre = starts[:, :3].mean(axis=0)
    demos, subtasks, chained_times = [], [], []
    for a, b, t in zip(first, second, times):
        p = turn.apply(b[:, :3] - centre) + end[:3]
        R = turn * Rotation.from_quat(b[:, 3:])
        fade = 1.0 - np.linspace(0.0, 1.0, len(b))[:, None]
        p = p + fade * (end[:3] - p[0])
        R = Rotation.from_rotvec(fade * (Rotation.from_quat(end[3:]) * R[0].inv()).as_rotvec()) * R
        demos.append(np.vstack([a, np.hstack([p, R.as_quat()])[1:]]))
        subtasks.append(np.r_[np.zeros(len(a), int), np.ones(len(b) - 1, int)])
        chained_times.append(np.r_[t, t[-1] + (t[1:] - t[0])])
    goals = [end, demos[0][-1]]
    return Task("RoboTasks9 " + "+".join(names), demos, chained_times, subtasks, goals, 10.0)


def _until_arrival(path, goal, mm_per_unit):
    """The rollout up to its first pose within 2 mm and 1 degree of ``goal``, without the
    steps where it waits (moves less than 1e-3 of its median step)."""
    mm = mm_per_unit * np.linalg.norm(path[:, :3] - goal[:3], axis=1)
    home = np.flatnonzero((mm <= HOME_MM)
                          & (np.degrees(quaternion_angle(path[:, 3:], goal[3:])) <= HOME_DEG))
    path = path[:home[0] + 1] if len(home) else path
    step = np.linalg.norm(np.diff(path[:, :3], axis=0), axis=1)
    moving = np.r_[True, step > 1e-3 * np.median(step)]
    return path[moving]


def path_metrics(task, rollouts, long_rollouts):
    """Equal-time fidelity, path fidelity (waiting removed), arrival (see the module doc)."""
    mm = task.mm_per_unit
    dtw = [mm * path_dtw(d[:, :3], r[:len(d), :3]) for d, r in zip(task.demos, rollouts)]
    angle = [np.degrees(np.median(quaternion_angle(d[:, 3:], r[:len(d), 3:])))
             for d, r in zip(task.demos, rollouts)]
    goal = task.goals[-1]
    shape = [mm * path_dtw(d[:, :3], _until_arrival(r, goal, mm)[:, :3])
             for d, r in zip(task.demos, long_rollouts)]
    last = long_rollouts[:, -1]
    dist = mm * np.linalg.norm(last[:, :3] - goal[:3], axis=1)
    deg = np.degrees(quaternion_angle(last[:, 3:], goal[3:]))
    home = (dist <= HOME_MM) & (deg <= HOME_DEG)
    n = len(task.demos)
    return dict(dtw_mm=statistics.median(dtw), angle_deg=statistics.median(angle),
                path_dtw_mm=statistics.median(shape),
                home=f"{int(home[:n].sum())}/{n} + {int(home[n:].sum())}/{len(home) - n}",
                worst_mm=float(dist.max()), worst_deg=float(deg.max()))


def hand_over_delay(task, subtasks):
    """Median over demos and hand-overs of the rollout's hand-over time minus the demo's (s)."""
    delays = []
    for truth, ours in zip(task.subtasks, subtasks):
        true_switch = np.flatnonzero(np.diff(truth))
        our_switch = np.flatnonzero(np.diff(ours))
        k = min(len(true_switch), len(our_switch))
        delays += list(task.dt * (our_switch[:k] - true_switch[:k]))
    return float(np.median(delays)) if delays else np.nan


def far_starts(task):
    return random_starts(task.demos[0][0], task.mm_per_unit, np.random.default_rng(SEED))


def _components(n_components):
    return {} if n_components is None else {"n_components": n_components}


def run_sequencer(task, repeats, n_components=None):
    fits = [timed_fit(PoseHMMSequencer(n_subtasks=task.n_subtasks, random_state=SEED,
                                       **_components(n_components)),
                      task.X, task.y, task.ids) for _ in range(repeats)]
    model = fits[0][0]
    substeps = int(np.ceil(task.dt / (0.9 * model.max_stable_step())))
    starts = np.vstack([[d[0] for d in task.demos], far_starts(task)])
    n = max(len(d) for d in task.demos) - 1
    t0 = time.perf_counter()
    paths, subtasks, _ = model.simulate(starts, dt=task.dt / substeps,
                                        n_steps=HOME_LENGTHS * n * substeps)
    step_us = 1e6 * (time.perf_counter() - t0) / (HOME_LENGTHS * n * substeps * len(starts))
    paths, subtasks = paths[:, ::substeps], subtasks[:, ::substeps]
    labels = model.predict_subtasks(task.X, task.ids)
    goal_mm = task.mm_per_unit * np.linalg.norm(model.attractors_[:, :3] - task.goals[:, :3],
                                                axis=1)
    goal_deg = np.degrees(quaternion_angle(model.attractors_[:, 3:], task.goals[:, 3:]))
    return dict(task=task.name, method="PoseHMMSequencer",
                fit_s=statistics.median(s for _, s in fits), step_us=step_us,
                labels=float(np.mean(labels == task.labels)), goal_mm=float(goal_mm.max()),
                goal_deg=float(goal_deg.max()),
                certified=bool(model.stability_margin_ >= model.eps),
                delay_s=hand_over_delay(task, subtasks[:len(task.demos)]),
                **path_metrics(task, paths[:len(task.demos)], paths)), paths, model


def _segments(task, k):
    """The demonstrations' pieces of subtask ``k``: poses, times (from 0), twists."""
    rows = [(d[s == k], t[s == k], w[s == k])
            for d, t, s, w in zip(task.demos, task.times, task.subtasks, task.twists)]
    return [p for p, _, _ in rows], [t - t[0] for _, t, _ in rows], [w for _, _, w in rows]


def _chain(task, roll, starts):
    """Each subtask's roll(k, poses, n_steps) for its median length, then the last on."""
    lengths = task.segment_lengths()
    total = max(len(d) for d in task.demos) - 1
    pieces, poses = [], starts
    for k, length in enumerate(lengths):
        n = length if k < len(lengths) - 1 else HOME_LENGTHS * total - sum(lengths[:-1])
        path = roll(k, poses, n)
        pieces.append(path if k == 0 else path[:, 1:])
        poses = path[:, -1]
    return np.concatenate(pieces, axis=1)


def run_oracle_chain(task, repeats, n_components=None):
    models, fit_s = [], 0.0
    for k in range(task.n_subtasks):
        demos, _, twists = _segments(task, k)
        X, y = np.vstack(demos), np.vstack(twists)
        ids = np.repeat(np.arange(len(demos)), [len(d) for d in demos])
        fits = [timed_fit(PoseLPVRegressor(random_state=SEED, **_components(n_components)),
                          X, y, ids) for _ in range(repeats)]
        models.append(fits[0][0])
        fit_s += statistics.median(s for _, s in fits)
    starts = np.vstack([[d[0] for d in task.demos], far_starts(task)])
    paths = _chain(task, lambda k, x, n: models[k].simulate(x, dt=task.dt, n_steps=n,
                                                            method="rk4"), starts)
    return dict(task=task.name, method="PoseLPVRegressor chain (true segments)", fit_s=fit_s,
                **path_metrics(task, paths[:len(task.demos)], paths)), paths


def run_peer_chain(task, repo):
    from peers.se3_lpvds_pose import fit_and_rollout

    fit_s = []

    def roll(k, poses, n):
        demos, times, _ = _segments(task, k)
        out = fit_and_rollout(repo, [d[:, :3] for d in demos], [d[:, 3:] for d in demos],
                              times, starts=poses, n_steps=n)
        fit_s.append(out["fit_time"])
        return out["start_rollouts"]

    starts = np.vstack([[d[0] for d in task.demos], far_starts(task)])
    method = "se3_lpvds chain (true segments, goals given)"
    try:
        paths = _chain(task, roll, starts)
    except Exception as exc:  # the peer's own failure is a result, not a crash
        return dict(task=task.name, method=method, note=f"failed: {exc}"), None
    return dict(task=task.name, method=method, fit_s=sum(fit_s),
                **path_metrics(task, paths[:len(task.demos)], paths)), paths


COLUMNS = ("task", "method", "fit_s", "dtw_mm", "angle_deg", "path_dtw_mm", "home", "worst_mm",
           "worst_deg", "labels", "goal_mm", "goal_deg", "delay_s", "step_us", "certified",
           "note")
FORMATS = {"fit_s": "{:.2f}", "dtw_mm": "{:.0f}", "angle_deg": "{:.2f}",
           "path_dtw_mm": "{:.0f}", "delay_s": "{:.2f}", "worst_mm": "{:.3g}",
           "worst_deg": "{:.3g}", "labels": "{:.3f}", "goal_mm": "{:.2f}",
           "goal_deg": "{:.2f}", "step_us": "{:.0f}"}


def write_table(rows, out):
    with open(out / "pose_sequences.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, restval="")
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(
            FORMATS.get(k, "{}").format(row[k]) if k in row else "" for k in COLUMNS) + " |")
    (out / "pose_sequences.md").write_text("\n".join(lines) + "\n")
    return "\n".join(lines)


def draw(task, paths, model, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_angle_to_goal, plot_pose_paths

    fig = plt.figure(figsize=(11, 4.5), dpi=80)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    n = min(len(d) for d in task.demos)
    demos = np.array([d[:n] for d in task.demos])
    every = max(n // 10, 1)
    plot_pose_paths(demos, ax=ax3, color="0.6", label="demonstrations", frame_every=every)
    plot_pose_paths(paths[:len(task.demos), :n], ax=ax3, color="tab:green",
                    label="PoseHMMSequencer", frame_every=every)
    ax3.scatter(*model.attractors_[:, :3].T, color="k", marker="x", label="learned goals")
    for s, goal in enumerate(model.attractors_):
        plot_angle_to_goal(paths[:1, :n], goal, dt=task.dt, ax=ax2, color=f"C{s}",
                           label=f"to goal {s + 1}")
    ax2.set_xlabel("time (s)")
    ax2.set_title("a rollout's angle to each subtask's goal")
    ax2.legend(fontsize=8)
    ax3.set_title(f"{task.name}: rollouts from the demos' starts")
    ax3.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "pose_sequences.png")
    plt.close(fig)


def _chain_names(text):
    names = text.split("+")
    if len(names) < 2:
        raise argparse.ArgumentTypeError(f"a chain names two or more parts joined by '+', "
                                         f"got {text!r}")
    return names


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clfd", type=Path, help="se3_lpvds's dataset/clfd folder")
    parser.add_argument("--se3-lpvds", type=Path, help="a checkout of SunannnSun/se3_lpvds")
    parser.add_argument("--chains", nargs="*", type=_chain_names,
                        default=[list(c) for c in LASA_CHAINS],
                        help="the LASA chains, each as shapes joined by '+' (default: three)")
    parser.add_argument("--clfd-chains", nargs="*", type=_chain_names,
                        default=[list(c) for c in CLFD_CHAINS],
                        help="the pairs of clfd tasks, each as 'first+second' (default: two)")
    parser.add_argument("--recorded", action="store_true",
                        help="also the LASA chains as recorded (noise, clock, pauses, gaps)")
    parser.add_argument("--repeats", type=int, default=3, help="fits per task (median time)")
    parser.add_argument("--components", type=int,
                        help="n_components of our models (default: the estimators' own)")
    parser.add_argument("--out", type=Path, default=Path("pose_sequences_results"),
                        help="folder for the table (.csv, .md) and the figure")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    tasks = [lasa_task(shapes, False) for shapes in args.chains]
    if args.recorded:
        tasks += [lasa_task(shapes, True) for shapes in args.chains]
    if args.clfd:
        tasks += [clfd_chain(args.clfd, names) for names in args.clfd_chains]
    rows, figure = [], None
    for task in tasks:
        row, paths, model = run_sequencer(task, args.repeats, args.components)
        found = [row, run_oracle_chain(task, args.repeats, args.components)[0]]
        if args.se3_lpvds is not None:
            found.append(run_peer_chain(task, args.se3_lpvds)[0])
        rows += found
        for r in found:
            print(f"{task.name} | {r['method']}: " + (r["note"] if "note" in r else (
                f"DTW {r['dtw_mm']:.0f} mm (path {r['path_dtw_mm']:.0f}), angle "
                f"{r['angle_deg']:.2f} deg, home {r['home']}, fit {r['fit_s']:.2f} s")),
                flush=True)
        if figure is None or task.name.startswith("RoboTasks9") and \
                not figure[0].name.startswith("RoboTasks9"):
            figure = (task, paths, model)
    print(write_table(rows, args.out))
    try:
        draw(*figure, args.out)
    except ImportError:
        print("matplotlib is not installed: no figure")
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
