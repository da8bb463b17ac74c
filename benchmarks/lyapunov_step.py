"""The likelihood P-step (``lyapunov="likelihood"``) against the descent P (``"learned"``).

Both forms start from the same Lyapunov matrix, the ``P >= I`` nearest ``I``
under which the demonstrations descend ``V``; ``"likelihood"`` then moves it,
one line-searched step per EM iteration, to where the constrained local
systems fit the data better (``lpv_estimators.lpv.lyapunov_step``). This
script measures what that buys on real demonstrations, per form, in the
same run:

* **LASA** (26 shapes, every 2nd sample, C=7, attractor unknown,
  ``random_state=0``, no ``sequence_ids``, as ``warp_shapes.py``):
  ``dtw`` (mean over the 7 demos of the DTW between the demo and an RK4
  rollout from its start, mm), ``velocity_rmse`` (mm/s), ``fit_s``, and the
  split protocol's ``heldout_dtw`` (fit on demos 1-4, DTW on 5-7);
* **KUKA** (``--kuka DIR``: the six ``3D_*.mat`` files of ds-opt's
  ``datasets``, see ``common/dsopt_data.py``; C=7, ``sequence_ids`` given):
  per task, ``home`` (rollouts from the demos' starts within 10 mm of the
  attractor after 3 demo durations), ``dtw`` (rollout against the demo over
  its length) and ``fit_s``; ``split``: fit on the even demos, measured on
  the odd ones.

Every fit's certificate is checked (the LMI margin under its own ``P``).
Writes ``lyapunov_step.csv`` and ``lyapunov_step.md`` to ``--out``.

Usage::

    python benchmarks/lyapunov_step.py                       # LASA, ~2 min
    python benchmarks/lyapunov_step.py --kuka /work/peers/ds-opt-py/datasets \\
        --out docs/results/lyapunov_step                     # + KUKA, ~4 min
    python benchmarks/lyapunov_step.py --warp auto --shapes Angle --kuka DIR
                                    # both forms under the default warp, ~8 min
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

from common.dsopt_data import kuka_protocols, kuka_tasks  # noqa: E402
from common.checks import add_shapes_option, certified, path_dtw, timed_fit  # noqa: E402
from common.lasa_rollouts import demo_arrays, mean_dtw, rollouts, stack_demos  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import load_lasa  # noqa: E402
from lpv_estimators.metrics import velocity_rmse  # noqa: E402

FORMS = ("learned", "likelihood")
N_COMPONENTS = 7
SEED = 0
#: the warp of every fit (``--warp``; None: the paper's model, as the results were measured)
WARP = None
HOME_TOL = 10.0  # mm
HOME_DURATIONS = 3


def fit(X, y, form, sequence_ids=None):
    model = StableLPVRegressor(n_components=N_COMPONENTS, lyapunov=form, warp=WARP,
                               random_state=SEED)
    return timed_fit(model, X, y, sequence_ids)


def lasa_rows(shapes):
    rows = []
    for name in shapes:
        lasa = load_lasa(name, subsample=2)
        train = lasa.sequence_ids < 4
        for form in FORMS:
            model, fit_s = fit(lasa.data, lasa.target, form)
            split, _ = fit(lasa.data[train], lasa.target[train], form)
            rows.append(dict(
                data="LASA", task=name, form=form, fit_s=fit_s,
                velocity_rmse=velocity_rmse(lasa.target, model.predict(lasa.data)),
                dtw=mean_dtw(model, demo_arrays(lasa, range(7)))[0],
                heldout_dtw=mean_dtw(split, demo_arrays(lasa, range(4, 7)))[0],
                cond_p=float(np.linalg.cond(model.lyapunov_matrix_)),
                certified=certified(model) and certified(split)))
            print(_line(rows[-1]), flush=True)
    return rows


def homecoming(model, demos):
    """``(n home, mean DTW)`` of RK4 rollouts from the demos' starts."""
    long = [(np.repeat(x[:1], HOME_DURATIONS * len(x), axis=0), None,
             t[1] * np.arange(HOME_DURATIONS * len(x))) for x, _, t in demos]
    paths = rollouts(model, long)
    home = sum(bool(np.linalg.norm(p[-1] - model.attractor_) < HOME_TOL) for p in paths)
    dtw = np.mean([path_dtw(x, p[:len(x)]) for (x, _, _), p in zip(demos, paths)])
    return home, float(dtw)


def kuka_rows(folder):
    rows = []
    for name, demos in kuka_tasks(folder).items():
        for form in FORMS:
            for protocol, train, test in kuka_protocols(demos):
                X, y, ids = stack_demos(train)
                model, fit_s = fit(X, y, form, ids)
                home, dtw = homecoming(model, test)
                rows.append(dict(data=f"KUKA {protocol}", task=name, form=form, fit_s=fit_s,
                                 home=home, n_demos=len(test), dtw=dtw,
                                 cond_p=float(np.linalg.cond(model.lyapunov_matrix_)),
                                 certified=certified(model)))
                print(_line(rows[-1]), flush=True)
    return rows


def _line(row):
    extra = (f"home {row['home']}/{row['n_demos']}" if "home" in row
             else f"held-out {row['heldout_dtw']:7.0f}  vel {row['velocity_rmse']:5.2f}")
    return (f"{row['data']:10s} {row['task']:18s} {row['form']:10s} DTW {row['dtw']:7.0f}  "
            f"{extra}  fit {row['fit_s']:5.2f} s  cond(P) {row['cond_p']:6.1f}  "
            f"certified {row['certified']}")


def summary(rows):
    """Markdown: per data set and form, the medians (and totals) over tasks."""
    lines = ["| data | form | DTW median (mm) | held-out DTW median | homes | vel. RMSE median "
             "| fit s median | certified |", "|---|---|---|---|---|---|---|---|"]
    for data in dict.fromkeys(r["data"] for r in rows):
        base = {r["task"]: r for r in rows if r["data"] == data and r["form"] == FORMS[0]}
        for form in FORMS:
            sel = [r for r in rows if r["data"] == data and r["form"] == form]

            def med(key, fmt, sel=sel):
                return fmt.format(statistics.median(r[key] for r in sel)) if key in sel[0] else ""

            homes = (f"{sum(r['home'] for r in sel)}/{sum(r['n_demos'] for r in sel)}"
                     if "home" in sel[0] else "")
            worse = sum(r["dtw"] > 1.02 * base[r["task"]]["dtw"] for r in sel)
            lines.append(f"| {data} | {form} | {med('dtw', '{:.0f}')} ({worse} tasks > 2% worse "
                         f"than {FORMS[0]}) | {med('heldout_dtw', '{:.0f}')} | {homes} | "
                         f"{med('velocity_rmse', '{:.2f}')} | {med('fit_s', '{:.2f}')} | "
                         f"{sum(r['certified'] for r in sel)}/{len(sel)} |")
    return lines


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_shapes_option(parser)
    parser.add_argument("--kuka", metavar="DIR",
                        help="ds-opt's datasets folder (3D_*.mat): adds the KUKA tasks")
    parser.add_argument("--warp", choices=["none", "auto"], default="none",
                        help="the warp of every fit (default: none, the paper's model)")
    parser.add_argument("--out", default="lyapunov_step_results", metavar="DIR",
                        help="folder for lyapunov_step.csv and lyapunov_step.md")
    return parser


def main(argv=None):
    global WARP
    args = build_parser().parse_args(argv)
    WARP = None if args.warp == "none" else args.warp
    t0 = time.perf_counter()
    rows = lasa_rows(args.shapes) + (kuka_rows(args.kuka) if args.kuka else [])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "lyapunov_step.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# lyapunov='learned' vs 'likelihood' (C={N_COMPONENTS}, random_state={SEED}, "
             f"warp={WARP!r}; wall time {time.perf_counter() - t0:.0f} s)", ""] + summary(rows)
    (out / "lyapunov_step.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    for name in ("lyapunov_step.csv", "lyapunov_step.md"):
        print(f"wrote {out / name}")
    return rows


if __name__ == "__main__":
    main()
