"""The least DTW any model certified by a quadratic V can reach on LASA, beside fits and peers.

For each of the 26 LASA shapes (every 2nd sample, the true attractor) this
computes the *floor*: the least mean DTW that the rollouts from the demos'
starts of **any** model with a Lyapunov function ``V(x) = (x - x*)^T P (x - x*)``
can have, over every ``P`` (``common/lyapunov_floor.py``, from
:func:`lpv_estimators.metrics.lyapunov_dtw_bound`). Such models are
LPV-EM with ``warp=None`` (either Lyapunov form), SEDS (``P = I``) and
LPV-DS (dsopt, ds-opt-py); a warped policy's ``V`` is quadratic in the warped
state only, so the floor does not bind it. Beside the floor, in the same run:

* ``floor_identity``: the bound at ``P = I`` (SEDS and the paper's form);
* LPV-EM, ``warp=None``, C=7, attractor unknown, ``random_state=0``, no
  ``sequence_ids`` (as ``warp_shapes.py``), ``"learned"`` and
  ``"likelihood"``: DTW, the bound under the fit's own ``P`` and attractor,
  the least per-demo margin ``DTW - bound`` (negative only by integration
  error: a check of the bound on real fits), and the floor at the fit's own
  attractor (the one that binds it: the floor moves with ``x*``);
* the held-out floor (demos 5-7, the split protocol's test demos);
* the peers' figures in ``docs/results/peers`` (``--peers DIR``; same
  protocol, true attractor given): a figure below the floor comes from a fit
  whose LMI does not hold.

Writes ``lyapunov_floor.csv`` and ``lyapunov_floor.md`` to ``--out``.

Usage::

    python benchmarks/lyapunov_floor.py --out docs/results/lyapunov_floor   # ~4 min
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

from common.checks import add_shapes_option, certified, path_dtw, timed_fit  # noqa: E402
from common.lasa_rollouts import demo_arrays, rollouts  # noqa: E402
from common.lyapunov_floor import dtw_floor, mean_bound  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import load_lasa  # noqa: E402
from lpv_estimators.metrics import lyapunov_dtw_bound  # noqa: E402

FORMS = ("learned", "likelihood")
PEERS = {"dsopt": "dsopt_lasa.csv", "dsopt_clarabel": "dsopt_lasa_clarabel.csv",
         "ds_opt_py": "ds_opt_py_lasa.csv"}
N_COMPONENTS, SEED = 7, 0


def peer_figures(folder):
    """``{(peer, shape, protocol): (dtw, certified)}`` from the peers' CSV files."""
    out = {}
    for peer, name in PEERS.items():
        path = Path(folder) / name
        if not path.exists():
            continue
        for row in csv.DictReader(open(path)):
            if row["dtw"]:
                out[peer, row["shape"], row["protocol"]] = (float(row["dtw"]),
                                                            row["certified"] == "True")
    return out


def fitted_rows(lasa, demos, points):
    """Per form: DTW, the bound under the fit's own ``P``, the least per-demo margin, and
    the floor at the fit's attractor over ``points`` (the demos' states)."""
    out = {}
    for form in FORMS:
        model, fit_s = timed_fit(StableLPVRegressor(N_COMPONENTS, lyapunov=form, warp=None,
                                                    random_state=SEED), lasa.data, lasa.target)
        dtws = [path_dtw(d[0], p) for d, p in zip(demos, rollouts(model, demos))]
        bounds = [lyapunov_dtw_bound(d[0], model.attractor_, model.lyapunov_matrix_)
                  for d in demos]
        out.update({f"{form}_dtw": float(np.mean(dtws)), f"{form}_bound": float(np.mean(bounds)),
                    f"{form}_margin": float(min(a - b for a, b in zip(dtws, bounds))),
                    f"{form}_certified": certified(model),
                    # the floor binds a fit at its own (learned) attractor
                    f"{form}_floor": dtw_floor(points, model.attractor_)[0]})
    return out


def shape_row(name, peers):
    lasa = load_lasa(name, subsample=2)
    demos = demo_arrays(lasa, range(7))
    points = [d[0] for d in demos]
    floor, P = dtw_floor(points, lasa.attractor)
    held_out, _ = dtw_floor(points[4:], lasa.attractor)
    row = dict(shape=name, floor=floor, floor_condition=float(np.linalg.cond(P)),
               floor_identity=mean_bound(points, lasa.attractor, np.eye(2)),
               heldout_floor=held_out, **fitted_rows(lasa, demos, points))
    for peer in PEERS:
        for protocol in ("full", "split"):
            dtw, ok = peers.get((peer, name, protocol), (np.nan, False))
            row[f"{peer}_{protocol}_dtw"], row[f"{peer}_{protocol}_certified"] = dtw, ok
    return row


def summary(rows):
    """Markdown: the per-shape table and the counts the results page quotes."""
    lines = ["| shape | floor (cond P) | bound at P = I | learned: DTW / own bound / own floor | "
             "likelihood: DTW / own bound / own floor | dsopt (SCS) | dsopt (Clarabel) | "
             "ds-opt-py | held-out floor | dsopt split |", "|---" * 10 + "|"]

    def peer(row, key):
        dtw = row[f"{key}_dtw"]
        return "" if np.isnan(dtw) else f"{dtw:.0f}" + ("" if row[f"{key}_certified"] else "*")

    for r in rows:
        lines.append(
            f"| {r['shape']} | {r['floor']:.0f} ({r['floor_condition']:.3g}) | "
            f"{r['floor_identity']:.0f} | {r['learned_dtw']:.0f} / {r['learned_bound']:.0f} / "
            f"{r['learned_floor']:.0f} | {r['likelihood_dtw']:.0f} / "
            f"{r['likelihood_bound']:.0f} / {r['likelihood_floor']:.0f} | "
            f"{peer(r, 'dsopt_full')} | {peer(r, 'dsopt_clarabel_full')} | "
            f"{peer(r, 'ds_opt_py_full')} | {r['heldout_floor']:.0f} | {peer(r, 'dsopt_split')} |")
    med = {k: statistics.median(r[k] for r in rows)
           for k in ("floor", "floor_identity", "learned_dtw", "likelihood_dtw", "heldout_floor")}
    lines += ["", "`*`: not certified (the peer's LMI does not hold at its solution).", "",
              f"- medians over {len(rows)} shapes: floor {med['floor']:.0f} mm, bound at P = I "
              f"{med['floor_identity']:.0f}, learned DTW {med['learned_dtw']:.0f}, likelihood "
              f"DTW {med['likelihood_dtw']:.0f}, held-out floor {med['heldout_floor']:.0f}."]
    for protocol, floor_key in (("full", "floor"), ("split", "heldout_floor")):
        for peer_key in PEERS:
            key = f"{peer_key}_{protocol}"
            below = [r for r in rows if r[f"{key}_dtw"] < r[floor_key]]
            bad = [r["shape"] for r in below if r[f"{key}_certified"]]
            lines.append(f"- {peer_key} ({protocol}) below the floor on {len(below)} shapes "
                         f"({', '.join(r['shape'] for r in below) or 'none'}); certified among "
                         f"them: {len(bad)}.")
    for form in FORMS:
        margin = min(r[f"{form}_margin"] for r in rows)
        lines.append(f"- {form}: least per-demo DTW - own bound {margin:.3g} mm; certified "
                     f"{sum(r[f'{form}_certified'] for r in rows)}/{len(rows)}; DTW within 1.5x "
                     f"of the floor on {sum(r[f'{form}_dtw'] <= 1.5 * r['floor'] for r in rows)}.")
    return lines


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_shapes_option(parser)
    parser.add_argument("--peers", default=str(Path(__file__).resolve().parents[1] / "docs"
                                               / "results" / "peers"),
                        metavar="DIR", help="folder of the peers' LASA CSV files")
    parser.add_argument("--out", default="lyapunov_floor_results", metavar="DIR",
                        help="folder for lyapunov_floor.csv and lyapunov_floor.md")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    peers = peer_figures(args.peers)
    rows = []
    for name in args.shapes:
        rows.append(shape_row(name, peers))
        r = rows[-1]
        print(f"{name:18s} floor {r['floor']:7.0f} (cond {r['floor_condition']:8.3g})  P=I "
              f"{r['floor_identity']:7.0f}  learned {r['learned_dtw']:7.0f}  likelihood "
              f"{r['likelihood_dtw']:7.0f}  dsopt {r['dsopt_full_dtw']:7.0f}", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "lyapunov_floor.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# The certified floor on LASA (quadratic V; floor at the true attractor, own "
             f"floor at the fit's; wall time {time.perf_counter() - t0:.0f} s)", ""]
    lines += summary(rows)
    (out / "lyapunov_floor.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
