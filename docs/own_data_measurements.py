"""The measurements of the "your own demonstrations" page (docs/own_data.rst).

    python docs/own_data_measurements.py samples     # accuracy vs samples and demos
    python docs/own_data_measurements.py smoothing   # velocities from noisy positions
    python docs/own_data_measurements.py pause       # a rest before the motion
    python docs/own_data_measurements.py iterations  # EM iterations on the 26 shapes
    python docs/own_data_measurements.py units       # the same model in mm/s and m/min

Each prints a Markdown table (median over the 8 shapes of the user guide unless
said otherwise). StableLPVRegressor with its defaults (C=7, attractor
unknown, lyapunov="learned", random_state=0). Measures, against the clean
LASA demonstrations of all 7 demonstrations:

* attractor error: distance of ``attractor_`` to the true goal (mm);
* velocity error: ``velocity_rmse`` (mean norm of the residuals) of
  ``predict`` against LASA's velocities at every sample (mm/s);
* DTW: RK4 rollouts from each demonstration's start, at its time step for
  its duration, against the demonstration, ``dtw_distance(normalize=True)``
  on every 5th point (mm), mean over the 7 demonstrations.
"""

import argparse
import time
import warnings

import numpy as np
from scipy.signal import savgol_filter

from lpv_estimators import StableLPVRegressor
from lpv_estimators.datasets import lasa_shape_names, load_lasa
from lpv_estimators.metrics import dtw_distance, velocity_rmse

SHAPES = ["Angle", "CShape", "GShape", "Sshape", "Khamesh", "NShape", "Snake", "heee"]


def demos(shape):
    """Full-rate positions, velocities and times of the 7 demonstrations."""
    lasa = load_lasa(shape)
    ids = lasa.sequence_ids
    return [(lasa.data[ids == k], lasa.target[ids == k], lasa.time[ids == k])
            for k in np.unique(ids)]


def stack(parts):
    X = np.vstack([p[0] for p in parts])
    Y = np.vstack([p[1] for p in parts])
    ids = np.concatenate([np.full(len(p[0]), k) for k, p in enumerate(parts)])
    return X, Y, ids


def evaluate(model, clean):
    X, Y, _ = stack(clean)
    att = float(np.linalg.norm(model.attractor_))          # LASA goals: the origin
    vel = velocity_rmse(Y, model.predict(X))
    dtws = []
    for x, _, t in clean:
        dt = float(np.median(np.diff(t)))
        path = model.simulate(x[0], dt=dt, n_steps=len(x) - 1, method="rk4")[0]
        dtws.append(dtw_distance(path[::5], x[::5], normalize=True))
    return att, vel, float(np.mean(dtws))


def fit(X, Y, ids, **params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        model = StableLPVRegressor(random_state=0, **params).fit(X, Y, sequence_ids=ids)
    return model, time.perf_counter() - t0


def table(header, rows):
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(r) + " |")


def samples(shapes):
    """Accuracy against the number of samples per demonstration and of demonstrations."""
    rows = []
    for n_demos in (7, 3, 1):
        for sub in (2, 5, 10, 25, 50, 100):
            res = []
            for shape in shapes:
                clean = demos(shape)
                train = [(x[::sub], y[::sub], t[::sub]) for x, y, t in clean[:n_demos]]
                model, seconds = fit(*stack(train))
                res.append((*evaluate(model, clean), seconds, model.n_iter_))
            med = np.median(np.array(res), axis=0)
            rows.append([str(n_demos), str(1000 // sub), f"{med[0]:.2f}", f"{med[1]:.1f}",
                         f"{med[2]:.2f}", f"{med[3]:.2f}"])
            print(rows[-1], flush=True)
    table(["demos", "samples per demo", "attractor error (mm)", "velocity error (mm/s)",
           "DTW (mm)", "fit (s)"], rows)


def noisy_velocities(x, t, method, window, rng, sigma):
    """Velocities from positions with Gaussian noise of ``sigma`` mm."""
    dt = float(np.median(np.diff(t)))
    p = x + rng.normal(0.0, sigma, size=x.shape)
    if method == "gradient":
        return p, np.gradient(p, dt, axis=0)
    if method == "savgol":
        return (savgol_filter(p, window, 3, axis=0),
                savgol_filter(p, window, 3, deriv=1, delta=dt, axis=0))
    raise ValueError(method)


def smoothing(shapes, sub=2):
    """Velocities computed from noisy positions: finite differences vs Savitzky-Golay."""
    rows = []
    variants = [("gradient", None), ("savgol", 11), ("savgol", 31), ("savgol", 61),
                ("savgol", 101)]
    for sigma in (0.1, 0.5, 2.0):
        for method, window in variants:
            res = []
            for k, shape in enumerate(shapes):
                rng = np.random.default_rng(k)
                clean = demos(shape)
                train = []
                for x, y, t in clean:
                    p, v = noisy_velocities(x, t, method, window, rng, sigma)
                    train.append((p[::sub], v[::sub], t[::sub], velocity_rmse(y, v)))
                model, _ = fit(*stack(train))
                res.append((np.mean([d[3] for d in train]), *evaluate(model, clean)))
            med = np.median(np.array(res), axis=0)
            name = "np.gradient" if method == "gradient" else f"savgol, {window} samples"
            rows.append([f"{sigma}", name, f"{med[0]:.1f}", f"{med[1]:.2f}", f"{med[2]:.1f}",
                         f"{med[3]:.2f}"])
            print(rows[-1], flush=True)
    table(["noise (mm)", "velocities", "error of the velocities (mm/s)",
           "attractor error (mm)", "velocity error (mm/s)", "DTW (mm)"], rows)


def pause(shapes, sub=2, sigma=0.5, window=31, rest=1.0):
    """A rest of ``rest`` seconds at the start position before every demonstration."""
    rows = []
    for case in ("no rest", "rest, exact zero velocities", "rest, noisy positions",
                 "rest, noisy positions, trimmed by speed",
                 "rest, noisy positions, trimmed by distance moved"):
        res = []
        for k, shape in enumerate(shapes):
            rng = np.random.default_rng(k)
            clean = demos(shape)
            train = []
            for x, y, t in clean:
                dt = float(np.median(np.diff(t)))
                n_rest = 0 if case == "no rest" else int(round(rest / dt))
                xr = np.vstack([np.repeat(x[:1], n_rest, axis=0), x])
                tr = np.concatenate([np.arange(n_rest) * dt, t + n_rest * dt])
                if "noisy" in case:
                    p, v = noisy_velocities(xr, tr, "savgol", window, rng, sigma)
                else:
                    p, v = xr, np.vstack([np.zeros((n_rest, 2)), y])
                if "trimmed" in case:
                    p, v, tr = trim_rest(p, v, tr, rule="moved" if "moved" in case
                                         else "speed")
                train.append((p[::sub], v[::sub], tr[::sub]))
            model, _ = fit(*stack(train))
            res.append(evaluate(model, clean))
        med = np.median(np.array(res), axis=0)
        worst = np.max(np.array(res), axis=0)
        rows.append([case, f"{med[0]:.2f} (max {worst[0]:.1f})", f"{med[1]:.1f}",
                     f"{med[2]:.2f}"])
        print(rows[-1], flush=True)
    table(["data", "attractor error (mm)", "velocity error (mm/s)", "DTW (mm)"], rows)


def trim_rest(p, v, t, rule="moved", fraction=0.05, moved=0.02):
    """Drop the rest before the motion.

    ``rule="moved"``: the samples before the position first leaves the start
    position by more than ``moved`` times the largest distance the demonstration
    gets from it. ``rule="speed"``: the samples before the speed first exceeds
    ``fraction`` of its peak.
    """
    if rule == "moved":
        away = np.linalg.norm(p - p[0], axis=1)
        first = int(np.argmax(away > moved * away.max()))
    else:
        speed = np.linalg.norm(v, axis=1)
        first = int(np.argmax(speed > fraction * speed.max()))
    return p[first:], v[first:], t[first:]


def iterations(_shapes, sub=2):
    """EM iterations to convergence on all 26 LASA shapes at the defaults."""
    rows, n_iter = [], []
    for shape in lasa_shape_names("single"):
        lasa = load_lasa(shape, subsample=sub)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            model = StableLPVRegressor(random_state=0).fit(lasa.data, lasa.target,
                                                           sequence_ids=lasa.sequence_ids)
            seconds = time.perf_counter() - t0
        warned = any("converge" in str(w.message) for w in caught)
        n_iter.append(model.n_iter_)
        rows.append([shape, str(model.n_iter_), str(model.converged_), str(warned),
                     f"{seconds:.2f}"])
    table(["shape", "n_iter_", "converged_", "ConvergenceWarning", "fit (s)"], rows)
    print(f"median {np.median(n_iter):.0f}, max {max(n_iter)} iterations "
          f"(max_iter=100)")


def units(_shapes):
    """The same demonstrations in mm, mm/s and in m, m/min give the same model."""
    lasa = load_lasa("CShape", subsample=2)
    a = StableLPVRegressor(random_state=0).fit(lasa.data, lasa.target)
    b = StableLPVRegressor(random_state=0).fit(lasa.data / 1000, lasa.target / 1000 * 60)
    print(f"attractor (mm): {a.attractor_} vs {b.attractor_ * 1000}")
    print(f"R^2: {a.score(lasa.data, lasa.target):.6f} vs "
          f"{b.score(lasa.data / 1000, lasa.target / 1000 * 60):.6f}")
    print(f"time_scale_: {a.time_scale_:.4f} s vs {b.time_scale_:.6f} min "
          f"(= {b.time_scale_ * 60:.4f} s)")
    print(f"lyapunov_matrix_ equal: {np.allclose(a.lyapunov_matrix_, b.lyapunov_matrix_)}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["samples", "smoothing", "pause", "iterations",
                                         "units"])
    parser.add_argument("--shapes", nargs="+", default=SHAPES)
    args = parser.parse_args(argv)
    globals()[args.what](args.shapes)


if __name__ == "__main__":
    main()
