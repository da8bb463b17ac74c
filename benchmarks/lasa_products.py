"""Real demonstrations in 4 and 6 dimensions: LASA shapes side by side, per Lyapunov form.

The synthetic families of ``dimension_scaling.py`` have a known ``P``, but
they are the package's own generator. These are recorded human motions in
more than three dimensions: demonstration ``k`` of two (or three) LASA shapes
taken sample by sample as one path in 4-D (6-D), as if two hands drew both
shapes at once, every 2nd sample, cut to the shorter recording; velocities
by central differences in the first shape's time stamps; the goal is the
origin of every part. Above ``AUTO_MAX_STATE_DIM`` no warp is searched, so
these fits are the plain LPV-EM of each form.

Per group and form (C=7, attractor unknown, ``sequence_ids`` given,
``random_state=0``):

* **full**: fit on the 7 demonstrations, ``dtw`` (mean over them of the DTW
  between a demonstration and an RK4 rollout from its start, for its length;
  mm), ``r2`` (``score`` on the training samples), ``fit_s``;
* **split**: fit on demonstrations 1-4, ``heldout_dtw`` and ``heldout_r2``
  on 5-7.

Every fit's certificate is checked. Writes ``lasa_products.csv`` and
``lasa_products.md`` to ``--out``.

Usage::

    python benchmarks/lasa_products.py                 # 12 groups, 3 forms, ~2 min
    python benchmarks/lasa_products.py --forms learned likelihood --groups Angle+CShape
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

from common.checks import certified, path_dtw, timed_fit  # noqa: E402
from common.lasa_rollouts import rollouts, stack_demos  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402

#: pairs and triples of shapes; every single shape appears once or twice
GROUPS = ("Angle+CShape", "GShape+Snake", "BendedLine+JShape_2", "Leaf_1+Sshape",
          "WShape+PShape", "Khamesh+Spoon", "Trapezoid+heee", "Sine+Worm", "LShape+NShape",
          "Angle+GShape+Sharpc", "DoubleBendedLine+Leaf_2+RShape", "Saeghe+Zshape+JShape")
FORMS = ("learned", "likelihood", "identity")
N_COMPONENTS = 7
SEED = 0


def product_demos(names, subsample=2):
    """``[(X, y, t), ...]``: demonstration ``k`` of every shape in ``names``, side by side."""
    shapes = [load_lasa(name, subsample=subsample) for name in names]
    demos = []
    for k in np.unique(shapes[0].sequence_ids):
        parts = [s.data[s.sequence_ids == k] for s in shapes]
        length = min(len(p) for p in parts)
        t = shapes[0].time[shapes[0].sequence_ids == k][:length]
        x = np.hstack([p[:length] for p in parts])
        demos.append((x, np.gradient(x, t - t[0], axis=0), t - t[0]))
    return demos


def _mean_dtw(model, demos):
    paths = rollouts(model, demos)
    return float(np.mean([path_dtw(x, p) for (x, _, _), p in zip(demos, paths)]))


def group_rows(group, forms):
    demos = product_demos(group.split("+"))
    held_in, held_out = demos[:4], demos[4:]
    rows = []
    for form in forms:
        def fit(train):
            model = StableLPVRegressor(n_components=N_COMPONENTS, lyapunov=form,
                                       random_state=SEED)
            return timed_fit(model, *stack_demos(train))

        model, fit_s = fit(demos)
        split, _ = fit(held_in)
        X, y, _ = stack_demos(demos)
        Xo, yo, _ = stack_demos(held_out)
        rows.append(dict(
            group=group, n_state=X.shape[1], form=form, fit_s=fit_s, r2=model.score(X, y),
            dtw=_mean_dtw(model, demos), heldout_r2=split.score(Xo, yo),
            heldout_dtw=_mean_dtw(split, held_out),
            cond_p=float(np.linalg.cond(model.lyapunov_matrix_)),
            certified=certified(model) and certified(split)))
        print(f"{group:32s} {form:10s} DTW {rows[-1]['dtw']:7.0f}  held-out "
              f"{rows[-1]['heldout_dtw']:7.0f}  R2 {rows[-1]['r2']:.3f} / held-out "
              f"{rows[-1]['heldout_r2']:.3f}  fit {fit_s:5.2f} s  certified "
              f"{rows[-1]['certified']}", flush=True)
    return rows


def summary(rows, forms):
    """Markdown: per form, medians over the groups and the groups it beats the first form on."""
    base = {r["group"]: r for r in rows if r["form"] == forms[0]}
    lines = [f"| form | DTW median (mm) | held-out DTW median | held out lower / higher than "
             f"{forms[0]} (2%) | R^2 median (held out) | fit s median | certified |",
             "|---|---|---|---|---|---|---|"]
    for form in forms:
        sel = [r for r in rows if r["form"] == form]

        def med(key, sel=sel):
            return statistics.median(r[key] for r in sel)

        lower = sum(r["heldout_dtw"] < 0.98 * base[r["group"]]["heldout_dtw"] for r in sel)
        higher = sum(r["heldout_dtw"] > 1.02 * base[r["group"]]["heldout_dtw"] for r in sel)
        lines.append(f"| {form} | {med('dtw'):.0f} | {med('heldout_dtw'):.0f} | "
                     f"{lower} / {higher} | {med('r2'):.3f} ({med('heldout_r2'):.3f}) | "
                     f"{med('fit_s'):.2f} | {sum(r['certified'] for r in sel)}/{len(sel)} |")
    return lines


def _group(text):
    """``A+B[+C]`` of single LASA shapes (argparse type)."""
    names = text.split("+")
    unknown = [name for name in names if name not in lasa_shape_names()]
    if len(names) < 2 or unknown:
        raise argparse.ArgumentTypeError(
            f"{text!r}: join two or more of {', '.join(lasa_shape_names())} by '+'")
    return text


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--groups", nargs="+", type=_group, default=list(GROUPS),
                        metavar="A+B[+C]",
                        help="shapes joined by '+' (default: the 12 of GROUPS)")
    parser.add_argument("--forms", nargs="+", default=list(FORMS),
                        choices=["learned", "likelihood", "identity"],
                        help="Lyapunov forms; the first is the one the others are held against")
    parser.add_argument("--out", default="lasa_products_results", metavar="DIR",
                        help="folder for lasa_products.csv and lasa_products.md")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    rows = [row for group in args.groups for row in group_rows(group, args.forms)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "lasa_products.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# LASA shapes side by side (4-D, 6-D): C={N_COMPONENTS}, random_state={SEED}, "
             f"no warp searched; wall time {time.perf_counter() - t0:.0f} s", ""]
    lines += summary(rows, args.forms)
    (out / "lasa_products.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'lasa_products.csv'} and lasa_products.md")
    return rows


if __name__ == "__main__":
    main()
