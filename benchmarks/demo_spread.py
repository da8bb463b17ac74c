"""How far apart the LASA demonstrations themselves are, in the warp benchmark's DTW.

A scale for the DTW figures of ``warp_shapes.py``: for each LASA shape
(every 2nd sample, the same units and ``dtw_distance``),

* ``spread``: the mean over the 7 demos of the DTW between a demo and the
  *nearest other* demo, ``mean_k min_{j != k} DTW(d_k, d_j)``;
* ``heldout_spread``: the same for the split protocol, the mean over demos
  5-7 of the DTW to the nearest of demos 1-4.

A model whose rollout from a demo's start reproduced the nearest other
demonstration would score ``spread``. It is a description of the data, not
a lower bound: a rollout can pass between the demonstrations and beat it.
With ``--warp-results`` (``warp_shapes.py``'s CSV) the table puts the
models' DTW beside it and counts the shapes on which each is below it.

Writes ``demo_spread.csv`` and ``demo_spread.md`` to ``--out``.

Usage::

    python benchmarks/demo_spread.py --warp-results docs/results/warp/warp_shapes.csv \\
        --out docs/results/warp
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402
from lpv_estimators.metrics import dtw_distance  # noqa: E402

SUBSAMPLE = 2
TRAIN_DEMOS, TEST_DEMOS = range(4), range(4, 7)
CSV_FIELDS = ["shape", "spread", "heldout_spread"]


def nearest_other_dtw(demos, references=None):
    """Per demo, the DTW to the nearest reference (the other demos by default).

    Parameters
    ----------
    demos : list of ndarrays of shape (m_k, n)
    references : list of ndarrays, optional
        Compared against instead of the other demos (then a demo may be
        among them: it is not skipped).

    Returns
    -------
    ndarray of shape (len(demos),)
    """
    if references is None:
        return np.array([min(dtw_distance(x, y) for j, y in enumerate(demos) if j != k)
                         for k, x in enumerate(demos)])
    return np.array([min(dtw_distance(x, y) for y in references) for x in demos])


def spread_row(lasa):
    """``{"shape", "spread", "heldout_spread"}`` of one loaded shape (mm)."""
    demos = [lasa.data[lasa.sequence_ids == k] for k in range(7)]
    heldout = nearest_other_dtw([demos[k] for k in TEST_DEMOS], [demos[k] for k in TRAIN_DEMOS])
    return dict(shape=lasa.name, spread=float(np.mean(nearest_other_dtw(demos))),
                heldout_spread=float(np.mean(heldout)))


def read_warp_results(path):
    """``{(shape, warp): row}`` of ``warp_shapes.csv`` (DTW columns as floats)."""
    if path is None:
        return {}
    with open(path) as f:
        return {(r["shape"], r["warp"]): {"dtw": float(r["dtw"]),
                                          "heldout_dtw": float(r["heldout_dtw"])}
                for r in csv.DictReader(f)}


def table_lines(rows, models):
    """Markdown: spread per shape (and the models' DTW beside it), medians, counts."""
    shapes = [r["shape"] for r in rows]
    known = [s for s in shapes if (s, "none") in models and (s, "auto") in models]
    head = "| shape | spread mm (full / split) |"
    if known:
        head += " DTW none / auto | held-out DTW none / auto |"
    lines = [head, "|---" * (2 + 2 * bool(known)) + "|"]
    for r in rows:
        line = f"| {r['shape']} | {r['spread']:.0f} / {r['heldout_spread']:.0f} |"
        if r["shape"] in known:
            a, b = models[(r["shape"], "none")], models[(r["shape"], "auto")]
            line += (f" {a['dtw']:.0f} / {b['dtw']:.0f} |"
                     f" {a['heldout_dtw']:.0f} / {b['heldout_dtw']:.0f} |")
        elif known:
            line += " | |"
        lines.append(line)
    median = f"| **median ({len(rows)})** | {np.median([r['spread'] for r in rows]):.0f} / " \
             f"{np.median([r['heldout_spread'] for r in rows]):.0f} |"
    if known:  # the models' medians over the shapes they were run on
        median += "".join(
            " " + " / ".join(f"{np.median([models[(s, w)][k] for s in known]):.0f}"
                             for w in ("none", "auto")) + " |" for k in ("dtw", "heldout_dtw"))
    lines.append(median)
    if known:
        by = {r["shape"]: r for r in rows}
        lines.append("")
        for warp in ("none", "auto"):
            full = sum(models[(s, warp)]["dtw"] < by[s]["spread"] for s in known)
            split = sum(models[(s, warp)]["heldout_dtw"] < by[s]["heldout_spread"]
                        for s in known)
            lines.append(f"- warp={warp}: DTW below the spread on {full}/{len(known)} shapes "
                         f"(full protocol), held-out DTW below it on {split}/{len(known)}.")
    return lines


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.epilog = "\n".join(__doc__.splitlines()[1:])
    parser.add_argument("--shapes", nargs="+", metavar="SHAPE", choices=lasa_shape_names(),
                        help="LASA shapes (default: all 26 single shapes)")
    parser.add_argument("--warp-results", metavar="CSV",
                        help="warp_shapes.py's CSV, to put the models' DTW beside the spread")
    parser.add_argument("--out", default="demo_spread_results", metavar="DIR",
                        help="output folder (default: %(default)s/)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    shapes = args.shapes or lasa_shape_names("single")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for shape in shapes:
        rows.append(spread_row(load_lasa(shape, subsample=SUBSAMPLE)))
        print(f"{shape:>16}: spread {rows[-1]['spread']:6.0f} mm, held-out "
              f"{rows[-1]['heldout_spread']:6.0f} mm", flush=True)
    header = ["# The demonstrations' own spread: DTW to the nearest other demonstration", "",
              f"{len(shapes)} LASA shapes, subsample={SUBSAMPLE}; full: mean over the 7 demos "
              "of the DTW to the nearest other demo; split: demos 5-7 to the nearest of "
              "demos 1-4 (mm).", ""]
    text = "\n".join(header + table_lines(rows, read_warp_results(args.warp_results))) + "\n"
    print("\n" + text)
    with open(out / "demo_spread.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    (out / "demo_spread.md").write_text(text)
    print(f"wrote {out}")
    return rows


if __name__ == "__main__":
    main()
