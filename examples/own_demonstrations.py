"""Learn a 3-D policy from recorded positions, as a robot logs them.

The recordings here are synthetic so that the truth is known: six
demonstrations of a reach over an obstacle to a goal on a table, logged at
100 Hz in metres with 0.5 mm of measurement noise, each starting with the arm
at rest for half a second. The steps are those for your own data (see the
"Your own demonstrations" page of the documentation):

1. velocities from the positions with a Savitzky-Golay filter (a local cubic
   fit over 0.2 s; finite differences of noisy positions are far noisier);
2. the rest before each motion trimmed (a stable policy rests only at its
   goal, and filtered noise is not exactly zero, so the estimator cannot
   recognise such samples as pauses);
3. one fit with the demonstrations marked by ``sequence_ids``;
4. checks: the learned goal, the velocity error, the certificate, rollouts
   from the starts and from far away; figures in 3-D and 2-D slices of the
   field through the learned attractor.

    python examples/own_demonstrations.py                 # shows the figure
    python examples/own_demonstrations.py --output figures/

Without a display the figure is saved in the current directory and its path
printed.
"""

import argparse
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from lpv_estimators import StableLPVRegressor

GOAL = np.array([0.55, 0.10, 0.02])       # m, on the table
RATE = 100.0                              # Hz


def record(rng, n_demos=6, duration=2.5, rest=0.5, noise=5e-4):
    """Positions logged at ``RATE`` Hz: ``[(t, positions (n, 3)), ...]`` and the
    true velocities (to measure against; a real recording has none)."""
    recordings, truths = [], []
    for _ in range(n_demos):
        start = np.array([0.15, -0.25, 0.30]) + rng.uniform(-0.05, 0.05, 3)
        via = (start + GOAL) / 2 + np.array([0.0, 0.05, 0.18])   # over the obstacle
        t = np.arange(0.0, rest + duration, 1.0 / RATE)
        tau = np.clip((t - rest) / duration, 0.0, 1.0)
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5                # minimum jerk
        ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration * (t >= rest)
        s, ds = s[:, None], ds[:, None]
        # a quadratic Bezier curve start -> via -> goal, and its time derivative
        pos = (1 - s) ** 2 * start + 2 * (1 - s) * s * via + s**2 * GOAL
        vel = (2 * (1 - s) * (via - start) + 2 * s * (GOAL - via)) * ds
        recordings.append((t, pos + rng.normal(0.0, noise, pos.shape)))
        truths.append(vel)
    return recordings, truths


def velocities(t, pos, window_s=0.2):
    """Smoothed positions and velocities: a Savitzky-Golay cubic fit over ``window_s``."""
    dt = float(np.median(np.diff(t)))
    window = int(round(window_s / dt)) | 1                        # odd number of samples
    smooth = savgol_filter(pos, window, 3, axis=0)
    vel = savgol_filter(pos, window, 3, deriv=1, delta=dt, axis=0)
    return smooth, vel


def trim_rest(positions, *arrays, moved=0.02):
    """Drop the rest before the motion: the samples before the position first leaves
    the start by more than ``moved`` times the largest distance it gets from it.
    (A threshold on the speed is fragile: filtered noise at rest, spikes at the edges
    of the filter and slow passages in the motion all cross it.)"""
    away = np.linalg.norm(positions - positions[0], axis=1)
    first = int(np.argmax(away > moved * away.max()))
    return [a[first:] for a in (positions, *arrays)]


def show_or_save(figures, output):
    """Show the figures, or save them (``{file name: figure}``) and print their paths.

    They are saved in ``output`` when it is given, and in the current directory when
    there is no display to show them on (a headless machine, where matplotlib falls
    back to a non-interactive backend and ``plt.show()`` would do nothing).
    """
    import matplotlib
    import matplotlib.pyplot as plt

    backend = matplotlib.get_backend().lower()
    if output is None:
        if backend not in {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}:
            plt.show()
            return
        output = Path.cwd()
        print(f"No display (matplotlib backend {backend!r}): saving the figures instead.")
    output.mkdir(parents=True, exist_ok=True)
    for name, fig in figures.items():
        path = output / name
        fig.savefig(path, dpi=110)
        print(f"figure saved: {path.resolve()}")


# Font sizes (pt) of the figure: the documentation shows it about 990 px wide, at
# 0.9 of its saved size (10 in at 110 dpi), where these stay readable.
FONTS = {"font.size": 11, "axes.titlesize": 11, "axes.labelsize": 11,
         "xtick.labelsize": 10, "ytick.labelsize": 10, "legend.fontsize": 10}


def enlarge_small_text(fig, size=10):
    """Raise every text of ``fig`` smaller than ``size`` pt to ``size`` (the plotting
    functions draw legends and slice labels at 8 pt)."""
    from matplotlib.text import Text

    for text in fig.findobj(Text):
        if text.get_fontsize() < size:
            text.set_fontsize(size)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-components", type=int, default=4,
                        help="number of local linear systems C (default: 4)")
    parser.add_argument("--output", type=Path, default=None,
                        help="save the figure in this directory instead of showing it")
    args = parser.parse_args(argv)

    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_rollouts, plot_streamlines

    recordings, truths = record(np.random.default_rng(0))
    X, y, ids, y_true, raw_errors, errors = [], [], [], [], [], []
    for k, ((t, pos), v_true) in enumerate(zip(recordings, truths)):
        dt = float(np.median(np.diff(t)))
        raw_errors.append(np.linalg.norm(np.gradient(pos, dt, axis=0) - v_true, axis=1))
        smooth, vel = velocities(t, pos)
        errors.append(np.linalg.norm(vel - v_true, axis=1))
        smooth, vel, v_true = trim_rest(smooth, vel, v_true)
        X.append(smooth)
        y.append(vel)
        y_true.append(v_true)
        ids.append(np.full(len(smooth), k))
    X, y, ids, y_true = np.vstack(X), np.vstack(y), np.concatenate(ids), np.vstack(y_true)
    print(f"{len(recordings)} demonstrations, {len(X)} samples after trimming the rests "
          f"(3-D positions in m at {RATE:.0f} Hz)")
    print(f"velocity error of np.gradient: {1000 * np.mean(np.concatenate(raw_errors)):.1f}"
          f" mm/s; of the Savitzky-Golay filter: "
          f"{1000 * np.mean(np.concatenate(errors)):.1f} mm/s (mean norm)")

    model = StableLPVRegressor(n_components=args.n_components, random_state=0)
    model.fit(X, y, sequence_ids=ids)
    goal_error = 1000 * np.linalg.norm(model.attractor_ - GOAL)
    fit_error = 1000 * np.linalg.norm(model.predict(X) - y_true, axis=1).mean()
    print(f"learned goal {np.round(model.attractor_, 4)} m, {goal_error:.1f} mm from the "
          f"true one; {model.n_iter_} EM iterations, converged={model.converged_}")
    speed = 1000 * np.median(np.linalg.norm(y_true, axis=1))
    print(f"velocity error of the model against the true velocities: {fit_error:.1f} mm/s "
          f"at a median speed of {speed:.0f} mm/s (R^2 {model.score(X, y_true):.3f}); "
          f"certified margin "
          f"{model.stability_margin_:.3f} >= eps = {model.eps}")

    starts = X[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])]
    far = model.attractor_ + np.array([[-0.5, 0.4, 0.4], [0.3, -0.5, 0.5]])
    paths = model.simulate(np.vstack([starts, far]), dt=0.01, n_steps=3000, method="rk4")
    dist = 1000 * np.linalg.norm(paths - model.attractor_, axis=2)
    arrival = [np.argmax(d < 1.0) / RATE if np.any(d < 1.0) else np.inf for d in dist]
    print(f"rollouts: within 1 mm of the learned goal after {max(arrival[:-2]):.1f} s from "
          f"the demonstrations' starts (they last 2.5 s), after "
          f"{max(arrival[-2:]):.1f} s from 2 points 0.6-0.8 m away")

    with plt.rc_context(FONTS):
        fig = plt.figure(figsize=(10, 4.0), layout="constrained")
        grid = fig.add_gridspec(1, 3, width_ratios=(1.3, 1, 1))   # 3-D axes need more room
        ax3d = fig.add_subplot(grid[0], projection="3d")
        plot_rollouts(paths[:, :1000], model=model, X=X, sequence_ids=ids, ax=ax3d)
        ax3d.set_title("demonstrations (grey)\nand 10 s rollouts (green)")
        ax3d.set_xlabel(r"$\xi_1$ (m)")
        ax3d.set_ylabel(r"$\xi_2$ (m)")
        ax3d.set_zlabel(r"$\xi_3$ (m)")
        ax3d.tick_params(labelsize=FONTS["xtick.labelsize"])
        ax3d.locator_params(nbins=3)
        ax3d.set_box_aspect((1, 1, 1), zoom=0.85)   # room for the axis labels in the panel
        for col, dims in ((2, (0, 1)), (3, (0, 2))):
            ax = fig.add_subplot(grid[col - 1])
            out = plot_streamlines(model, X, sequence_ids=ids, dims=dims, ax=ax, n_grid=60)
            # the held coordinate goes into the title, not over the field
            held = out.slice_label.get_text().removeprefix("slice ")
            out.slice_label.remove()
            ax.set_title(rf"field on the $\xi_{dims[0] + 1}$-$\xi_{dims[1] + 1}$ plane"
                         f"\nthrough the attractor\n({held} m)")
            ax.set_xlabel(rf"$\xi_{dims[0] + 1}$ (m)")
            ax.set_ylabel(rf"$\xi_{dims[1] + 1}$ (m)")
        enlarge_small_text(fig)
        show_or_save({"own_demonstrations_3d.png": fig}, args.output)


if __name__ == "__main__":
    main()
