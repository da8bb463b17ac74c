"""The default warp against the previous search on LASA sampled, phased and noised another way.

``warp_shapes.py`` fits every 2nd recorded sample from the first. This script
takes every ``--every``-th sample from sample ``--phase`` of every
demonstration, adds Gaussian position noise of ``--noise`` mm (seeded), keeps
the recorded velocities, and fits :class:`StableLPVRegressor` with the
package's defaults (``random_state=0``) twice: as it is, and with the search as
it was before the straightened targets (``AUTO_STRAIGHTENING = 0``,
``AUTO_HELDOUT_MARGIN = 0``). Per shape: the mean DTW (mm) between each
demonstration as fitted and the RK4 rollout from its start
(``common.lasa_rollouts.mean_dtw``), the warp's steps and the fit time.

Writes ``warp_resampled.csv`` and ``warp_resampled.md`` to ``--out``.

Usage::

    python benchmarks/warp_resampled.py --out DIR            # 12 shapes, ~2 min
    python benchmarks/warp_resampled.py --shapes NShape --every 4 --phase 3 --noise 1.0
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import statistics  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from common.checks import timed_fit  # noqa: E402
from common.lasa_rollouts import mean_dtw, stack_demos  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402
from lpv_estimators.lpv import warp_select  # noqa: E402

#: the shapes the straightened targets changed most, and some they should leave alone
SHAPES = ["NShape", "Zshape", "WShape", "Sshape", "heee", "Sharpc", "Spoon", "Angle", "GShape",
          "Snake", "Worm", "Saeghe"]
#: the search before the straightened targets: its constants as they were
PREVIOUS = {"AUTO_STRAIGHTENING": 0.0, "AUTO_HELDOUT_MARGIN": 0.0}


def resampled(name, every, phase, noise, rng):
    """``[(X, y, t), ...]``: every ``every``-th sample from ``phase``, positions noised."""
    lasa = load_lasa(name, subsample=1)
    demos = []
    for k in np.unique(lasa.sequence_ids):
        rows = np.flatnonzero(lasa.sequence_ids == k)[phase::every]
        x = lasa.data[rows] + noise * rng.standard_normal((len(rows), lasa.data.shape[1]))
        demos.append((x, lasa.target[rows], lasa.time[rows]))
    return demos


def fit_row(name, demos, search):
    """One fit with the search ``"default"`` or ``"previous"``: its CSV row."""
    X, y, ids = stack_demos(demos)
    saved = {key: getattr(warp_select, key) for key in PREVIOUS}
    try:
        if search == "previous":
            for key, value in PREVIOUS.items():
                setattr(warp_select, key, value)
        model, seconds = timed_fit(StableLPVRegressor(random_state=0), X, y, ids)
    finally:
        for key, value in saved.items():
            setattr(warp_select, key, value)
    dtw, _ = mean_dtw(model, demos)
    return dict(shape=name, search=search, dtw=dtw, warp_steps=model.warp_.n_steps,
                fit_s=seconds)


def summary(rows):
    """Markdown lines: per shape the two DTWs, then the medians and the count lower."""
    by = {(r["shape"], r["search"]): r for r in rows}
    shapes = list(dict.fromkeys(r["shape"] for r in rows))
    lines = ["| shape | DTW mm (previous / default) | warp steps | fit s |",
             "|---|---|---|---|"]
    for s in shapes:
        p, d = by[(s, "previous")], by[(s, "default")]
        lines.append(f"| {s} | {p['dtw']:.0f} / {d['dtw']:.0f} | {p['warp_steps']} / "
                     f"{d['warp_steps']} | {p['fit_s']:.2f} / {d['fit_s']:.2f} |")
    prev = [by[(s, "previous")]["dtw"] for s in shapes]
    new = [by[(s, "default")]["dtw"] for s in shapes]
    lower = sum(n < 0.98 * p for p, n in zip(prev, new))
    higher = sum(n > 1.02 * p for p, n in zip(prev, new))
    lines += ["", f"- DTW median {statistics.median(prev):.0f} -> {statistics.median(new):.0f} "
              f"mm; more than 2% lower on {lower}, higher on {higher} of {len(shapes)}."]
    return lines


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shapes", nargs="+", choices=lasa_shape_names(), metavar="SHAPE",
                        default=SHAPES, help="LASA shapes (default: 12, see SHAPES)")
    parser.add_argument("--every", type=int, default=3, help="keep every k-th sample (3)")
    parser.add_argument("--phase", type=int, default=1, help="from this sample (1)")
    parser.add_argument("--noise", type=float, default=0.3,
                        help="position noise, mm (0.3; seed 0)")
    parser.add_argument("--out", default="warp_resampled_results", metavar="DIR",
                        help="folder for warp_resampled.csv and warp_resampled.md")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    if not 0 <= args.phase < args.every:
        raise SystemExit("--phase must be in [0, --every)")
    rows = []
    for name in args.shapes:
        demos = resampled(name, args.every, args.phase, args.noise,
                          np.random.default_rng(0))
        for search in ("previous", "default"):
            rows.append(fit_row(name, demos, search))
            r = rows[-1]
            print(f"{name:>10s} {search:>8s}: DTW {r['dtw']:6.0f} mm, warp steps "
                  f"{r['warp_steps']:2d}, fit {r['fit_s']:.2f} s", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "warp_resampled.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# LASA, every {args.every}th sample from sample {args.phase}, "
             f"{args.noise} mm noise: the search before and after the straightened targets",
             ""] + summary(rows)
    (out / "warp_resampled.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
