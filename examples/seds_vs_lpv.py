"""SEDS (the paper's baseline) against LPV-EM on one LASA shape.

Fits, with the attractor known and unknown: ``SEDSRegressor`` (Khansari-Zadeh
& Billard 2011; likelihood objective) and ``StableLPVRegressor`` (LPV-EM).
Prints the attractor error, the mean velocity error ``mean ||v - v_hat||``
(the paper's measure) and the fit time, and draws the four velocity fields.

    python examples/seds_vs_lpv.py --shape GShape --output figures/

Without a display the figure is saved in the current directory and its path
printed.
"""

import argparse
import time
from pathlib import Path

import numpy as np

from lpv_estimators import SEDSRegressor, StableLPVRegressor
from lpv_estimators.datasets import load_lasa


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
# about its saved size (9 in at 110 dpi), where these stay readable.
FONTS = {"font.size": 11, "axes.titlesize": 11, "axes.labelsize": 11,
         "xtick.labelsize": 10, "ytick.labelsize": 10, "legend.fontsize": 10}


def enlarge_small_text(fig, size=10):
    """Raise every text of ``fig`` smaller than ``size`` pt to ``size`` (the plotting
    functions draw legends and slice labels at 7-8 pt)."""
    from matplotlib.text import Text

    for text in fig.findobj(Text):
        if text.get_fontsize() < size:
            text.set_fontsize(size)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="Angle", help="LASA shape name (default: Angle)")
    parser.add_argument("--n-components", type=int, default=4,
                        help="number of components C of both models (default: 4)")
    parser.add_argument("--output", type=Path, default=None,
                        help="save the figure in this directory instead of showing it")
    args = parser.parse_args(argv)

    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_streamlines

    lasa = load_lasa(args.shape, subsample=8)
    X, y, goal = lasa.data, lasa.target, lasa.attractor
    C = args.n_components
    models = {
        "SEDS, known attractor": SEDSRegressor(C, attractor=goal, random_state=0),
        "SEDS, attractor learned": SEDSRegressor(C, random_state=0),
        # warp=None: the paper's LPV-EM, the model it compares with SEDS
        "LPV-EM, known attractor": StableLPVRegressor(C, attractor=goal, warp=None,
                                                      random_state=0),
        "LPV-EM, attractor learned": StableLPVRegressor(C, warp=None, random_state=0),
    }
    print(f"{args.shape}, {C} components, {len(X)} samples")
    print(f"{'model':28s} {'attractor error':>16s} {'velocity error':>15s} {'fit':>7s}")
    with plt.rc_context(FONTS):
        # two panels per row: SEDS above, LPV-EM below; known attractor on the left
        fig, axes = plt.subplots(2, 2, figsize=(9, 8.6), layout="constrained")
        for ax, (name, model) in zip(axes.flat, models.items()):
            t0 = time.perf_counter()
            model.fit(X, y)
            seconds = time.perf_counter() - t0
            att_err = np.linalg.norm(model.attractor_ - goal)
            vel_err = np.linalg.norm(model.predict(X) - y, axis=1).mean()
            print(f"{name:28s} {att_err:13.2f} mm {vel_err:10.2f} mm/s {seconds:6.2f}s")
            plot_streamlines(model, X, sequence_ids=lasa.sequence_ids, ax=ax)
            ax.set_title(f"{name}\nattractor error {att_err:.1f} mm")
            ax.set_xlabel(r"$\xi_1$ (mm)")
            ax.set_ylabel(r"$\xi_2$ (mm)")
        from matplotlib.lines import Line2D

        fig.legend(handles=[
            Line2D([], [], color="black", lw=1.2, label="demonstrations"),
            Line2D([], [], color="tab:blue", lw=1.2, label="streamlines of the learned dynamics"),
            Line2D([], [], color="tab:red", marker="*", markersize=14, markeredgecolor="black",
                   ls="none", label="attractor (given or learned)"),
        ], loc="outside lower center", ncols=3)
        enlarge_small_text(fig)
        show_or_save({f"seds_vs_lpv_{args.shape}.png": fig}, args.output)


if __name__ == "__main__":
    main()
