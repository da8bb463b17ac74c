"""The LASA benchmark's figures: Fig. 1 (measures against C) and Fig. 2 (streamlines).

:func:`figure1` works from the rows alone. :func:`figure2` draws fitted
models; the benchmark fits them with :func:`lasa_tasks.fit_model` on the same
executor as the sweep (local processes or the dask cluster).
"""

import numpy as np

from .lasa_rollouts import demo_arrays, rollouts
from .lasa_stats import values_of
from .lasa_tasks import MAIN_CONDITIONS, load_shape
from lpv_estimators.metrics import attractor_error

FIG2_SHAPES = ["Angle", "CShape", "GShape", "Sshape"]
FIG2_C = 7
FIG2_CONDITIONS = ["SEDS-unknown", "LPV-EM-unknown", "LPV-EM-P-unknown"]  # the rows of Fig. 2
FIG2_LABELS = {"SEDS-unknown": "SEDS, likelihood objective",
               "LPV-EM-unknown": "LPV-EM, P = I (the paper)",
               "LPV-EM-P-unknown": "LPV-EM, learned P"}
COLORS = {"SEDS-known": "tab:red", "SEDS-unknown": "tab:orange", "LPV-EM-known": "tab:blue",
          "LPV-EM-unknown": "tab:purple", "LPV-EM-P-known": "tab:cyan",
          "LPV-EM-P-unknown": "tab:green", "SEDS-unknown-mse": "tab:brown"}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _c_ticks(ax, cs):
    """Integer ticks for a number of components: every C run if few, else integers only."""
    from matplotlib.ticker import MaxNLocator

    if len(cs) <= 10:
        ax.set_xticks(cs)
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    if len(cs) == 1:
        ax.set_xlim(cs[0] - 1, cs[0] + 1)


def figure1(rows, path):
    """Velocity error, training time and attractor error against C (protocol all7).

    Median (line) and interquartile range (band) over shapes, per condition;
    a condition run at one C only (``SEDS-unknown-mse``) is a marker with its
    interquartile range as an error bar.
    """
    plt = _pyplot()
    p1 = [r for r in rows if r["protocol"] == "all7" and not r.get("error")]
    cs = sorted({int(r["C"]) for r in p1})
    fig, axes = plt.subplots(1, 3, figsize=(11, 4.4), layout="constrained")
    every = MAIN_CONDITIONS + ["SEDS-unknown-mse"]
    panels = [("velocity_error", "velocity error (mm/s)", every, False),
              ("fit_time", "training time (s)", every, True),
              ("attractor_error", "attractor error (mm), attractor unknown",
               ["SEDS-unknown", "SEDS-unknown-mse", "LPV-EM-unknown", "LPV-EM-P-unknown"], True)]
    handles = {}
    for ax, (key, label, conds, logy) in zip(axes, panels):
        for c in conds:
            med, lo, hi, xs = [], [], [], []
            for C in cs:
                v = values_of(p1, key, condition=c, C=C)
                v = v[np.isfinite(v)]
                if len(v):
                    q = np.percentile(v, [25, 50, 75])
                    xs.append(C), lo.append(q[0]), med.append(q[1]), hi.append(q[2])
            if len(xs) == 1:
                handles[c] = ax.errorbar(xs, med, yerr=[np.subtract(med, lo), np.subtract(hi, med)],
                                         fmt="s", color=COLORS[c], label=c, ms=5, capsize=3)
            elif xs:
                handles[c], = ax.plot(xs, med, "o-", color=COLORS[c], label=c, ms=4)
                ax.fill_between(xs, lo, hi, color=COLORS[c], alpha=0.18)
        ax.set_xlabel("number of components C")
        _c_ticks(ax, cs)
        ax.set_ylabel(label)
        if logy:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    order = [c for c in every if c in handles]
    fig.legend([handles[c] for c in order], order, loc="outside lower center",
               ncol=min(len(order), 6), fontsize=9, frameon=False)
    n_shapes = len({r["shape"] for r in p1})
    fig.suptitle(f"LASA, {n_shapes} shape{'s' if n_shapes != 1 else ''}, all 7 demos "
                 "(protocol all7):\nmedian (line) and interquartile range (band) over shapes",
                 fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure2_specs(shapes, *, C, subsample, seed):
    """The fits Fig. 2 draws, as :func:`lasa_tasks.fit_model` specs."""
    return [(shape, c, C, subsample, seed) for shape in shapes for c in FIG2_CONDITIONS]


def figure2(models, path, *, C, subsample):
    """Streamlines, demos, rollouts and attractors; one column per shape, one row per condition.

    ``models`` maps every spec of :func:`figure2_specs` to its fitted model.
    """
    plt = _pyplot()
    from matplotlib.lines import Line2D

    shapes = list(dict.fromkeys(spec[0] for spec in models))
    conds = FIG2_CONDITIONS
    wide = len(shapes) >= 3  # room for a one-line title and a 4-column legend
    fig, axes = plt.subplots(len(conds), len(shapes), layout="constrained", squeeze=False,
                             figsize=(max(3.6 * len(shapes) + 0.4, 7.5),
                                      3.6 * len(conds) + (0.9 if wide else 1.6)))
    for j, shape in enumerate(shapes):
        lasa = load_shape(shape, subsample)
        demos = demo_arrays(lasa, range(7))
        for i, c in enumerate(conds):
            ax = axes[i, j]
            model = next(m for spec, m in models.items() if spec[:2] == (shape, c))
            # The view holds the demos and both attractors (a poor estimate may lie far out).
            pts = np.vstack([lasa.data[:, :2], np.reshape(model.attractor_[:2], (1, 2))])
            lo, hi = pts.min(0), pts.max(0)
            pad = 0.12 * (hi - lo)
            gx = np.linspace(lo[0] - pad[0], hi[0] + pad[0], 80)
            gy = np.linspace(lo[1] - pad[1], hi[1] + pad[1], 80)
            GX, GY = np.meshgrid(gx, gy)
            V = model.predict(np.column_stack([GX.ravel(), GY.ravel()]))
            ax.streamplot(gx, gy, V[:, 0].reshape(GX.shape), V[:, 1].reshape(GX.shape),
                          color="0.65", density=1.0, linewidth=0.6, arrowsize=0.7)
            for x, _, _ in demos:
                ax.plot(x[:, 0], x[:, 1], color="k", lw=1.0, alpha=0.6)
            for path_k in rollouts(model, demos):
                ax.plot(path_k[:, 0], path_k[:, 1], color=COLORS[c], lw=1.2)
            ax.plot(*lasa.attractor, "k+", ms=16, mew=2, zorder=5)
            ax.plot(*model.attractor_, "*", color="magenta", ms=12, mec="k", zorder=6)
            err = attractor_error(lasa.attractor, model.attractor_)
            ax.set_title(f"{shape}: {FIG2_LABELS[c]}\nattractor error {err:.2f} mm",
                         fontsize=9)
            ax.set_xlim(gx[0], gx[-1])
            ax.set_ylim(gy[0], gy[-1])
            ax.set_aspect("equal", adjustable="box")
            ax.tick_params(labelsize=7)
            ax.set_xlabel("x (mm)", fontsize=8)
            ax.set_ylabel("y (mm)", fontsize=8)
    handles = [Line2D([], [], color="k", alpha=0.6, label="demonstrations"),
               *[Line2D([], [], color=COLORS[c], lw=1.2, label=f"rollouts, {FIG2_LABELS[c]}")
                 for c in conds],
               Line2D([], [], color="0.65", lw=0.8, label="streamlines"),
               Line2D([], [], marker="+", color="k", mew=2, ms=12, ls="",
                      label="true attractor"),
               Line2D([], [], marker="*", color="magenta", mec="k", ms=11, ls="",
                      label="estimated attractor")]
    fig.legend(handles=handles, loc="outside lower center", ncol=4 if wide else 2, fontsize=8,
               frameon=False)
    fig.suptitle(f"Attractor unknown, C={C}, fitted on all 7 demos;" + (" " if wide else "\n")
                 + "rollouts (RK4) from the demo starts", fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)
