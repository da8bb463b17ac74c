"""The main job until the full LASA benchmark lands: fit LASA shapes with the
attractor unknown and print what was learned.

    python benchmarks/lasa_demo.py                 # quick: 4 shapes
    python benchmarks/lasa_demo.py --all           # all 26 single shapes
    python benchmarks/lasa_demo.py --shapes Angle CShape --subsample 2
"""

import argparse
import time

import numpy as np

from lpv_estimators import StableLPVRegressor
from lpv_estimators.datasets import lasa_shape_names, load_lasa

QUICK_SHAPES = ["Angle", "CShape", "GShape", "Sshape"]


def fit_shape(name, *, subsample, n_components, attractor_estimator, attractor_init,
              random_state=0):
    lasa = load_lasa(name, subsample=subsample)
    t0 = time.perf_counter()
    model = StableLPVRegressor(
        n_components=n_components, attractor_estimator=attractor_estimator,
        attractor_init=attractor_init, random_state=random_state,
    ).fit(lasa.data, lasa.target)
    fit_time = time.perf_counter() - t0
    known = StableLPVRegressor(
        n_components=n_components, attractor=lasa.attractor, random_state=random_state,
    ).fit(lasa.data, lasa.target)
    starts = lasa.data[np.searchsorted(lasa.sequence_ids, np.unique(lasa.sequence_ids))]
    far = model.attractor_ + np.array([[150.0, 0.0], [0.0, -150.0], [-100.0, 100.0]])
    paths = model.simulate(np.vstack([starts, far]), dt=0.02, n_steps=5000, method="rk4")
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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="*", default=None)
    parser.add_argument("--all", action="store_true", help="all 26 single shapes")
    parser.add_argument("--subsample", type=int, default=2)
    parser.add_argument("--n-components", type=int, default=7)
    parser.add_argument("--attractor-estimator", default="inverse-hetero")
    parser.add_argument("--attractor-init", default="sink")
    args = parser.parse_args(argv)
    shapes = lasa_shape_names() if args.all else (args.shapes or QUICK_SHAPES)
    print(f"LPV-EM, attractor unknown, C={args.n_components}, every "
          f"{args.subsample} sample(s), estimator {args.attractor_estimator!r}, "
          f"init {args.attractor_init!r}")
    print(f"{'shape':18s} {'attractor (mm)':>20s} {'err mm':>7s} {'vel err':>8s} "
          f"{'(known)':>8s} {'margin':>8s} {'cert':>5s} {'rollout':>8s} {'fit s':>6s}")
    rows = []
    for name in shapes:
        r = fit_shape(name, subsample=args.subsample, n_components=args.n_components,
                      attractor_estimator=args.attractor_estimator,
                      attractor_init=args.attractor_init)
        rows.append(r)
        print(f"{name:18s} {np.array2string(r['attractor'], precision=3):>20s} "
              f"{r['attractor_error']:7.3f} {r['velocity_error']:8.2f} "
              f"{r['velocity_error_known']:8.2f} {r['margin']:8.2g} "
              f"{'yes' if r['certified'] else 'NO':>5s} {r['rollout_miss']:8.1e} "
              f"{r['fit_time']:6.2f}", flush=True)
    errs = np.array([r["attractor_error"] for r in rows])
    print(f"attractor error: median {np.median(errs):.3f} mm, max {errs.max():.3f} mm; "
          f"all certified: {all(r['certified'] for r in rows)}")


if __name__ == "__main__":
    main()
