"""Fit / predict speed of StableLPVRegressor on the standard LASA workload.

Workload: one LASA shape, every 2nd sample (3,500 samples), C=7, attractor
unknown. Reports the median of repeated runs.

    python benchmarks/speed.py [--shape Angle] [--repeats 7]
"""

import argparse
import platform
import statistics
import time
import timeit

import numpy as np

from lpv_estimators import StableLPVRegressor
from lpv_estimators.datasets import load_lasa


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="Angle")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--n-components", type=int, default=7)
    args = parser.parse_args(argv)

    lasa = load_lasa(args.shape, subsample=2)
    X, y = lasa.data, lasa.target

    def fit():
        return StableLPVRegressor(n_components=args.n_components, random_state=0).fit(X, y)

    model = fit()  # warm-up (imports, thread pools)
    fit_median, fit_times = median_time(fit, args.repeats)

    big = np.tile(X, (100, 1))  # 350,000 states
    predict_median, _ = median_time(lambda: model.predict(big), args.repeats)
    state = X[10].copy()
    n_calls = 20000
    fast = min(timeit.repeat(lambda: model.velocity_at(state), number=n_calls, repeat=5))
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"workload: LASA {args.shape}, {len(X)} samples, C={args.n_components}, attractor unknown")
    print(f"fit: median {fit_median:.3f} s over {args.repeats} runs "
          f"(min {min(fit_times):.3f}, max {max(fit_times):.3f}); "
          f"{model.n_iter_} EM iterations, converged={model.converged_}")
    print(f"batch predict: {len(big) / predict_median / 1e6:.2f} M states/s "
          f"({len(big)} states in {predict_median * 1e3:.1f} ms)")
    print(f"single-state fast path (velocity_at): {fast / n_calls * 1e6:.2f} us per call")
    print(f"attractor error: {np.linalg.norm(model.attractor_ - lasa.attractor):.3f} mm; "
          f"stability margin {model.stability_margin_:.3g}")


if __name__ == "__main__":
    main()
