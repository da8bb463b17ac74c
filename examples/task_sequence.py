"""Learn a task sequence with HMM-LPV and replay it under perturbations.

Chains three real LASA shapes into demonstrations of a left-to-right task
(``make_lasa_sequence``: each subtask ends at its own attractor), fits an
``HMMLPVSequencer`` (Medina & Billard 2017, section 3), compares the learned
segmentation and attractors with the truth, and simulates the stabilized
policy (eq. 15-19) with and without random pushes every second, as in the
paper's Figure 3.

    python examples/task_sequence.py                    # shows the figure
    python examples/task_sequence.py --output figures/

Without a display the figures are saved in the current directory and their
paths printed. Subtasks are numbered 1..S, as in the paper.
"""

import argparse
from pathlib import Path

import numpy as np

from lpv_estimators import HMMLPVSequencer
from lpv_estimators.datasets import make_lasa_sequence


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


# Font sizes (pt) of the figures: the documentation shows them about 990 px wide, at
# 0.9 of their saved size (10 in at 110 dpi), where these stay readable.
FONTS = {"font.size": 11, "axes.titlesize": 11, "axes.labelsize": 11,
         "xtick.labelsize": 10, "ytick.labelsize": 10, "legend.fontsize": 10}


def enlarge_small_text(fig, size=10):
    """Raise every text of ``fig`` smaller than ``size`` pt to ``size`` (the plotting
    functions draw legends and contour labels at 7-8 pt)."""
    from matplotlib.text import Text

    for text in fig.findobj(Text):
        if text.get_fontsize() < size:
            text.set_fontsize(size)


def label_in_mm(axes):
    for ax in axes:
        ax.set_xlabel(r"$\xi_1$ (mm)")
        ax.set_ylabel(r"$\xi_2$ (mm)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=["Angle", "CShape", "Sshape"],
                        help="LASA shapes chained into the task, one subtask each "
                             "(default: Angle CShape Sshape)")
    parser.add_argument("--output", type=Path, default=None,
                        help="save the figures in this directory instead of showing them")
    args = parser.parse_args(argv)

    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_rollouts, plot_subtasks

    seq = make_lasa_sequence(args.shapes, subsample=15, random_state=0)
    X, y, ids = seq.data, seq.target, seq.sequence_ids
    S = len(args.shapes)
    model = HMMLPVSequencer(n_subtasks=S, n_components=4, random_state=0)
    model.fit(X, y, sequence_ids=ids)
    labels = model.predict_subtasks(X, ids)
    print(f"{S} subtasks from {len(np.unique(ids))} demonstrations ({len(X)} samples); "
          f"Baum-Welch: {model.n_iter_} iterations, converged={model.converged_}")
    print(f"Viterbi segmentation agrees with the truth on {np.mean(labels == seq.subtasks):.1%}"
          " of the samples")
    errors = np.linalg.norm(model.attractors_ - seq.attractors, axis=1)
    print("attractor errors (mm):", np.round(errors, 2))
    print(f"stability margin {model.stability_margin_:.2e} >= eps = {model.eps}")

    # simulate from the demonstrations' starts, then with a random push (3 mm) every second
    starts = X[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])][:4]
    dt, n_steps = 0.02, 1500                       # a 50 Hz controller, 30 s
    rng = np.random.default_rng(0)
    push = np.zeros((len(starts), n_steps, 2))
    every = int(round(1.0 / dt))
    pushed = slice(every, n_steps - 10 * every, every)   # calm for the last 10 s
    push[:, pushed] = rng.normal(0.0, 3.0, size=push[:, pushed].shape)
    results = {}
    runs = (("no perturbation", None, None),
            ("paper's trigger alone (min_rate=0)", None, 0.0),
            ("pushed every second", push, None))
    for name, perturbation, min_rate in runs:
        traj, subtasks, corrected = model.simulate(starts, dt=dt, n_steps=n_steps,
                                                   perturbation=perturbation,
                                                   min_rate=min_rate)
        miss = np.linalg.norm(traj[:, -1] - model.attractors_[-1], axis=1).max()
        closest = np.linalg.norm(traj[:, :, None] - model.attractors_, axis=3).min(axis=1)
        print(f"{name}: final distance to the last attractor <= {miss:.3f} mm; "
              f"stabilizing input active on {corrected.mean():.0%} of the steps; "
              f"all end in the last subtask: {bool(np.all(subtasks[:, -1] == S - 1))}")
        print("    closest approach to each attractor (mm, worst start):",
              np.round(closest.max(axis=0), 1))
        results[name] = (traj, subtasks, corrected)

    with plt.rc_context(FONTS):
        ncols = min(S, 3)                # at most 3 panels a row (more shapes: more rows)
        nrows = -(-S // ncols)
        sub_fig, grid = plt.subplots(nrows, ncols, figsize=(10, 4.0 * nrows),
                                     squeeze=False, layout="constrained")
        sub_axes = grid.ravel()[:S]
        for ax in grid.ravel()[S:]:
            ax.remove()
        plot_subtasks(model, X, sequence_ids=ids, ax=sub_axes)
        sub_fig.suptitle("learned subtasks: dynamics (streamlines), Viterbi segmentation (black)\n"
                         r"termination $P(b=1 \mid s, \xi)$: about 1 mm around the attractor "
                         r"($\star$)")
        for ax in sub_axes:
            ax.title.set_fontsize(FONTS["axes.titlesize"])   # "subtask 1" .. "subtask S"
        label_in_mm(sub_axes)
        enlarge_small_text(sub_fig)

        # the paper's trigger alone is printed above, not drawn: without pushes it
        # draws the same rollouts as the default (the stall guard never fires there)
        drawn = {name: results[name] for name in ("no perturbation", "pushed every second")}
        fig, axes = plt.subplots(1, len(drawn), figsize=(10, 4.6), layout="constrained")
        legend = {}                      # one legend under the panels: label -> handle
        for ax, (name, (traj, subtasks, corrected)) in zip(axes, drawn.items()):
            out = plot_rollouts(traj, subtasks, model=model, corrected=corrected, X=X,
                                sequence_ids=ids, ax=ax)
            ax.set_title(f"rollouts:\n{name}")
            own = out.ax.get_legend()
            for handle, text in zip(own.legend_handles, own.get_texts()):
                legend.setdefault(text.get_text(), handle)
            own.remove()
        label_in_mm(axes)
        fig.legend(legend.values(), legend.keys(), loc="outside lower center",
                   ncols=len(legend))
        enlarge_small_text(fig)
        show_or_save({"task_sequence_subtasks.png": sub_fig,
                      "task_sequence_rollouts.png": fig}, args.output)


if __name__ == "__main__":
    main()
