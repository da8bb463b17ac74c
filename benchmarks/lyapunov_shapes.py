"""LPV-EM with the identity and the learned quadratic Lyapunov function, shape by shape.

For each LASA shape (every 2nd sample, all 7 demonstrations, C=7, attractor
unknown, ``random_state=0``) this fits :class:`StableLPVRegressor` twice:

* ``lyapunov="identity"``: ``A_c + A_c^T >= eps I`` (the paper's form: the
  Euclidean distance to the attractor decreases along every trajectory);
* ``lyapunov="learned"``: ``A_c^T P + P A_c >= eps P`` with
  ``V(x) = (x - x*)^T P (x - x*)`` and ``P`` learned jointly with the
  attractor (the package's default).

Per shape and form it reports

* ``fit_s``: wall-clock time of ``fit`` (s);
* ``velocity_rmse``: the paper's velocity error on the demonstrations,
  :func:`lpv_estimators.metrics.velocity_rmse` (mm/s);
* ``dtw``: the mean over the 7 demos of
  :func:`lpv_estimators.metrics.dtw_distance` between the demo and an RK4
  rollout from its start at the demo's own time step for the demo's length
  (mm, summed over the warping path);
* ``attractor_error``: distance of the learned attractor from the true one (mm);
* ``arrival_ratio``: explicit Euler rollout from each demo's start at the
  demo's own median time step; the first time within 1 mm of the model's
  attractor divided by the demo's duration; the maximum over the 7 demos
  (``inf``: not there within 20 durations); as ``arrival_ratio_max`` in
  ``lasa_benchmark.py``;
* ``certified``: the certificate in the chosen form, re-checked from the
  fitted arrays (``common/checks.py``).

It prints the per-shape table and the medians over shapes, and writes to
``--out DIR``:

* ``lyapunov_shapes.csv``: one row per shape and form (also the stability
  margin, EM iterations and the learned ``P``);
* ``lyapunov_shapes.md``: the printed table;
* ``lyapunov_shapes.png``: per shape, the identity form (upper row) and the
  learned form (lower row): demonstrations (black), rollouts (red),
  streamlines (grey), the learned attractor (magenta star) and, for the
  learned form, 3 level sets of ``V`` (blue, dashed; through the farthest
  demo start, in ``V``, and at 1/2 and 1/4 of its distance). With more
  than 8 shapes the row pairs continue below, 8 shapes per pair.

Usage::

    python benchmarks/lyapunov_shapes.py                  # the 8 default shapes, ~20 s
    python benchmarks/lyapunov_shapes.py --all            # all 26 single shapes, ~1 min
    python benchmarks/lyapunov_shapes.py --shapes CShape Snake --out /tmp/lyap
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from common.checks import certified, timed_fit  # noqa: E402
from common.lasa_rollouts import arrival_ratios, demo_arrays, mean_dtw  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402
from lpv_estimators.metrics import attractor_error, velocity_rmse  # noqa: E402

DEFAULT_SHAPES = ["Angle", "CShape", "GShape", "Sshape", "Khamesh", "NShape", "Snake", "heee"]
FORMS = ["identity", "learned"]
N_COMPONENTS = 7
SUBSAMPLE = 2
SEED = 0
COLUMNS_PER_FIGURE_ROW = 4
LEVEL_FRACTIONS = (0.25, 0.5, 1.0)  # of the farthest demo start's sqrt(V)

CSV_FIELDS = ["shape", "lyapunov", "fit_s", "velocity_rmse", "dtw", "attractor_error",
              "arrival_ratio", "certified", "stability_margin", "eps", "n_iter", "converged",
              "attractor_x", "attractor_y", "P_11", "P_12", "P_22"]


def fit_and_measure(lasa, lyapunov, *, n_components=N_COMPONENTS, seed=SEED):
    """Fit one form on all 7 demos; returns (model, row, rollouts)."""
    model = StableLPVRegressor(n_components=n_components, attractor=None, lyapunov=lyapunov,
                               warp=None, random_state=seed)
    model, fit_s = timed_fit(model, lasa.data, lasa.target)
    demos = demo_arrays(lasa, range(7))
    dtw, paths = mean_dtw(model, demos)
    P = np.asarray(model.lyapunov_matrix_, dtype=float)
    row = dict(
        shape=lasa.name, lyapunov=lyapunov, fit_s=fit_s,
        velocity_rmse=velocity_rmse(lasa.target, model.predict(lasa.data)),
        dtw=dtw,
        attractor_error=attractor_error(lasa.attractor, model.attractor_),
        arrival_ratio=float(np.max(arrival_ratios(model, demos))),
        certified=certified(model),
        stability_margin=float(model.stability_margin_), eps=float(model.eps),
        n_iter=int(model.n_iter_), converged=bool(model.converged_),
        attractor_x=float(model.attractor_[0]), attractor_y=float(model.attractor_[1]),
        P_11=float(P[0, 0]), P_12=float(P[0, 1]), P_22=float(P[1, 1]),
    )
    return model, row, paths


# ----------------------------------------------------------------------------- table

TABLE_COLUMNS = [("fit_s", "fit s", "{:.2f}"), ("velocity_rmse", "vel. RMSE mm/s", "{:.2f}"),
                 ("dtw", "DTW mm", "{:.0f}"), ("attractor_error", "attr. err. mm", "{:.2f}"),
                 ("arrival_ratio", "arrival ratio", "{:.2f}")]


def table_lines(rows):
    """Markdown table: one line per shape, identity / learned in each cell, then the medians."""
    by = {(r["shape"], r["lyapunov"]): r for r in rows}
    shapes = list(dict.fromkeys(r["shape"] for r in rows))
    head = ("| shape | " + " | ".join(f"{label} (I / P)" for _, label, _ in TABLE_COLUMNS)
            + " | DTW P/I | certified (I / P) |")
    lines = [head, "|---" * (len(TABLE_COLUMNS) + 3) + "|"]
    for s in shapes:
        i, p = by[(s, "identity")], by[(s, "learned")]
        cells = [f"{fmt.format(i[k])} / {fmt.format(p[k])}" for k, _, fmt in TABLE_COLUMNS]
        cert = f"{'yes' if i['certified'] else 'NO'} / {'yes' if p['certified'] else 'NO'}"
        lines.append(f"| {s} | " + " | ".join(cells)
                     + f" | {p['dtw'] / i['dtw']:.2f} | {cert} |")
    med = []
    for k, _, fmt in TABLE_COLUMNS:
        mi = np.median([by[(s, "identity")][k] for s in shapes])
        mp = np.median([by[(s, "learned")][k] for s in shapes])
        med.append(f"{fmt.format(mi)} / {fmt.format(mp)}")
    ratio = np.median([by[(s, "learned")]["dtw"] / by[(s, "identity")]["dtw"] for s in shapes])
    ci = sum(by[(s, "identity")]["certified"] for s in shapes)
    cp = sum(by[(s, "learned")]["certified"] for s in shapes)
    lines.append(f"| **median ({len(shapes)} shapes)** | " + " | ".join(med)
                 + f" | {ratio:.2f} | {ci}/{len(shapes)} / {cp}/{len(shapes)} |")
    return lines


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in CSV_FIELDS})


# ----------------------------------------------------------------------------- figure

def _draw(ax, lasa, model, row, paths):
    lo, hi = lasa.data.min(0), lasa.data.max(0)
    pad = 0.12 * (hi - lo)
    gx = np.linspace(lo[0] - pad[0], hi[0] + pad[0], 70)
    gy = np.linspace(lo[1] - pad[1], hi[1] + pad[1], 70)
    GX, GY = np.meshgrid(gx, gy)
    grid = np.column_stack([GX.ravel(), GY.ravel()])
    V = model.predict(grid)
    ax.streamplot(gx, gy, V[:, 0].reshape(GX.shape), V[:, 1].reshape(GX.shape),
                  color="0.72", density=0.9, linewidth=0.5, arrowsize=0.6, zorder=1)
    for k in range(7):
        x = lasa.data[lasa.sequence_ids == k]
        ax.plot(x[:, 0], x[:, 1], color="k", lw=1.0, alpha=0.75, zorder=2)
    for p in paths:
        ax.plot(p[:, 0], p[:, 1], color="tab:red", lw=1.0, zorder=3)
    goal = np.asarray(model.attractor_, dtype=float)
    if row["lyapunov"] == "learned":
        Vq = model.policy_.lyapunov_value(grid).reshape(GX.shape)
        starts = np.array([lasa.data[lasa.sequence_ids == k][0] for k in range(7)])
        vmax = float(np.max(model.policy_.lyapunov_value(starts)))
        levels = [vmax * f ** 2 for f in LEVEL_FRACTIONS]
        ax.contour(GX, GY, Vq, levels=levels, colors="tab:blue", linestyles="--",
                   linewidths=0.9, zorder=2)
    ax.plot(*goal, "*", color="magenta", ms=11, mec="k", mew=0.6, zorder=5)
    ax.set_xlim(gx[0], gx[-1])
    ax.set_ylim(gy[0], gy[-1])
    ax.set_aspect("equal", adjustable="box")
    ax.tick_params(labelsize=9, pad=1)
    ax.set_title(f"{lasa.name}, {row['lyapunov']}\nDTW {row['dtw']:.0f} mm, "
                 f"arrival {row['arrival_ratio']:.2f}", fontsize=10, pad=3)


def figure(results, path):
    """``results``: list of (lasa, {form: (model, row, paths)}) in shape order."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    n = len(results)
    ncols = min(n, COLUMNS_PER_FIGURE_ROW)
    nblocks = -(-n // ncols)
    # A constrained layout keeps titles, labels and the legend clear of each other.
    fig, axes = plt.subplots(2 * nblocks, ncols, squeeze=False, layout="constrained",
                             figsize=(2.5 * ncols + 0.4, 2.75 * 2 * nblocks + 1.0))
    for j in range(nblocks * ncols):
        b, c = divmod(j, ncols)
        for f, form in enumerate(FORMS):
            ax = axes[2 * b + f, c]
            if j >= n:
                ax.axis("off")
                continue
            lasa, fits = results[j]
            _draw(ax, lasa, *fits[form])
            if c == 0:
                ax.set_ylabel(f"{form}\ny (mm)", fontsize=10)
            if f == 1:
                ax.set_xlabel("x (mm)", fontsize=10, labelpad=1)
    handles = [Line2D([], [], color="k", lw=1.0, label="demonstrations"),
               Line2D([], [], color="tab:red", lw=1.0, label="rollouts from the demo starts"),
               Line2D([], [], color="0.72", lw=1.0, label="streamlines"),
               Line2D([], [], color="tab:blue", ls="--", lw=0.9,
                      label="level sets of V = (x-x*)ᵀP(x-x*) (learned)"),
               Line2D([], [], marker="*", color="magenta", mec="k", ls="", ms=10,
                      label="learned attractor x*")]
    fig.suptitle(f"LPV-EM, C={results[0][1]['identity'][0].n_components}, attractor unknown; "
                 "in each pair of rows:\nidentity (A+Aᵀ ≥ εI) above, learned (AᵀP+PA ≥ εP) "
                 "below", fontsize=11)
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=10,
               frameon=False)
    _save_png(fig, path, dpi=110)
    plt.close(fig)


def _save_png(fig, path, dpi):
    # Streamlines and antialiased lines make large true-colour PNGs; a 256-colour
    # palette looks the same and is about 3x smaller.
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
            path, optimize=True)


# ----------------------------------------------------------------------------- main

EPILOG = """\
Fits StableLPVRegressor(n_components=C, attractor=None, lyapunov=FORM, warp=None,
random_state=SEED) on all 7 demos of each shape, FORM in {identity, learned}:
  identity  A_c + A_c^T >= eps I (the paper's form)
  learned   A_c^T P + P A_c >= eps P, V = (x - x*)^T P (x - x*), P learned

measures per shape and form (table cells: identity / learned):
  fit s          wall-clock time of fit
  vel. RMSE      lpv_estimators.metrics.velocity_rmse on the demos (mm/s)
  DTW            mean over the 7 demos of metrics.dtw_distance between the demo
                 and an RK4 rollout from its start at its own time step for its
                 length (mm)
  attr. err.     distance of the learned attractor from the true one (mm)
  arrival ratio  Euler rollout from each demo start at the demo's median time
                 step: first time within 1 mm of the model's attractor / the
                 demo's duration, max over demos (inf: not within 20 durations)
  certified      stability_margin_ >= eps (the certificate in the chosen form)
  DTW P/I        learned DTW / identity DTW

outputs in --out (full paths are printed):
  lyapunov_shapes.csv  one row per shape and form (also margin, EM iterations, P)
  lyapunov_shapes.md   the printed table with the medians over shapes
  lyapunov_shapes.png  per shape: identity (upper row), learned (lower row);
                       demos black, rollouts red, streamlines grey, learned
                       attractor magenta star, 3 level sets of V (learned) blue

examples:
  python benchmarks/lyapunov_shapes.py                  # 8 shapes, ~20 s
  python benchmarks/lyapunov_shapes.py --all --out docs/results/lyapunov
  python benchmarks/lyapunov_shapes.py --shapes CShape Snake --out /tmp/lyap
"""


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--shapes", nargs="+", metavar="SHAPE", choices=lasa_shape_names("all"),
                       help="LASA shapes to run (default: %s)" % " ".join(DEFAULT_SHAPES))
    which.add_argument("--all", action="store_true",
                       help="all 26 single shapes (lasa_shape_names('single'))")
    parser.add_argument("--out", default="lyapunov_shapes_results", metavar="DIR",
                        help="output folder (default: lyapunov_shapes_results/)")
    parser.add_argument("--n-components", type=int, default=N_COMPONENTS, metavar="C",
                        help="number of components C (default: %d)" % N_COMPONENTS)
    parser.add_argument("--subsample", type=int, default=SUBSAMPLE,
                        help="keep every k-th sample of each demo (default: %d)" % SUBSAMPLE)
    parser.add_argument("--seed", type=int, default=SEED,
                        help="random_state of both fits (default: %d)" % SEED)
    parser.add_argument("--no-figure", action="store_true",
                        help="skip lyapunov_shapes.png")
    return parser


def parse_args(argv):
    return build_parser().parse_args(argv)


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else list(argv))
    shapes = lasa_shape_names("single") if args.all else (args.shapes or DEFAULT_SHAPES)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rows, results = [], []
    for shape in shapes:
        lasa = load_lasa(shape, subsample=args.subsample)
        fits = {}
        for form in FORMS:
            fits[form] = fit_and_measure(lasa, form, n_components=args.n_components,
                                         seed=args.seed)
            rows.append(fits[form][1])
        results.append((lasa, fits))
        i, p = fits["identity"][1], fits["learned"][1]
        print(f"{shape:>12}: DTW {i['dtw']:6.0f} -> {p['dtw']:6.0f} mm, fit "
              f"{i['fit_s']:.2f} / {p['fit_s']:.2f} s", flush=True)
    lines = table_lines(rows)
    header = [f"# LPV-EM: identity vs learned Lyapunov function, C={args.n_components}, "
              f"attractor unknown", "",
              f"{len(shapes)} LASA shapes, subsample={args.subsample}, all 7 demos, "
              f"random_state={args.seed}; cells identity / learned (I / P); DTW P/I: ratio of "
              f"the mean DTW; wall time {time.perf_counter() - t_start:.0f} s.", ""]
    text = "\n".join(header + lines) + "\n"
    print()
    print(text)
    written = [out / "lyapunov_shapes.csv", out / "lyapunov_shapes.md"]
    write_csv(rows, written[0])
    written[1].write_text(text)
    if not args.no_figure:
        written.append(out / "lyapunov_shapes.png")
        figure(results, written[-1])
    for path in written:
        print(f"wrote {path}")
    return rows


if __name__ == "__main__":
    main()
