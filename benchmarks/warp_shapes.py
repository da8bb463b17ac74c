"""The learned warp (``warp="auto"``) against no warp, shape by shape, on LASA.

For each LASA shape (every 2nd sample, C=7, attractor unknown, learned
``P``, ``random_state=0``) this fits :class:`StableLPVRegressor` with
``warp=None`` and with ``warp="auto"`` and measures, per fit,

* **full protocol** (fit on all 7 demos): ``fit_s`` (wall time of ``fit``),
  ``velocity_rmse`` (mm/s), ``dtw`` (mean over the 7 demos of the DTW between
  the demo and an RK4 rollout from its start at its own time step, for its
  length; mm), ``attractor_error`` (mm), ``arrival_ratio`` (the largest over
  the demos of the first time within 1 mm of the attractor / the demo's
  duration, explicit Euler), ``far_converged`` (3 starts 150 mm outside the
  data end within 1 mm, LSODA) and ``certified`` (the latent LMI re-checked
  from the fitted arrays and, with the warp, every step's slack ``> 0``:
  ``common/checks.py``);
* **split protocol**: fit on demos 1-4, ``heldout_dtw`` on demos 5-7.

The table gives Euclideanizing Flows' full-protocol DTW on the twelve shapes
it was measured on (``EUCLIDEANIZING_FLOWS_DTW``, with its source) and the
ratio of ``"auto"``'s to it. With ``--peers CSV``
(``benchmarks/peers/dsopt_lasa.py``'s output) the table adds the peer's DTW
on the same protocol. It also times the warped
policy: ``velocity_at`` (median over 2,000 calls, us) and ``predict``
(states per second on 100,000 states).

Writes ``warp_shapes.csv``, ``warp_shapes.md`` and ``warp_shapes.png`` (the
8 shapes with the largest DTW without the warp: demos black, rollouts red,
streamlines grey, level sets of ``V(x) = (Phi(x) - z*)^T P (Phi(x) - z*)``
blue) to ``--out``.

Usage::

    python benchmarks/warp_shapes.py                       # 8 hard shapes, ~1 min
    python benchmarks/warp_shapes.py --all --peers docs/results/peers/dsopt_lasa.csv \\
        --out docs/results/warp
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

from common.checks import (  # noqa: E402
    add_auto_steps_option, certified, timed_fit, use_auto_steps,
)
from common.lasa_rollouts import (  # noqa: E402
    arrival_ratios, demo_arrays, far_start_metrics, mean_dtw,
)

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402
from lpv_estimators.metrics import attractor_error, velocity_rmse  # noqa: E402

DEFAULT_SHAPES = ["BendedLine", "DoubleBendedLine", "GShape", "JShape_2", "Leaf_1", "Snake",
                  "Angle", "CShape"]
WARPS = [None, "auto"]
N_COMPONENTS = 7
SUBSAMPLE = 2
SEED = 0
TRAIN_DEMOS, TEST_DEMOS = range(4), range(4, 7)
CSV_FIELDS = ["shape", "warp", "fit_s", "velocity_rmse", "dtw", "heldout_dtw",
              "attractor_error", "arrival_ratio", "far_converged", "certified", "warp_steps",
              "warp_slack", "stability_margin"]


def _label(warp):
    return "none" if warp is None else str(warp)


LYAPUNOV = "learned"

#: Euclideanizing Flows (Rana et al. 2020; the authors' code, 5,000 epochs, 260-1,043 s per
#: shape on this machine), full-protocol DTW (mm) on the same protocol: measured for issue 31
#: (the twelve shapes it lists), not rerun here (a run takes about 3 hours)
EUCLIDEANIZING_FLOWS_DTW = {
    "Angle": 644, "CShape": 779, "GShape": 614, "Snake": 497, "Sshape": 735,
    "BendedLine": 451, "DoubleBendedLine": 385, "JShape_2": 1195, "Leaf_1": 669,
    "WShape": 807, "Zshape": 889, "NShape": 734,
}


def _fit(X, y, ids, warp, seed):
    model = StableLPVRegressor(n_components=N_COMPONENTS, warp=warp, lyapunov=LYAPUNOV,
                               random_state=seed)
    return timed_fit(model, X, y, ids)


def measure(lasa, warp, seed=SEED):
    """One shape, one warp setting: (the full-protocol model, its row, its rollouts)."""
    model, fit_s = _fit(lasa.data, lasa.target, lasa.sequence_ids, warp, seed)
    demos = demo_arrays(lasa, range(7))
    dtw, paths = mean_dtw(model, demos)
    train = np.isin(lasa.sequence_ids, list(TRAIN_DEMOS))
    split, _ = _fit(lasa.data[train], lasa.target[train], lasa.sequence_ids[train], warp, seed)
    heldout, _ = mean_dtw(split, demo_arrays(lasa, TEST_DEMOS))
    slack = getattr(model, "warp_slack_", 1.0)
    row = dict(
        shape=lasa.name, warp=_label(warp), fit_s=fit_s,
        velocity_rmse=velocity_rmse(lasa.target, model.predict(lasa.data)), dtw=dtw,
        heldout_dtw=heldout, attractor_error=attractor_error(lasa.attractor, model.attractor_),
        arrival_ratio=float(np.max(arrival_ratios(model, demos))),
        far_converged=far_start_metrics(model, lasa.data, demos)["far_starts_converged"],
        certified=certified(model),
        warp_steps=0 if warp is None else model.warp_.n_steps, warp_slack=slack,
        stability_margin=float(model.stability_margin_),
    )
    return model, row, paths


def evaluation_speed(model, X):
    """``velocity_at`` median (us) over 2,000 calls and ``predict`` states per second."""
    calls = []
    for x in X[:2000]:
        t0 = time.perf_counter()
        model.velocity_at(x)
        calls.append(time.perf_counter() - t0)
    many = np.resize(X, (100_000, X.shape[1]))
    t0 = time.perf_counter()
    model.predict(many)
    return 1e6 * float(np.median(calls)), many.shape[0] / (time.perf_counter() - t0)


def read_peers(path):
    """``{(shape, protocol): dtw}`` of a peer CSV (columns shape, protocol, dtw); a failed
    peer fit (no dtw) is left out."""
    if path is None:
        return {}
    with open(path) as f:
        return {(r["shape"], r["protocol"]): float(r["dtw"]) for r in csv.DictReader(f)
                if r["dtw"]}


def read_uncertified(path):
    """``{(shape, protocol)}`` of a peer CSV's fits whose LMI does not hold (its
    ``certified`` column not True; no such column: none)."""
    if path is None:
        return set()
    with open(path) as f:
        return {(r["shape"], r["protocol"]) for r in csv.DictReader(f)
                if r.get("certified", "True") != "True"}


def table_lines(rows, peers):
    """Markdown table, one line per shape (no warp / warp in each cell), then medians."""
    by = {(r["shape"], r["warp"]): r for r in rows}
    shapes = list(dict.fromkeys(r["shape"] for r in rows))
    cols = [("dtw", "DTW mm", "{:.0f}"), ("heldout_dtw", "held-out DTW mm", "{:.0f}"),
            ("velocity_rmse", "vel. RMSE mm/s", "{:.2f}"),
            ("attractor_error", "attr. err. mm", "{:.2f}"),
            ("arrival_ratio", "arrival ratio", "{:.2f}"), ("fit_s", "fit s", "{:.2f}")]
    peer_head = " dsopt DTW (full / split) |" if peers else ""
    lines = ["| shape | " + " | ".join(f"{c} (none / auto)" for _, c, _ in cols)
             + " | far starts | certified | Euclideanizing Flows DTW (auto / EF) |" + peer_head,
             "|---" * (len(cols) + 4 + bool(peers)) + "|"]
    for s in shapes:
        a, b = by[(s, "none")], by[(s, "auto")]
        cells = [f"{f.format(a[k])} / {f.format(b[k])}" for k, _, f in cols]
        far = f"{'yes' if a['far_converged'] else 'NO'} / {'yes' if b['far_converged'] else 'NO'}"
        cert = f"{'yes' if a['certified'] else 'NO'} / {'yes' if b['certified'] else 'NO'}"
        peer = ""
        if peers:
            peer = (f" {peers.get((s, 'full'), np.nan):.0f} / "
                    f"{peers.get((s, 'split'), np.nan):.0f} |")
        ef = EUCLIDEANIZING_FLOWS_DTW.get(s)
        ef_cell = f" {ef} ({b['dtw'] / ef:.2f}x) |" if ef else " |"
        lines.append(f"| {s} | " + " | ".join(cells) + f" | {far} | {cert} |" + ef_cell + peer)
    med = [f"{f.format(np.median([by[(s, 'none')][k] for s in shapes]))} / "
           f"{f.format(np.median([by[(s, 'auto')][k] for s in shapes]))}" for k, _, f in cols]
    lines.append(f"| **median ({len(shapes)})** | " + " | ".join(med) + " | | | |"
                 + (" |" if peers else ""))
    return lines


def summary_lines(rows, peers, uncertified=frozenset()):
    by = {(r["shape"], r["warp"]): r for r in rows}
    shapes = list(dict.fromkeys(r["shape"] for r in rows))
    heldout_wins = sum(by[(s, "auto")]["heldout_dtw"] < by[(s, "none")]["heldout_dtw"]
                       for s in shapes)
    full_wins = sum(by[(s, "auto")]["dtw"] < by[(s, "none")]["dtw"] for s in shapes)
    out = [f"- warp lowers the DTW on {full_wins}/{len(shapes)} shapes (full protocol) and "
           f"the held-out DTW on {heldout_wins}/{len(shapes)} (split protocol).",
           f"- certified: {sum(by[(s, 'auto')]['certified'] for s in shapes)}/{len(shapes)}; "
           f"far starts converged: {sum(by[(s, 'auto')]['far_converged'] for s in shapes)}/"
           f"{len(shapes)}; arrival <= 2 demo durations: "
           f"{sum(by[(s, 'auto')]['arrival_ratio'] <= 2 for s in shapes)}/{len(shapes)}."]
    ef = [s for s in shapes if s in EUCLIDEANIZING_FLOWS_DTW]
    if ef:
        ratios = [by[(s, "auto")]["dtw"] / EUCLIDEANIZING_FLOWS_DTW[s] for s in ef]
        out.append(f"- against Euclideanizing Flows (full protocol, {len(ef)} shapes): median "
                   f"ratio {np.median(ratios):.2f}, within 1.1x on "
                   f"{sum(r <= 1.1 for r in ratios)}/{len(ef)}.")
    if peers:
        known = [s for s in shapes if (s, "full") in peers]
        worse = [s for s in known if by[(s, "auto")]["dtw"] > peers[(s, "full")]]
        unsure = [s for s in worse if (s, "full") in uncertified]
        out.append(f"- worse than dsopt (full protocol) on {len(worse)}/{len(known)} shapes"
                   + (f": {', '.join(worse)}" if worse else "")
                   + (f" (dsopt's fit not certified, its LMI does not hold: "
                      f"{', '.join(unsure)})" if unsure else "") + ".")
    return out


def _draw(ax, lasa, model, paths, title):
    lo, hi = lasa.data.min(0), lasa.data.max(0)
    pad = 0.15 * (hi - lo)
    gx = np.linspace(lo[0] - pad[0], hi[0] + pad[0], 60)
    gy = np.linspace(lo[1] - pad[1], hi[1] + pad[1], 60)
    G = np.array(np.meshgrid(gx, gy)).reshape(2, -1).T
    V = model.predict(G)
    ax.streamplot(gx, gy, V[:, 0].reshape(60, 60), V[:, 1].reshape(60, 60), color="0.75",
                  density=0.9, linewidth=0.5, arrowsize=0.5)
    if hasattr(model.policy_, "warp"):
        level = model.policy_.lyapunov_value(G).reshape(60, 60)
        starts = model.policy_.lyapunov_value(lasa.data[np.r_[0, np.flatnonzero(
            np.diff(lasa.sequence_ids)) + 1]])
        ax.contour(gx, gy, level, levels=np.sort(starts.max() * np.array([0.06, 0.25, 1.0])),
                   colors="tab:blue", linewidths=0.7, linestyles="--")
    for k in range(7):
        ax.plot(*lasa.data[lasa.sequence_ids == k].T, "k-", lw=0.8)
    for p in paths:
        ax.plot(*p.T, "r-", lw=0.8)
    ax.plot(*model.attractor_, "m*", ms=8)
    ax.set_title(title, fontsize=8)
    ax.set_xticks([]), ax.set_yticks([])
    ax.set_aspect("equal")


def figure(results, path, n_shapes=8):
    """No warp (upper row) and warp (lower row) of the shapes hardest without the warp."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hardest = sorted(results, key=lambda r: -r[1][None][1]["dtw"])[:n_shapes]
    fig, axes = plt.subplots(2, len(hardest), figsize=(2.4 * len(hardest), 5.2), squeeze=False)
    for j, (lasa, fits) in enumerate(hardest):
        for i, warp in enumerate(WARPS):
            model, row, paths = fits[warp]
            _draw(axes[i, j], lasa, model, paths,
                  f"{lasa.name}, warp={_label(warp)}\nDTW {row['dtw']:.0f} mm")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.epilog = "\n".join(__doc__.splitlines()[1:])
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--shapes", nargs="+", metavar="SHAPE", choices=lasa_shape_names(),
                       help="LASA shapes (default: %s)" % " ".join(DEFAULT_SHAPES))
    which.add_argument("--all", action="store_true", help="all 26 single shapes")
    parser.add_argument("--peers", metavar="CSV", help="a peer's results on the same protocol")
    parser.add_argument("--out", default="warp_shapes_results", metavar="DIR",
                        help="output folder (default: %(default)s/)")
    parser.add_argument("--seed", type=int, default=SEED,
                        help="random_state of every fit (default: %(default)s)")
    parser.add_argument("--lyapunov", choices=["learned", "identity", "likelihood"],
                        default=LYAPUNOV,
                        help="the Lyapunov form of both fits (default: %(default)s)")
    parser.add_argument("--no-figure", action="store_true", help="skip warp_shapes.png")
    add_auto_steps_option(parser)
    return parser


def main(argv=None):
    global LYAPUNOV
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    LYAPUNOV = args.lyapunov
    use_auto_steps(args.auto_steps)
    shapes = lasa_shape_names("single") if args.all else (args.shapes or DEFAULT_SHAPES)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    peers = read_peers(args.peers)
    t_start = time.perf_counter()
    rows, results, speeds = [], [], []
    for shape in shapes:
        lasa = load_lasa(shape, subsample=SUBSAMPLE)
        fits = {warp: measure(lasa, warp, args.seed) for warp in WARPS}
        rows += [fits[w][1] for w in WARPS]
        results.append((lasa, fits))
        speeds.append(evaluation_speed(fits["auto"][0], lasa.data))
        a, b = fits[None][1], fits["auto"][1]
        print(f"{shape:>16}: DTW {a['dtw']:6.0f} -> {b['dtw']:6.0f} mm, held-out "
              f"{a['heldout_dtw']:6.0f} -> {b['heldout_dtw']:6.0f}, fit {a['fit_s']:.2f} / "
              f"{b['fit_s']:.2f} s", flush=True)
    us, rate = np.median(speeds, axis=0)
    lines = table_lines(rows, peers)
    header = [f"# LPV-EM without and with the learned warp, C={N_COMPONENTS}, {LYAPUNOV} P, "
              "attractor unknown", "",
              f"{len(shapes)} LASA shapes, subsample={SUBSAMPLE}, random_state={args.seed}; "
              "cells: warp=None / warp='auto'; split protocol: fit on demos 1-4, DTW on 5-7; "
              f"wall time {time.perf_counter() - t_start:.0f} s.", ""]
    footer = ["", *summary_lines(rows, peers, read_uncertified(args.peers)),
              f"- warped policy: velocity_at median {us:.0f} us, predict {rate:,.0f} states/s "
              "(median over shapes)."]
    text = "\n".join(header + lines + footer) + "\n"
    print("\n" + text)
    with open(out / "warp_shapes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    (out / "warp_shapes.md").write_text(text)
    if not args.no_figure:
        figure(results, out / "warp_shapes.png")
    print(f"wrote {out}")
    return rows


if __name__ == "__main__":
    main()
