"""Fit one LASA handwriting shape with the attractor unknown and look at the result.

Learns a stable LPV system (LPV-EM, Medina & Billard 2017, section 2) from the
seven demonstrations of a LASA shape, prints the learned attractor and the
stability certificate, and draws the streamlines with the demonstrations, the
activation regions of the local linear systems, and rollouts from the
demonstrations' starts and from far away.

    python examples/plot_lasa_shape.py                  # shows the figure
    python examples/plot_lasa_shape.py --shape Sshape --output figures/

Without a display (e.g. over ssh) the figure is saved in the current directory
and its path printed.
"""

import argparse
from pathlib import Path

import numpy as np

from lpv_estimators import StableLPVRegressor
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
# 0.9 of its saved size (10 in at 110 dpi), where these stay readable.
FONTS = {"font.size": 11, "axes.titlesize": 11, "axes.labelsize": 11,
         "xtick.labelsize": 10, "ytick.labelsize": 10, "legend.fontsize": 10}


def enlarge_small_text(fig, size=10):
    """Raise every text of ``fig`` smaller than ``size`` pt to ``size`` (the plotting
    functions draw legends and component numbers at 8 pt)."""
    from matplotlib.text import Text

    for text in fig.findobj(Text):
        if text.get_fontsize() < size:
            text.set_fontsize(size)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="CShape",
                        help="LASA shape name (default: CShape)")
    parser.add_argument("--n-components", type=int, default=7,
                        help="number of local linear systems C (default: 7)")
    parser.add_argument("--output", type=Path, default=None,
                        help="save the figure in this directory instead of showing it")
    args = parser.parse_args(argv)

    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_activations, plot_rollouts, plot_streamlines

    lasa = load_lasa(args.shape, subsample=4)          # positions (mm), velocities (mm/s)
    model = StableLPVRegressor(n_components=args.n_components, random_state=0)
    model.fit(lasa.data, lasa.target)
    error = np.linalg.norm(model.attractor_ - lasa.attractor)
    print(f"{args.shape}: learned attractor {np.round(model.attractor_, 2)} "
          f"(error {error:.2f} mm), {model.n_iter_} EM iterations")
    print(f"certified: every A_c^T P + P A_c >= margin * P with margin "
          f"{model.stability_margin_:.4f} >= eps = {model.eps} (dimensionless; P is the "
          "learned lyapunov_matrix_)")
    print(f"R^2 of the velocities: {model.score(lasa.data, lasa.target):.3f}")

    starts = lasa.data[lasa.time == 0]
    far = model.attractor_ + np.array([[-40.0, 60.0], [30.0, -25.0]])
    paths = model.simulate(np.vstack([starts, far]), dt=0.02, n_steps=1500, method="rk4")
    miss = np.linalg.norm(paths[:, -1] - model.attractor_, axis=1).max()
    print(f"rollouts: every one ends within {miss:.3f} mm of the attractor")

    with plt.rc_context(FONTS):
        fig, axes = plt.subplots(1, 3, figsize=(10, 4.0), layout="constrained")
        plot_streamlines(model, lasa.data, sequence_ids=lasa.sequence_ids, ax=axes[0])
        axes[0].set_title(f"{args.shape}:\nstreamlines and demonstrations")
        plot_activations(model, lasa.data, sequence_ids=lasa.sequence_ids, ax=axes[1])
        axes[1].set_title(f"activation regions of\ncomponents 1-{model.n_components}")
        plot_rollouts(paths, model=model, X=lasa.data, sequence_ids=lasa.sequence_ids,
                      ax=axes[2])
        axes[2].set_title("rollouts from the starts\nand from far away")
        for ax in axes:
            ax.set_xlabel(r"$\xi_1$ (mm)")
            ax.set_ylabel(r"$\xi_2$ (mm)")
        enlarge_small_text(fig)
        show_or_save({f"lasa_{args.shape}.png": fig}, args.output)


if __name__ == "__main__":
    main()
