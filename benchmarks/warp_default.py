"""What the default ``warp="auto"`` costs and buys against ``warp=None``, outside LASA.

The LASA comparison is ``warp_shapes.py``. This script fits
``StableLPVRegressor(n_components=7, random_state=seed)`` (``--seed``,
default 0) with ``warp="auto"`` (the default) and ``warp=None`` on the same
data in the same run:

* **synthetic** (``dimension_scaling.make_system``: the ``skew``,
  ``quadratic`` and ``varying`` families, 7 demonstrations x 500 samples,
  ``sequence_ids`` given), in ``--dims`` dimensions, as generated and with
  white noise of ``--noise`` times each coordinate's spread added to the
  positions: ``r2`` (velocity R^2 on the data), ``fit_s``, the warp's steps
  and, where the search was skipped, why (``warp_skipped_``);
* **KUKA** (``--kuka DIR``: the six ``3D_*.mat`` files of ds-opt's
  ``datasets``, see ``common/dsopt_data.py``): per task, ``home`` (rollouts
  from the demos' starts within 10 mm of the attractor after 3 demo
  durations), ``dtw`` (rollout against the demo over its length, mm) and
  ``fit_s``; ``split``: fit on the even demos, measured on the odd ones.

Every fit's certificate is checked. Writes ``warp_default.csv`` and
``warp_default.md`` to ``--out``. ``--peers DIR`` adds SunannnSun/dsopt's
KUKA rows of the same protocol (``peers/dsopt_kuka.py``'s ``dsopt_kuka*.csv``
in ``DIR``, one per cvxpy solver and data preparation, run beside this script)
to the table: their home, DTW and certificate, and our DTW over theirs per task.

Usage::

    python benchmarks/warp_default.py                       # synthetic, ~2 min
    python benchmarks/warp_default.py --kuka /work/peers/ds-opt-py/datasets \\
        --out docs/results/warp_default                     # + KUKA, ~5 min
    python benchmarks/warp_default.py --kuka DIR --skip-synthetic --seed 1 --out OUT
    python benchmarks/warp_default.py --kuka DIR --skip-synthetic --peers OUT --out OUT
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import statistics  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from common.checks import (  # noqa: E402
    add_auto_steps_option, certified, timed_fit, use_auto_steps,
)
from common.dsopt_data import kuka_protocols, kuka_tasks  # noqa: E402
from common.lasa_rollouts import stack_demos  # noqa: E402
from dimension_scaling import make_system  # noqa: E402
from lyapunov_step import homecoming  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402

WARPS = ("auto", None)
SYSTEMS = ("skew", "quadratic", "varying")


def fit(X, y, warp, ids, seed=0):
    model = StableLPVRegressor(n_components=7, warp=warp, random_state=seed)
    return timed_fit(model, X, y, ids)


def _warp_fields(model):
    return dict(warp_steps=model.warp_.n_steps if hasattr(model, "warp_") else 0,
                skipped=getattr(model, "warp_skipped_", None) or "")


def synthetic_rows(systems, dims, noises, seed=0):
    rows = []
    for system in systems:
        for n in dims:
            X, y, ids = make_system(n, system)
            rng = np.random.default_rng(1)
            for noise in noises:
                Xn = X + noise * X.std(axis=0) * rng.normal(size=X.shape)
                for warp in WARPS:
                    model, fit_s = fit(Xn, y, warp, ids, seed)
                    rows.append(dict(data="synthetic", task=f"{system} {n}-D", noise=noise,
                                     warp=str(warp), fit_s=fit_s, r2=model.score(Xn, y),
                                     certified=certified(model), **_warp_fields(model)))
                    print(_line(rows[-1]), flush=True)
    return rows


def kuka_rows(folder, seed=0):
    rows = []
    for name, demos in kuka_tasks(folder).items():
        for protocol, train, test in kuka_protocols(demos):
            X, y, ids = stack_demos(train)
            for warp in WARPS:
                model, fit_s = fit(X, y, warp, ids, seed)
                home, dtw = homecoming(model, test)
                rows.append(dict(data=f"KUKA {protocol}", task=name, warp=str(warp),
                                 fit_s=fit_s, home=home, n_demos=len(test), dtw=dtw,
                                 certified=certified(model), **_warp_fields(model)))
                print(_line(rows[-1]), flush=True)
    return rows


def _line(row):
    what = (f"home {row['home']}/{row['n_demos']} DTW {row['dtw']:8.0f}" if "home" in row
            else f"noise {row['noise']:.2f} R^2 {row['r2']:.4f}")
    return (f"{row['data']:10s} {row['task']:18s} warp={row['warp']:4s} {what} "
            f"fit {row['fit_s']:6.2f} s steps {row['warp_steps']:2d} "
            f"certified {row['certified']} {row['skipped'][:60]}")


def summary(rows, seed=0):
    lines = ["# The default warp (`warp=\"auto\"`) against `warp=None`", "",
             f"StableLPVRegressor(n_components=7, random_state={seed}); cells: auto / "
             "None.", ""]
    synthetic = [r for r in rows if r["data"] == "synthetic"]
    if synthetic:
        lines += ["| system | noise | R^2 | fit s | warp steps | search skipped because |",
                  "|---|---|---|---|---|---|"]
        for auto, plain in zip(synthetic[0::2], synthetic[1::2]):
            lines.append(f"| {auto['task']} | {auto['noise']:.2f} | {auto['r2']:.4f} / "
                         f"{plain['r2']:.4f} | {auto['fit_s']:.2f} / {plain['fit_s']:.2f} | "
                         f"{auto['warp_steps']} | {auto['skipped'].split(':')[-1].strip()} |")
        lines.append("")
    for protocol in ("full", "split"):
        kuka = [r for r in rows if r["data"] == f"KUKA {protocol}"]
        if not kuka:
            continue
        lines += [f"KUKA, {protocol}:", "", "| task | home | DTW mm | fit s | warp steps |",
                  "|---|---|---|---|---|"]
        for auto, plain in zip(kuka[0::2], kuka[1::2]):
            lines.append(f"| {auto['task']} | {auto['home']}/{auto['n_demos']} / "
                         f"{plain['home']}/{plain['n_demos']} | {auto['dtw']:.0f} / "
                         f"{plain['dtw']:.0f} | {auto['fit_s']:.2f} / {plain['fit_s']:.2f} | "
                         f"{auto['warp_steps']} |")
        by = {w: [r for r in kuka if r["warp"] == w] for w in ("auto", "None")}
        med = {w: (statistics.median(r["dtw"] for r in v),
                   statistics.median(r["fit_s"] for r in v),
                   sum(r["home"] for r in v), sum(r["n_demos"] for r in v))
               for w, v in by.items()}
        lines += ["", f"- median DTW {med['auto'][0]:.0f} / {med['None'][0]:.0f} mm "
                  f"({med['auto'][0] / med['None'][0]:.2f}x); home {med['auto'][2]}/"
                  f"{med['auto'][3]} / {med['None'][2]}/{med['None'][3]}; fit median "
                  f"{med['auto'][1]:.2f} / {med['None'][1]:.2f} s.", ""]
    lines.append(f"- certified: {sum(bool(r['certified']) for r in rows)}/{len(rows)} fits.")
    return "\n".join(lines) + "\n"


def read_peers(folder):
    """``{label: {(task, protocol): row}}`` of ``peers/dsopt_kuka.py``'s files in ``folder``.

    ``dsopt_kuka[_<solver>][_raw].csv``; the label names the cvxpy solver (``default``:
    cvxpy's own choice) and, with ``_raw``, the demos fitted as recorded.
    """
    peers = {}
    folder = Path(folder)
    for path in sorted([*folder.glob("dsopt_kuka.csv"), *folder.glob("dsopt_kuka_*.csv")]):
        parts = path.stem.split("_")[2:]
        raw = parts[-1:] == ["raw"]
        solver = "_".join(parts[:-1] if raw else parts) or "default"
        label = f"cvxpy solver {solver}, " + ("demos as recorded (mm)" if raw else
                                               "demos as its pipeline prepares them")
        with open(path, newline="") as f:
            peers[label] = {(r["task"], r["protocol"]): r for r in csv.DictReader(f)}
    return peers


def peer_summary(rows, peers):
    """Markdown: our KUKA rows (the default, ``warp="auto"``) next to dsopt's, per peer file.

    A peer fit that is not certified is marked ``*``; the medians are over the tasks
    where both fits exist, and a failed peer fit is named.
    """
    lines = ["## Next to SunannnSun/dsopt (given the attractor; K = 7)", ""]
    for label, peer in peers.items():
        lines += [f"dsopt, {label}.", "",
                  "| protocol | task | home (ours / dsopt) | DTW mm (ours / dsopt) | ratio | "
                  "dsopt fit s | dsopt LMI max eig |", "|---|---|---|---|---|---|---|"]
        for protocol in ("full", "split"):
            ours = [r for r in rows if r["data"] == f"KUKA {protocol}" and r["warp"] == "auto"]
            pairs = [(r, peer[(r["task"], protocol)]) for r in ours
                     if peer.get((r["task"], protocol), {}).get("dtw")]
            for r, p in pairs:
                mark = "" if p.get("certified") == "True" else " *"
                lines.append(f"| {protocol} | {r['task']} | {r['home']}/{r['n_demos']} / "
                             f"{p['home']}/{p['n_demos']} | {r['dtw']:.0f} / "
                             f"{float(p['dtw']):.0f}{mark} | {r['dtw'] / float(p['dtw']):.2f} | "
                             f"{float(p['fit_s']):.1f} | {float(p['max_lmi_eig']):+.1e} |")
            if pairs:
                ratios = [r["dtw"] / float(p["dtw"]) for r, p in pairs]
                ours_med = statistics.median(r["dtw"] for r, _ in pairs)
                peer_med = statistics.median(float(p["dtw"]) for _, p in pairs)
                n = sum(r["n_demos"] for r, _ in pairs)
                lines.append(f"| {protocol} | **median ({len(pairs)})** | "
                             f"{sum(r['home'] for r, _ in pairs)}/{n} / "
                             f"{sum(int(p['home']) for _, p in pairs)}/{n} | {ours_med:.0f} / "
                             f"{peer_med:.0f} ({ours_med / peer_med:.2f}x) | "
                             f"{statistics.median(ratios):.2f} | | |")
        failed = [f"{t} {pr}" for (t, pr), p in peer.items() if not p.get("dtw")]
        certified = sum(p.get("certified") == "True" for p in peer.values())
        lines += ["", f"- dsopt ({label}) certified: {certified}/{len(peer)} fits"
                  + (f"; failed: {', '.join(failed)}." if failed else "."), ""]
    return "\n".join(lines) + "\n"


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=SYSTEMS,
                        help="synthetic families (default: all three)")
    parser.add_argument("--dims", type=int, nargs="+", default=[2, 3, 7],
                        help="state dimensions of the synthetic families (default: 2 3 7)")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.01],
                        help="position noise, a fraction of each coordinate's spread "
                             "(default: 0 0.01)")
    parser.add_argument("--kuka", metavar="DIR", help="folder of ds-opt's 3D_*.mat files")
    parser.add_argument("--skip-synthetic", action="store_true",
                        help="only the KUKA demonstrations")
    add_auto_steps_option(parser)
    parser.add_argument("--seed", type=int, default=0, help="the fits' random_state")
    parser.add_argument("--peers", metavar="DIR",
                        help="folder of peers/dsopt_kuka.py's CSV files, tabled next to ours")
    parser.add_argument("--out", default="warp_default_results",
                        help="output folder (default: warp_default_results/)")
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.peers and not args.kuka:
        parser.error("--peers tables dsopt's KUKA rows next to ours: give --kuka too")
    use_auto_steps(args.auto_steps)
    rows = [] if args.skip_synthetic else synthetic_rows(args.systems, args.dims, args.noise,
                                                         args.seed)
    if args.kuka:
        rows += kuka_rows(args.kuka, args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    keys = sorted({k for r in rows for k in r})
    with open(out / "warp_default.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    text = summary(rows, args.seed)
    if args.peers:
        text += "\n" + peer_summary(rows, read_peers(args.peers))
    (out / "warp_default.md").write_text(text)
    print(text)
    print(f"wrote {out}")
    return rows


if __name__ == "__main__":
    main()
