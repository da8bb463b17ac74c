"""Plots of task sequences: subtask regions and termination, rollouts with subtasks."""

import numpy as np
from sklearn.utils import Bunch
from sklearn.utils.validation import check_is_fitted

from ._common import (
    _pyplot, _axes, _colors, _is_sequencer, _check_model, _mixture_field, _plane, _extent,
    _grid, _draw_lines, _draw_attractor, _label_axes, _finish, _equal_3d,
)


def _termination_probability(model, s, points):
    return np.exp(model.policy_.termination(points)[0][:, s])


def plot_subtasks(model, X=None, *, sequence_ids=None, ax=None, extent=None, n_grid=80,
                  density=0.8, levels=(0.1, 0.5, 0.9), dims=(0, 1), through=None):
    """Per-subtask dynamics and termination regions of a fitted HMMLPVSequencer.

    One panel per subtask, titled ``subtask 1`` .. ``subtask S``: the
    streamlines of its stable LPV system (eq. 6, attractor ``xi*_s``), the
    contours of its termination probability ``P(b=1 | s, xi)`` (eq. 14; it
    is 1 at ``xi*_s``) and, with ``X``, the samples that the Viterbi path
    assigns to it (black; the other samples in grey). The last subtask of a
    left-to-right model never terminates and has no termination contours.
    For a state of more than 2 dimensions each panel is the slice through
    its own subtask's attractor (or through ``through``), see
    :func:`plot_streamlines`.

    Parameters
    ----------
    model : HMMLPVSequencer
        Fitted, quasi-LPV.
    X : array-like of shape (n_samples, n_state), default=None
        Demonstrations (samples of each sequence in time order).
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration label of each sample, used for the Viterbi path.
    ax : sequence of n_subtasks matplotlib Axes, default=None
        One Axes per subtask (a single Axes if ``n_subtasks == 1``); None
        creates a figure with one row of panels.
    extent : (xmin, xmax, ymin, ymax), default=None
        Common region of the panels.
    n_grid : int, default=80
    density : float, default=0.8
    levels : sequence of float, default=(0.1, 0.5, 0.9)
        Termination-probability contour levels, in (0, 1].
    dims : (int, int), default=(0, 1)
        The two state coordinates (0-based) spanning the plotted plane; for a
        state of more than 2 dimensions, the slice through the attractor
        described in :func:`plot_streamlines`.
    through : array-like of shape (n_state,), default=None
        A point of the plotted plane: the coordinates not in ``dims`` are
        held at its values. None: the attractor (the subtask's attractor for
        an HMMLPVSequencer). Irrelevant for a 2-D state.

    Returns
    -------
    Bunch
        ``axes`` (ndarray of Axes); ``streamlines`` (list of StreamplotSet);
        ``termination`` (list of QuadContourSet, None for an absorbing
        subtask); ``attractors`` (list of PathCollection); ``samples``
        (list of PathCollection, empty without ``X``); ``labels`` (Viterbi
        subtask index of each sample, 0-based, or None); ``colors``;
        ``extent``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from lpv_estimators import HMMLPVSequencer
    >>> from lpv_estimators.datasets import make_lasa_sequence
    >>> from lpv_estimators.plotting import plot_subtasks
    >>> seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], subsample=20,
    ...                          random_state=0)
    >>> model = HMMLPVSequencer(n_subtasks=3, n_components=3, random_state=0)
    >>> model = model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    >>> out = plot_subtasks(model, seq.data, sequence_ids=seq.sequence_ids)
    >>> len(out.axes), out.termination[-1] is None
    (3, True)
    >>> out.axes[0].get_title()
    'subtask 1'
    """
    if not _is_sequencer(model):
        raise TypeError("plot_subtasks needs a fitted HMMLPVSequencer.")
    _check_model(model, 0)
    plt = _pyplot()
    S = model.attractors_.shape[0]
    if ax is None:
        _, axes = plt.subplots(1, S, figsize=(4.2 * S, 4.4), squeeze=False,
                               layout="constrained")
        axes = axes.ravel()
    else:
        axes = np.ravel(np.asarray(ax, dtype=object))
        if len(axes) != S:
            raise ValueError(f"ax must hold n_subtasks={S} Axes, got {len(axes)}.")
    levels = np.sort(np.asarray(levels, dtype=float))
    if levels.size == 0 or levels[0] <= 0 or levels[-1] > 1:
        raise ValueError("levels must be probabilities in (0, 1].")
    planes = [_plane(_check_model(model, s), dims, through) for s in range(S)]
    extent = _extent(model, X, extent, planes[0])
    xs, ys, xx, yy, uv = _grid(extent, int(n_grid))
    colors = _colors(S)
    labels = None
    if X is not None:
        labels = model.predict_subtasks(np.asarray(X, dtype=float), sequence_ids)
    streams, terms, atts, samples = [], [], [], []
    absorbing = model.topology == "left-to-right"
    for s, a in enumerate(axes):
        block, plane = _check_model(model, s), planes[s]
        points = plane.lift(uv)
        v = plane.project(_mixture_field(block, points)[0])
        streams.append(a.streamplot(xs, ys, v[:, 0].reshape(xx.shape),
                                    v[:, 1].reshape(xx.shape), density=density,
                                    color=colors[s], linewidth=0.7, arrowsize=0.8))
        if absorbing and s == S - 1:
            terms.append(None)
        else:
            p = _termination_probability(model, s, points).reshape(xx.shape)
            bounds = np.concatenate([levels, [1.0 + 1e-9]])
            a.contourf(xx, yy, p, levels=bounds, cmap="Greys", alpha=0.35)
            cs = a.contour(xx, yy, p, levels=levels, colors="k", linewidths=0.8,
                           linestyles="dashed")
            a.clabel(cs, fontsize=7, fmt="%.1f")
            terms.append(cs)
        if X is not None:
            P = plane.project(X)
            mine = labels == s
            a.scatter(P[~mine, 0], P[~mine, 1], s=3, c="0.75", zorder=2)
            samples.append(a.scatter(P[mine, 0], P[mine, 1], s=4, color="k", zorder=3))
        atts.append(_draw_attractor(a, plane.project(block.attractor), color=colors[s],
                                    size=180))
        title = f"subtask {s + 1}"
        if absorbing and s == S - 1:
            title += " (last: never terminates)"
        a.set_title(title, fontsize=10)
        _finish(a, extent, plane)
    return Bunch(axes=axes, streamlines=streams, termination=terms, attractors=atts,
                 samples=samples, labels=labels, colors=colors, extent=extent)


def plot_rollouts(trajectory, subtasks=None, *, model=None, corrected=None, ax=None,
                  linewidth=2.0, color="tab:green", X=None, sequence_ids=None):
    """Simulated trajectories of a 2-D or 3-D state, coloured by the current subtask.

    A 2-D state is drawn on ordinary axes, a 3-D state on 3-D axes
    (:mod:`mpl_toolkits.mplot3d`; created when ``ax`` is None). For a state
    of more dimensions, pass the coordinates to draw
    (``trajectory[..., [0, 2, 3]]``).

    Parameters
    ----------
    trajectory : array-like of shape (n_starts, n_steps + 1, n_state) or (n_steps + 1, n_state)
        Rollouts, e.g. from ``simulate``; ``n_state`` is 2 or 3.
    subtasks : array-like of shape (n_starts, n_steps + 1), default=None
        Current subtask index of every state (``HMMLPVSequencer.simulate``'s
        second output, 0-based; the legend numbers subtasks from 1); each
        segment is coloured by the subtask at its start. None draws each
        rollout in ``color``.
    model : fitted estimator, default=None
        Draws its attractor(s), an HMMLPVSequencer's in the subtasks'
        colours (its first ``n_state`` coordinates).
    corrected : array-like of shape (n_starts, n_steps), default=None
        Where the stabilizing input was active (``simulate``'s third
        output of an HMMLPVSequencer), marked with small crosses.
    ax : matplotlib Axes, default=None
        2-D axes for a 2-D state, 3-D axes for a 3-D state; None creates
        them.
    linewidth : float, default=2.0
    color : color, default="tab:green"
        Colour of the rollouts without ``subtasks``.
    X : array-like of shape (n_samples, n_state), default=None
        Demonstrations to draw underneath (in light grey).
    sequence_ids : array-like of shape (n_samples,), default=None

    Returns
    -------
    Bunch
        ``ax``; ``lines`` (list of :class:`~matplotlib.collections.LineCollection`,
        or Line3DCollection in 3-D, one per rollout); ``starts``
        (PathCollection); ``corrections`` (PathCollection or None);
        ``attractors`` (PathCollection or None); ``demonstrations``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from lpv_estimators import HMMLPVSequencer
    >>> from lpv_estimators.datasets import make_lasa_sequence
    >>> from lpv_estimators.plotting import plot_rollouts
    >>> seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], subsample=20,
    ...                          random_state=0)
    >>> model = HMMLPVSequencer(n_subtasks=3, n_components=3, random_state=0)
    >>> model = model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    >>> paths, subtasks, corrected = model.simulate(seq.data[:1], dt=0.02,
    ...                                             n_steps=1000)
    >>> out = plot_rollouts(paths, subtasks, model=model, corrected=corrected)
    >>> len(out.lines)
    1
    """
    from matplotlib.lines import Line2D

    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim == 2:
        traj = traj[None]
    if traj.ndim != 3 or traj.shape[2] not in (2, 3):
        raise ValueError("trajectory must be (n_starts, n_steps + 1, n_state) with "
                         f"n_state 2 or 3, got {traj.shape}.")
    n = traj.shape[2]
    three_d = n == 3
    ax = _axes(ax, three_d=three_d)
    sub = None
    if subtasks is not None:
        sub = np.asarray(subtasks, dtype=int).reshape(traj.shape[:2])
    n_colors = 0
    if model is not None and _is_sequencer(model):
        n_colors = model.attractors_.shape[0]
    if sub is not None:
        n_colors = max(n_colors, int(sub.max()) + 1)
    colors = _colors(max(n_colors, 1))
    demos = []
    if X is not None:
        demos = _draw_lines(ax, np.asarray(X, dtype=float)[:, :n], sequence_ids,
                            color="0.7", linewidth=0.8)
    lines = _draw_rollouts(ax, traj, sub, colors, color, linewidth)
    starts = ax.scatter(*traj[:, 0].T, marker="o", s=40, facecolors="w",
                        edgecolors="k", zorder=4, label="start")
    corrections, pts = None, np.empty((0, n))
    if corrected is not None:
        mask = np.asarray(corrected, dtype=bool).reshape(traj.shape[0], -1)
        pts = traj[:, :-1][mask]
        corrections = ax.scatter(*pts.T, marker="x", s=12, c="tab:red",
                                 linewidths=0.8, zorder=4, label="stabilizing input")
    attractors, att = _draw_model_attractors(ax, model, n, colors)
    handles = []
    if sub is not None:
        handles = [Line2D([], [], color=colors[s], linewidth=linewidth,
                          label=f"subtask {s + 1}") for s in range(n_colors)]
    handles.append(starts)
    if corrections is not None and len(pts):
        handles.append(corrections)
    ax.legend(handles=handles, fontsize=8, loc="best")
    if three_d:
        everything = [traj.reshape(-1, 3), att]
        if X is not None:
            everything.append(np.asarray(X, dtype=float)[:, :3])
        _equal_3d(ax, np.vstack(everything))
    else:
        ax.autoscale_view()
        ax.set_aspect("equal", adjustable="datalim")
    _label_axes(ax)
    return Bunch(ax=ax, lines=lines, starts=starts, corrections=corrections,
                 attractors=attractors, demonstrations=demos)


def _draw_rollouts(ax, traj, sub, colors, color, linewidth):
    """One line collection per rollout: one polyline in ``color`` (``sub`` None), or one
    segment per step coloured by the subtask at its start."""
    if traj.shape[2] == 3:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection as Collection
    else:
        from matplotlib.collections import LineCollection as Collection
    lines = []
    for k, path in enumerate(traj):
        if sub is None:
            segments, seg_colors = [path], [color]
        else:
            segments = np.stack([path[:-1], path[1:]], axis=1)
            seg_colors = [colors[s] for s in sub[k, :-1]]
        lc = Collection(segments, colors=seg_colors, linewidths=linewidth, zorder=3,
                        capstyle="round", joinstyle="round")
        if traj.shape[2] == 3:
            ax.add_collection3d(lc)
        else:
            ax.add_collection(lc)
        lines.append(lc)
    return lines


def _draw_model_attractors(ax, model, n, colors):
    """The attractors of ``model`` (None: none), coloured per subtask for a sequencer:
    ``(artist or None, (k, n) positions)``."""
    if model is None:
        return None, np.empty((0, n))
    check_is_fitted(model)
    if _is_sequencer(model):
        att = model.attractors_[:, :n]
        return ax.scatter(*att.T, marker="*", s=200, c=colors[:len(att)],
                          edgecolors="k", zorder=5, label="attractors"), att
    att = model.attractor_[None, :n]
    return _draw_attractor(ax, att), att
