"""Where ``warp="auto"``'s fit time goes on LASA, next to the plain fit in the same run.

For each LASA shape (every 2nd sample, C=7, attractor unknown, the package
defaults, ``random_state=0``) this fits :class:`StableLPVRegressor` with
``warp=None`` and ``warp="auto"`` ``--repeats`` times, alternating, and
reports per shape the median wall time of each, their ratio (the machine's
speed cancels in it), and the CPU time of the auto fit's parts (this process's;
with ``--n-jobs`` the auto fit's candidates and held-out folds also run in
worker processes, whose time it does not see): the LPV-EM
runs, the joint fits (``warp_joint.optimize_warp``), the greedy fits
(``warp_fit.fit_translation_warp``, also those of the refinement), the latent
rollouts (``warp_fit.latent_rollouts`` with their DTW: those that score the
candidates, check their arrival and guide the refinement) and the rest. Writes ``warp_speed.csv`` and
``warp_speed.md`` to ``--out``.

The package is imported from wherever Python finds it, so an earlier
revision is timed by pointing ``PYTHONPATH`` at a checkout of it (``git
worktree add /tmp/old REV``; ``PYTHONPATH=/tmp/old python
benchmarks/warp_speed.py ...``). Run it alone; it sets one BLAS thread unless
the environment sets another.

Usage::

    python benchmarks/warp_speed.py --shapes Worm Saeghe Trapezoid --repeats 3
    python benchmarks/warp_speed.py --out docs/results/warp_speed       # all 26, ~10 min
    python benchmarks/warp_speed.py --n-jobs 2 --shapes Worm Line       # both cores
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

from common.checks import add_shapes_option, timed_fit  # noqa: E402

import lpv_estimators  # noqa: E402
from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import load_lasa  # noqa: E402
from lpv_estimators.lpv import runs, warp_fit, warp_select  # noqa: E402

N_COMPONENTS, SUBSAMPLE, SEED = 7, 2, 0
#: the auto fit's parts: (module, function name, label), each name where its callers
#: look it up; the first that is entered owns the time until it returns (a joint fit's
#: own work is not also counted as EM's)
PARTS = [(runs, "fit_lpv_em", "em"), (warp_select, "optimize_warp", "joint"),
         (warp_select, "fit_translation_warp", "greedy"),
         (warp_fit, "fit_translation_warp", "greedy"),
         (warp_select, "rollout_errors", "rollouts"), (warp_fit, "rollout_errors", "rollouts"),
         (warp_fit, "latent_rollouts", "rollouts")]
FIELDS = ["shape", "none_s", "auto_s", "ratio", "em_cpu_s", "joint_cpu_s", "greedy_cpu_s",
          "rollouts_cpu_s", "other_cpu_s", "warp_steps"]


@contextmanager
def part_times():
    """A Counter of the CPU seconds spent in each of ``PARTS`` while the block runs."""
    spent, inside = Counter(), []
    originals = [(module, name, getattr(module, name)) for module, name, _ in PARTS]

    def timed(function, label):
        def wrapper(*args, **kwargs):
            if inside:
                return function(*args, **kwargs)
            inside.append(label)
            start = time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                spent[label] += time.process_time() - start
                inside.pop()
        return wrapper

    for (module, name, label), (_, _, function) in zip(PARTS, originals):
        setattr(module, name, timed(function, label))
    try:
        yield spent
    finally:
        for module, name, function in originals:
            setattr(module, name, function)


def measure(name, repeats, n_jobs=None):
    """One shape's row: median wall times, their ratio, the median parts of the auto fit
    (``n_jobs``: the auto fit's; the plain fit has one run to make)."""
    lasa = load_lasa(name, subsample=SUBSAMPLE)
    walls, parts = {None: [], "auto": []}, []
    for _ in range(repeats):
        for warp in (None, "auto"):
            model = StableLPVRegressor(n_components=N_COMPONENTS, warp=warp, random_state=SEED,
                                       n_jobs=n_jobs if warp else None)
            with part_times() as spent:
                cpu = time.process_time()
                model, seconds = timed_fit(model, lasa.data, lasa.target, lasa.sequence_ids)
                cpu = time.process_time() - cpu
            walls[warp].append(seconds)
            if warp == "auto":
                parts.append(dict(spent, other=cpu - sum(spent.values())))
    row = {"shape": name, "none_s": statistics.median(walls[None]),
           "auto_s": statistics.median(walls["auto"]),
           "warp_steps": model.warp_.n_steps if model.warp_ is not None else 0}
    row["ratio"] = row["auto_s"] / row["none_s"]
    for label in ("em", "joint", "greedy", "rollouts", "other"):
        row[f"{label}_cpu_s"] = statistics.median(p.get(label, 0.0) for p in parts)
    return row


def table_lines(rows):
    """The Markdown table of ``rows`` and their medians."""
    lines = ["| shape | fit s (none / auto) | auto / none | auto CPU s: EM / joint / greedy / "
             "rollouts / other | warp steps |", "|---|---|---|---|---|"]
    for r in rows + [median_row(rows)]:
        lines.append(f"| {r['shape']} | {r['none_s']:.2f} / {r['auto_s']:.2f} | "
                     f"{r['ratio']:.1f}x | {r['em_cpu_s']:.2f} / {r['joint_cpu_s']:.2f} / "
                     f"{r['greedy_cpu_s']:.2f} / {r['rollouts_cpu_s']:.2f} / "
                     f"{r['other_cpu_s']:.2f} | {r['warp_steps']} |")
    return lines


def median_row(rows):
    """The column medians, as a row named ``**median (k)**``."""
    row = {key: statistics.median(r[key] for r in rows) for key in FIELDS[1:]}
    row["shape"], row["warp_steps"] = f"**median ({len(rows)})**", ""
    return row


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_shapes_option(parser)
    parser.add_argument("--repeats", type=int, default=3, metavar="N",
                        help="fits per shape and warp, alternating (default: 3)")
    parser.add_argument("--n-jobs", type=int, default=None, metavar="N",
                        help="n_jobs of the auto fits (default: None, the package default)")
    parser.add_argument("--out", type=Path, default=Path("warp_speed_results"),
                        help="output folder (default: warp_speed_results/)")
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    print(f"lpv_estimators from {Path(lpv_estimators.__file__).parent}; "
          f"auto fits with n_jobs={args.n_jobs}")
    rows = []
    for name in args.shapes:
        rows.append(measure(name, args.repeats, args.n_jobs))
        print(f"{name:>16s}: none {rows[-1]['none_s']:.2f} s, auto {rows[-1]['auto_s']:.2f} s "
              f"({rows[-1]['ratio']:.1f}x)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "warp_speed.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    lines = table_lines(rows)
    (args.out / "warp_speed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
