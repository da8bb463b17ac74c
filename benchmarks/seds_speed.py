"""Fit time of the SEDS baseline on the standard LASA workload.

Workload: one LASA shape, every 2nd sample (3,500 samples), C=7, attractor
unknown and known. Reports the median of repeated fits, and LPV-EM's on the
same data for the ratio.

    python benchmarks/seds_speed.py [--shape Angle] [--repeats 5] [--objective likelihood]
"""

import argparse
import statistics
import time
import warnings

import numpy as np

from lpv_estimators import SEDSRegressor, StableLPVRegressor
from lpv_estimators.datasets import lasa_shape_names, load_lasa


def time_seds_fit(X, y, n_components=7, repeats=5, **params):
    """Median wall-clock time (s) of ``SEDSRegressor(n_components, **params).fit(X, y)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            SEDSRegressor(n_components=n_components, **params).fit(X, y)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="Angle", choices=lasa_shape_names("all"),
                        metavar="SHAPE",
                        help="LASA shape of the workload (default: Angle)")
    parser.add_argument("--repeats", type=int, default=5, metavar="N",
                        help="fits per timing; the median is reported (default: 5)")
    parser.add_argument("--n-components", type=int, default=7, metavar="C",
                        help="number of components C (default: 7)")
    parser.add_argument("--objective", default="likelihood", choices=["likelihood", "mse"],
                        help="SEDSRegressor(objective=...) (default: likelihood)")
    parser.add_argument("--optimizer", default="slsqp", choices=["slsqp", "trust-constr"],
                        help="SEDSRegressor(optimizer=...) (default: slsqp)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)

    lasa = load_lasa(args.shape, subsample=2)
    X, y = lasa.data, lasa.target
    C = args.n_components
    common = dict(objective=args.objective, optimizer=args.optimizer, random_state=0)
    print(f"workload: LASA {args.shape}, {len(X)} samples, C={C}, "
          f"objective={args.objective}, optimizer={args.optimizer}")
    seds_median = {}
    for label, attractor in [("unknown", None), ("known", lasa.attractor)]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = SEDSRegressor(C, attractor=attractor, **common).fit(X, y)  # warm-up
        median = seds_median[label] = time_seds_fit(X, y, C, args.repeats, attractor=attractor,
                                                    **common)
        err = np.linalg.norm(model.attractor_ - lasa.attractor)
        print(f"SEDS attractor {label}: fit median {median:.3f} s over {args.repeats} runs; "
              f"{model.n_iter_} iterations, converged={model.converged_}, "
              f"attractor error {err:.2f} mm, max repair {model.max_repair_:.1e}")
    for label, attractor in [("unknown", None), ("known", lasa.attractor)]:
        def fit_lpv():
            return StableLPVRegressor(C, attractor=attractor, warp=None, random_state=0).fit(X, y)

        fit_lpv()
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            fit_lpv()
            times.append(time.perf_counter() - t0)
        lpv = statistics.median(times)
        print(f"LPV-EM attractor {label}: fit median {lpv:.3f} s over {args.repeats} runs; "
              f"{seds_median[label] / lpv:.1f}x faster than SEDS")


if __name__ == "__main__":
    main()
