"""Fit and predict speed of StableLPVRegressor (LPV-EM), next to SEDS on the same data.

Workload: one LASA shape, every 2nd sample (3,500 samples), C=7, attractor
unknown and known. Reports the median of repeated runs, and SEDS's on the same
data in the same run: how many times faster LPV-EM fits (attractor unknown:
SEDS objective "likelihood"; attractor known: SEDS objective "mse", as in the
paper).

    python benchmarks/speed.py [--shape Angle] [--repeats 7] [--seds-repeats 3]
    python benchmarks/speed.py --scaling-samples      # fit time vs 1k-100k samples
    python benchmarks/speed.py --scaling-components   # fit time vs C in 1..25
    python benchmarks/speed.py --no-seds              # LPV-EM only

The default run takes about a minute. The scaling flags add several minutes
(a SEDS fit takes over a minute at 100k samples or at C=25; bound them with
``--seds-max-samples`` / ``--seds-max-components``). For the sample scaling,
fewer samples than the shape has are taken evenly from every demonstration;
more are obtained by tiling the shape's samples with 0.01 mm jitter, so each
size is the same learning problem at a different sample count. The scaling
exponent is the least-squares slope of log(fit time) against log(size);
LPV-EM's and SEDS's numbers of EM / optimizer iterations depend on the data,
so the per-iteration time is reported too.
"""

import argparse
import os
import platform
import statistics
import time
import timeit
import warnings

import numpy as np

from lpv_estimators import SEDSRegressor, StableLPVRegressor
from lpv_estimators.datasets import lasa_shape_names, load_lasa

from seds_speed import time_seds_fit

SAMPLE_SIZES = [1000, 3000, 10000, 30000, 100000]
COMPONENTS = [1, 2, 3, 5, 7, 10, 15, 20, 25]


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def resize(X, y, n, seed=0):
    """``n`` samples of the shape: evenly spaced rows, or tiled rows with 0.01 mm jitter."""
    if n <= len(X):
        idx = np.round(np.linspace(0, len(X) - 1, n)).astype(int)
        return X[idx], y[idx]
    reps = int(np.ceil(n / len(X)))
    rng = np.random.default_rng(seed)
    Xt = np.tile(X, (reps, 1))[:n]
    return Xt + 0.01 * rng.standard_normal(Xt.shape), np.tile(y, (reps, 1))[:n]


def scaling_exponent(sizes, times):
    """Least-squares slope of log(time) against log(size)."""
    sizes, times = np.asarray(sizes, float), np.asarray(times, float)
    if len(sizes) < 2:
        return float("nan")
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


def _fit_timed(make, X, y, repeats):
    times, model = [], None
    for _ in range(repeats):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            model = make().fit(X, y)
            times.append(time.perf_counter() - t0)
    return statistics.median(times), model


def _repeats_for(seconds_estimate, repeats):
    # One run is enough once a fit takes longer than ~10 s.
    return 1 if seconds_estimate > 10 else repeats


def run_scaling(label, sizes, make_lpv, make_seds, data_for, repeats, seds_max):
    """Print a table of fit times against ``sizes`` and the scaling exponents."""
    print(f"\nfit time vs {label} (median of up to {repeats} runs; "
          f"attractor unknown, SEDS objective likelihood)")
    print(f"{label:>10} {'LPV-EM s':>10} {'iters':>6} {'s/iter':>8} "
          f"{'SEDS s':>10} {'iters':>6} {'s/iter':>8} {'SEDS/LPV':>9}")
    rows = []
    lpv_last = seds_last = 0.0
    for size in sizes:
        X, y = data_for(size)
        lpv_t, lpv = _fit_timed(lambda: make_lpv(size), X, y, _repeats_for(lpv_last, repeats))
        lpv_last = lpv_t
        seds_t, seds = float("nan"), None
        if size <= seds_max:
            seds_t, seds = _fit_timed(lambda: make_seds(size), X, y,
                                      _repeats_for(seds_last, repeats))
            seds_last = seds_t
        rows.append((size, lpv_t, seds_t))
        s_it = seds.n_iter_ if seds is not None else 0
        print(f"{size:>10} {lpv_t:>10.3f} {lpv.n_iter_:>6d} {lpv_t / max(lpv.n_iter_, 1):>8.4f} "
              f"{seds_t:>10.3f} {s_it:>6d} "
              f"{(seds_t / max(s_it, 1)) if seds is not None else float('nan'):>8.4f} "
              f"{seds_t / lpv_t:>8.1f}x", flush=True)
    sz = [r[0] for r in rows]
    e_lpv = scaling_exponent(sz, [r[1] for r in rows])
    ok = [r for r in rows if np.isfinite(r[2])]
    e_seds = scaling_exponent([r[0] for r in ok], [r[2] for r in ok])
    print(f"scaling exponent (fit time ~ {label}^k): LPV-EM k={e_lpv:.2f}, SEDS k={e_seds:.2f}")
    return rows, e_lpv, e_seds


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="The module docstring describes the workload and the scaling runs.")
    parser.add_argument("--shape", default="Angle", choices=lasa_shape_names("all"),
                        metavar="SHAPE",
                        help="LASA shape of the workload (default: Angle)")
    parser.add_argument("--repeats", type=int, default=7, metavar="N",
                        help="LPV-EM fits (and predict calls) per timing; the median is "
                             "reported (default: 7)")
    parser.add_argument("--n-components", type=int, default=7, metavar="C",
                        help="number of components C (default: 7)")
    parser.add_argument("--seds-repeats", type=int, default=3, metavar="N",
                        help="SEDS fits per timing (default: 3)")
    parser.add_argument("--no-seds", action="store_true",
                        help="skip SEDS (then no comparison is printed)")
    parser.add_argument("--scaling-samples", action="store_true",
                        help=f"also: fit time vs number of samples {SAMPLE_SIZES}")
    parser.add_argument("--scaling-components", action="store_true",
                        help=f"also: fit time vs C {COMPONENTS}")
    parser.add_argument("--sizes", nargs="+", type=int, default=SAMPLE_SIZES, metavar="N",
                        help="sample counts of --scaling-samples (default: %(default)s)")
    parser.add_argument("--components", nargs="+", type=int, default=COMPONENTS, metavar="C",
                        help="C values of --scaling-components (default: %(default)s)")
    parser.add_argument("--scaling-repeats", type=int, default=3, metavar="N",
                        help="fits per point of the scaling runs (1 once a fit takes "
                             "> 10 s; default: 3)")
    parser.add_argument("--seds-max-samples", type=int, default=100000, metavar="N",
                        help="largest sample count at which SEDS is timed (default: 100000)")
    parser.add_argument("--seds-max-components", type=int, default=25, metavar="C",
                        help="largest C at which SEDS is timed (default: 25)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    if "OMP_NUM_THREADS" not in os.environ:
        print("note: OMP_NUM_THREADS is not set; BLAS threads may add noise")

    lasa = load_lasa(args.shape, subsample=2)
    X, y = lasa.data, lasa.target

    def fit():
        return StableLPVRegressor(n_components=args.n_components, warp=None, random_state=0).fit(X, y)

    model = fit()  # warm-up (imports, thread pools)
    fit_median, fit_times = median_time(fit, args.repeats)

    big = np.tile(X, (100, 1))  # 350,000 states
    predict_median, _ = median_time(lambda: model.predict(big), args.repeats)
    state = X[10].copy()
    n_calls = 20000
    fast = min(timeit.repeat(lambda: model.velocity_at(state), number=n_calls, repeat=5))
    print(f"machine: {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}")
    print(f"workload: LASA {args.shape}, {len(X)} samples, C={args.n_components}, "
          "attractor unknown")
    print(f"fit: median {fit_median:.3f} s over {args.repeats} runs "
          f"(min {min(fit_times):.3f}, max {max(fit_times):.3f}); "
          f"{model.n_iter_} EM iterations, converged={model.converged_}")
    print(f"batch predict: {len(big) / predict_median / 1e6:.2f} M states/s "
          f"({len(big)} states in {predict_median * 1e3:.1f} ms)")
    print(f"single-state fast path (velocity_at): {fast / n_calls * 1e6:.2f} us per call")
    print(f"attractor error: {np.linalg.norm(model.attractor_ - lasa.attractor):.3f} mm; "
          f"stability margin {model.stability_margin_:.3g}")

    C = args.n_components
    if not args.no_seds:
        def known_lpv():
            return StableLPVRegressor(n_components=C, attractor=lasa.attractor,
                                      warp=None, random_state=0).fit(X, y)

        known_lpv()
        known_median, _ = median_time(known_lpv, args.repeats)
        print(f"LPV-EM attractor known: fit median {known_median:.3f} s over {args.repeats} runs")
        for label, attractor, objective, lpv_t in [
                ("unknown", None, "likelihood", fit_median),
                ("known", lasa.attractor, "mse", known_median)]:
            params = dict(attractor=attractor, objective=objective, random_state=0)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                seds = SEDSRegressor(C, **params).fit(X, y)  # warm-up
            seds_t = time_seds_fit(X, y, C, args.seds_repeats, **params)
            print(f"SEDS attractor {label} (objective={objective}): fit median {seds_t:.3f} s "
                  f"over {args.seds_repeats} runs, {seds.n_iter_} iterations; LPV-EM "
                  f"({lpv_t:.3f} s) fits {seds_t / lpv_t:.1f}x faster")

    lasa_full = load_lasa(args.shape, subsample=1)
    if args.scaling_samples:
        run_scaling(
            "samples", args.sizes,
            lambda n: StableLPVRegressor(n_components=C, warp=None, random_state=0),
            lambda n: SEDSRegressor(C, objective="likelihood", random_state=0),
            lambda n: resize(lasa_full.data, lasa_full.target, n),
            args.scaling_repeats, -1 if args.no_seds else args.seds_max_samples)
    if args.scaling_components:
        run_scaling(
            "C", args.components,
            lambda c: StableLPVRegressor(n_components=c, warp=None, random_state=0),
            lambda c: SEDSRegressor(c, objective="likelihood", random_state=0),
            lambda c: (X, y),
            args.scaling_repeats, -1 if args.no_seds else args.seds_max_components)


if __name__ == "__main__":
    main()
