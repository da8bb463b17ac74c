"""What the systems' prior (dynamics_prior) buys and costs, against none, in one run.

Every fit is made twice, ``dynamics_prior=0`` (the paper's maximum-likelihood
M-step) and the default ``"auto"`` (``DYNAMICS_PRIOR`` on these 3-D states),
same seed, same data; every fit's certificate is checked:

* **plane** (always): the 26 LASA shapes (every 4th sample) laid on a tilted
  plane in 3-D (a fixed rotation), fitted with ``warp=None`` on one
  demonstration and on all seven. Nothing in the data says how motion off the
  plane decays. ``r2`` (velocity R^2 on the training data), ``home`` (of 8
  starts taken along the first demonstration and moved 50 mm off the plane,
  within 1 mm of the attractor after 3 demo durations), ``worst_mm``;
* **KUKA** (``--kuka DIR``: the six ``3D_*.mat`` files of ds-opt's
  ``datasets``, see ``common/dsopt_data.py``), package defaults and
  ``warp=None``: ``home`` (rollouts from the demos' starts within 10 mm after 3
  demo durations) and ``dtw`` (mm), on all demos and fitted on the even demos,
  measured on the odd ones (``split``);
* **pose** (``--kinesthetic FILE``: se3_lpvds's ``dataset/demo/all.mat``, one
  demonstration): ``PoseLPVRegressor`` as ``pose_tasks.py`` measures it
  (position DTW, orientation error, arrival from the demo's start and from 5
  random starts 150 mm and 170 degrees away);
* **LASA 2-D** (``--lasa-2d LAMBDA ...``): the 26 shapes at every 2nd sample, with the
  default warp and ``warp=None``, ``dynamics_prior`` 0 and each ``LAMBDA`` given (``"auto"``
  is none in 2-D): ``dtw`` (mean over the demos' rollouts) fitted on all seven, and
  ``heldout_dtw`` fitted on demos 1-4, measured on 5-7 (about 30 min per value).

Writes ``dynamics_prior.csv`` and ``dynamics_prior.md`` to ``--out``.

Usage::

    python benchmarks/dynamics_prior.py                              # plane, ~2 min
    python benchmarks/dynamics_prior.py --kuka /work/peers/ds-opt-py/datasets \\
        --kinesthetic SE3/dataset/demo/all.mat --out docs/results/dynamics_prior  # ~14 min
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from common.checks import add_shapes_option, certified, timed_fit  # noqa: E402
from common.dsopt_data import kuka_protocols, kuka_tasks  # noqa: E402
from common.lasa_rollouts import demo_arrays, mean_dtw, stack_demos  # noqa: E402
from lyapunov_step import homecoming  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import lasa_shape_names, load_lasa  # noqa: E402

DEFAULT = StableLPVRegressor().get_params()["dynamics_prior"]
PRIORS = (0.0, DEFAULT)  # every data set here is 3-D: "auto" is DYNAMICS_PRIOR
PLANE = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix()  # the tilted plane's frame
OFF_PLANE_MM, N_OFF, PLANE_HOME_MM, PLANE_DURATIONS = 50.0, 8, 1.0, 3


def plane_rows(shapes):
    """LASA shapes on a tilted plane: one demonstration and all seven, starts off the plane."""
    rows = []
    for name in shapes:
        lasa = load_lasa(name, subsample=4)
        X = np.c_[lasa.data, np.zeros(len(lasa.data))] @ PLANE.T
        y = np.c_[lasa.target, np.zeros(len(lasa.data))] @ PLANE.T
        ids, first = lasa.sequence_ids, lasa.sequence_ids == lasa.sequence_ids[0]
        duration = lasa.time[first][-1] - lasa.time[first][0]
        side = np.resize([1.0, -1.0], N_OFF)[:, None]
        starts = X[first][:: max(1, first.sum() // N_OFF)][:N_OFF] \
            + OFF_PLANE_MM * side * PLANE[:, 2]
        for demos, rows_of in (("one", first), ("all", np.ones(len(ids), bool))):
            for prior in PRIORS:
                model, fit_s = timed_fit(
                    StableLPVRegressor(warp=None, dynamics_prior=prior, random_state=0),
                    X[rows_of], y[rows_of], ids[rows_of])
                paths = model.simulate(starts, dt=duration / 250,
                                       n_steps=250 * PLANE_DURATIONS, method="rk4")
                mm = np.linalg.norm(paths[:, -1] - model.attractor_, axis=1)
                rows.append(dict(data=f"plane {demos}", task=name, warp="None", prior=prior,
                                 fit_s=fit_s, r2=model.score(X[rows_of], y[rows_of]),
                                 home=int(np.sum(mm < PLANE_HOME_MM)), n_home=N_OFF,
                                 worst_mm=float(mm.max()), certified=certified(model)))
                print(_line(rows[-1]), flush=True)
    return rows


def kuka_rows(folder):
    rows = []
    for name, demos in kuka_tasks(folder).items():
        for warp in ("auto", None):
            for protocol, train, test in kuka_protocols(demos):
                X, y, ids = stack_demos(train)
                for prior in PRIORS:
                    model, fit_s = timed_fit(StableLPVRegressor(
                        warp=warp, dynamics_prior=prior, random_state=0), X, y, ids)
                    home, dtw = homecoming(model, test)
                    rows.append(dict(data=f"KUKA {protocol}", task=name, warp=str(warp),
                                     prior=prior, fit_s=fit_s, r2=model.score(X, y),
                                     home=home, n_home=len(test), dtw=dtw,
                                     certified=certified(model)))
                    print(_line(rows[-1]), flush=True)
    return rows


def lasa_2d_rows(priors, shapes=None):
    """2-D LASA with the prior forced on (measured, not kept: ``"auto"`` is none in 2-D)."""
    rows = []
    for name in shapes or lasa_shape_names():
        lasa = load_lasa(name, subsample=2)
        ids = np.unique(lasa.sequence_ids)
        for warp in ("auto", None):
            for prior in (0.0, *priors):
                row = dict(data="LASA 2-D", task=name, warp=str(warp), prior=prior)
                for key, train, test in (("", ids, ids), ("heldout_", ids[:4], ids[4:])):
                    X, y, s = stack_demos(demo_arrays(lasa, train))
                    model, fit_s = timed_fit(StableLPVRegressor(
                        warp=warp, dynamics_prior=prior, random_state=0), X, y, s)
                    row[key + "dtw"] = mean_dtw(model, demo_arrays(lasa, test))[0]
                    row[key + "fit_s"] = fit_s
                    row["certified"] = row.get("certified", True) and certified(model)
                rows.append(row)
                print(_line(rows[-1]), flush=True)
    return rows


def pose_rows(path):
    from pose_tasks import N_RANDOM, kinesthetic_task, run_ours

    rows = []
    for name, demos, times, mm_per_unit in kinesthetic_task(path):
        for prior in PRIORS:
            row, _, _ = run_ours(name, demos, times, mm_per_unit, 1, 0,
                                 dict(dynamics_prior=prior))
            rows.append(dict(data="pose", task=name, warp="None", prior=prior,
                             fit_s=row["fit_s"], dtw=row["dtw_mm"], angle_deg=row["angle_deg"],
                             home=int(row["home_random"].split("/")[0]), n_home=N_RANDOM,
                             worst_mm=row["worst_mm"],
                             certified=row["certified"]))
            print(_line(rows[-1]), flush=True)
    return rows


COLUMNS = ("data", "task", "warp", "prior", "fit_s", "r2", "home", "n_home", "dtw", "angle_deg",
           "worst_mm", "heldout_dtw", "heldout_fit_s", "certified")


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4f}" if abs(v) < 1 else f"{v:.1f}"
    return str(v)


def _line(row):
    return "  ".join(f"{k}={_fmt(row[k])}" for k in COLUMNS if k in row)


def summary(rows):
    """Per data set and warp, each prior weight: homes, medians, fits."""
    lines = []
    groups = sorted({(r["data"], r["warp"]) for r in rows})
    for data, warp in groups:
        group = [r for r in rows if (r["data"], r["warp"]) == (data, warp)]
        priors = list(dict.fromkeys(r["prior"] for r in group))
        parts = []
        for p in priors:
            rs = [r for r in group if r["prior"] == p]
            text = f"prior {p}"
            if all("home" in r for r in rs):
                text += f": home {sum(r['home'] for r in rs)}/{sum(r['n_home'] for r in rs)}"
            for key in ("r2", "dtw", "heldout_dtw", "angle_deg", "fit_s"):
                if all(key in r for r in rs):
                    text += f", {key} median {_fmt(float(np.median([r[key] for r in rs])))}"
            text += f", certified {sum(bool(r['certified']) for r in rs)}/{len(rs)}"
            parts.append(text)
        lines.append(f"- {data}, warp={warp}: " + "; ".join(parts))
    return lines


def write(rows, out):
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "dynamics_prior.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    table = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    table += ["| " + " | ".join(_fmt(r.get(k, "")) for k in COLUMNS) + " |" for r in rows]
    (out / "dynamics_prior.md").write_text("\n".join(table + [""] + summary(rows)) + "\n")


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_shapes_option(parser)
    parser.add_argument("--kuka", type=Path, help="ds-opt's datasets folder (3D_*.mat)")
    parser.add_argument("--kinesthetic", type=Path, help="se3_lpvds's dataset/demo/all.mat")
    parser.add_argument("--lasa-2d", type=float, nargs="+", metavar="LAMBDA",
                        help="also 2-D LASA with these prior weights forced on (slow)")
    parser.add_argument("--out", type=Path, default=Path("dynamics_prior_results"),
                        help="folder for dynamics_prior.csv and .md")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    rows = plane_rows(args.shapes)
    if args.kuka:
        rows += kuka_rows(args.kuka)
    if args.kinesthetic:
        rows += pose_rows(args.kinesthetic)
    if args.lasa_2d:
        rows += lasa_2d_rows(args.lasa_2d)
    write(rows, args.out)
    print("\n".join(summary(rows)))
    print(f"wrote {args.out}/dynamics_prior.csv and .md")


if __name__ == "__main__":
    main()
