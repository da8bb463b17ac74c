"""Per-shape demo: LPV-EM with the attractor unknown, fitted on LASA shapes one by one.

For each shape (all 7 demonstrations) it fits ``StableLPVRegressor`` with the
attractor unknown (and, for comparison, known) and prints one line: the
learned attractor, its error, the velocity errors, the stability certificate
and whether rollouts arrive. The main job, the reproduction of the paper's
LASA evaluation (SEDS and LPV-EM, both forms, a grid of C, statistics and
figures), is ``benchmarks/lasa_benchmark.py``.

    python benchmarks/lasa_demo.py                 # 4 shapes, ~10 s
    python benchmarks/lasa_demo.py --all           # all 26 single shapes
    python benchmarks/lasa_demo.py --shapes Angle CShape --subsample 2
"""

import argparse
import time

import numpy as np

from lpv_estimators import StableLPVRegressor
from lpv_estimators.datasets import lasa_shape_names, load_lasa

QUICK_SHAPES = ["Angle", "CShape", "GShape", "Sshape"]
ESTIMATORS = ["inverse-hetero", "inverse", "inverse-weighted", "likelihood"]
INITS = ["sink", "mean"]
FAR_OFFSETS = np.array([[150.0, 0.0], [0.0, -150.0], [-100.0, 100.0]])  # mm from the attractor
DT, N_STEPS = 0.02, 5000  # rollouts: RK4, 100 s

LEGEND = f"""\
columns:
  learned attractor  xi*_hat, the attractor LPV-EM learned (mm; the LASA goal is (0, 0))
  attr. err          ||xi*_hat - xi*|| (mm)
  vel. err           mean over samples of ||xi_dot - xi_dot_hat|| (mm/s), attractor unknown
  known              the same with the attractor given to the estimator (mm/s)
  margin             stability_margin_ (dimensionless; certified if >= eps)
  cert               certified: every A_c^T P + P A_c >= eps P
  rollout miss       largest distance (mm) from xi*_hat of the end points of 10 rollouts
                     (RK4, dt={DT} s, {DT * N_STEPS:g} s): the 7 demo starts and 3 starts
                     150 mm from xi*_hat; ~1e-15 means they arrived to machine precision
  fit                wall time of fit, attractor unknown (s)"""


def fit_shape(name, *, subsample, n_components, attractor_estimator, attractor_init,
              random_state=0):
    lasa = load_lasa(name, subsample=subsample)
    t0 = time.perf_counter()
    model = StableLPVRegressor(
        n_components=n_components, attractor_estimator=attractor_estimator,
        attractor_init=attractor_init, warp=None, random_state=random_state,
    ).fit(lasa.data, lasa.target)
    fit_time = time.perf_counter() - t0
    known = StableLPVRegressor(
        n_components=n_components, attractor=lasa.attractor, warp=None,
        random_state=random_state,
    ).fit(lasa.data, lasa.target)
    starts = lasa.data[np.searchsorted(lasa.sequence_ids, np.unique(lasa.sequence_ids))]
    far = model.attractor_ + FAR_OFFSETS
    paths = model.simulate(np.vstack([starts, far]), dt=DT, n_steps=N_STEPS, method="rk4")
    return dict(
        shape=name,
        attractor=model.attractor_,
        attractor_error=float(np.linalg.norm(model.attractor_ - lasa.attractor)),
        velocity_error=float(np.linalg.norm(model.predict(lasa.data) - lasa.target, axis=1).mean()),
        velocity_error_known=float(
            np.linalg.norm(known.predict(lasa.data) - lasa.target, axis=1).mean()),
        margin=model.stability_margin_,
        certified=bool(model.stability_margin_ >= model.eps),
        rollout_miss=float(np.linalg.norm(paths[:, -1] - model.attractor_, axis=1).max()),
        fit_time=fit_time,
        n_iter=model.n_iter_,
    )


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=LEGEND,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shapes", nargs="*", default=None, metavar="SHAPE",
                        choices=lasa_shape_names("all"),
                        help="LASA shapes to fit (default: %s)" % " ".join(QUICK_SHAPES))
    parser.add_argument("--all", action="store_true", help="all 26 single shapes")
    parser.add_argument("--subsample", type=int, default=2,
                        help="keep every k-th sample of each demonstration (default: 2)")
    parser.add_argument("--n-components", type=int, default=7, metavar="C",
                        help="number of components C (default: 7)")
    parser.add_argument("--attractor-estimator", default="inverse-hetero", choices=ESTIMATORS,
                        help="StableLPVRegressor(attractor_estimator=...): how the M-step "
                             "estimates the attractor (default: inverse-hetero)")
    parser.add_argument("--attractor-init", default="sink", choices=INITS,
                        help="StableLPVRegressor(attractor_init=...): the initial attractor, "
                             "where the demos end (sink) or the mean state (mean; the paper) "
                             "(default: sink)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    shapes = lasa_shape_names() if args.all else (args.shapes or QUICK_SHAPES)
    print(f"LPV-EM (StableLPVRegressor), attractor unknown, C={args.n_components}, every "
          f"{args.subsample} sample(s), attractor estimator {args.attractor_estimator!r}, "
          f"init {args.attractor_init!r}")
    print(LEGEND)
    print()
    print(f"{'shape':18s} {'learned attractor':>20s} {'attr. err':>9s} {'vel. err':>8s} "
          f"{'known':>8s} {'margin':>8s} {'cert':>5s} {'rollout miss':>12s} {'fit':>6s}")
    print(f"{'':18s} {'(mm)':>20s} {'(mm)':>9s} {'(mm/s)':>8s} {'(mm/s)':>8s} {'':>8s} "
          f"{'':>5s} {'(mm)':>12s} {'(s)':>6s}")
    rows = []
    for name in shapes:
        r = fit_shape(name, subsample=args.subsample, n_components=args.n_components,
                      attractor_estimator=args.attractor_estimator,
                      attractor_init=args.attractor_init)
        rows.append(r)
        print(f"{name:18s} {np.array2string(r['attractor'], precision=3):>20s} "
              f"{r['attractor_error']:9.3f} {r['velocity_error']:8.2f} "
              f"{r['velocity_error_known']:8.2f} {r['margin']:8.2g} "
              f"{'yes' if r['certified'] else 'NO':>5s} {r['rollout_miss']:12.1e} "
              f"{r['fit_time']:6.2f}", flush=True)
    errs = np.array([r["attractor_error"] for r in rows])
    print(f"attractor error over {len(rows)} shapes: median {np.median(errs):.3f} mm, max "
          f"{errs.max():.3f} mm; all certified: {all(r['certified'] for r in rows)}")
    return rows


if __name__ == "__main__":
    main()
