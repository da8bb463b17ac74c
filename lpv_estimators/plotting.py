"""Plots of fitted 2-D policies (matplotlib, the optional ``plot`` extra).

Every function draws on an existing :class:`~matplotlib.axes.Axes` when
``ax`` is given (or creates a figure when ``ax=None``) and returns a
:class:`~sklearn.utils.Bunch` of the matplotlib objects it made, so they can
be restyled or tested. matplotlib is imported only when a function is
called; install it with ``pip install 'lpv-estimators[plot]'``.

The plotting functions need a quasi-LPV model of a 2-D state (``alpha =
xi``, the case that can be simulated), e.g. a model of a LASA shape.
"""

import numpy as np
from sklearn.utils import Bunch
from sklearn.utils.validation import check_is_fitted

from ._policy import SequencePolicy

__all__ = [
    "plot_activations",
    "plot_demonstrations",
    "plot_rollouts",
    "plot_streamlines",
    "plot_subtasks",
]

_MISSING = (
    "lpv_estimators.plotting needs matplotlib, which is not installed; install the "
    "'plot' extra: pip install 'lpv-estimators[plot]'"
)


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - exercised with matplotlib hidden
        raise ImportError(_MISSING) from exc
    return plt


def _axes(ax):
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(5.0, 4.5))
    return ax


def _colors(n):
    """Distinct colours for components / subtasks (tab10, then tab20)."""
    plt = _pyplot()
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(k % cmap.N) for k in range(n)]


def _is_sequencer(model):
    return isinstance(model.policy_, SequencePolicy)


def _check_model(model, subtask=None):
    """A fitted 2-D quasi-LPV model; returns the mixture policy to draw."""
    check_is_fitted(model)
    policy = model.policy_
    if policy.n_state != 2:
        raise ValueError(
            f"The plots need a 2-D state; this model has n_state_={policy.n_state}."
        )
    if not policy.is_quasi_lpv:
        raise ValueError(
            "The plots need a quasi-LPV model (alpha = state); this model was fitted "
            "with external scheduling parameters."
        )
    if _is_sequencer(model):
        S = policy.n_subtasks
        if subtask is None:
            raise ValueError("Pass subtask= for an HMMLPVSequencer (or use plot_subtasks).")
        if not (0 <= int(subtask) < S):
            raise ValueError(f"subtask must be in [0, {S}), got {subtask!r}.")
        return policy.subtasks[int(subtask)]
    if subtask is not None:
        raise ValueError("subtask= is only for an HMMLPVSequencer.")
    return policy


def _mixture_field(block, points):
    """Velocities (eq. 6) and activations of a mixture policy at ``points``."""
    return block.velocity(points, points), block.activations(points)


def _extent(model, X, extent, pad=0.1):
    if extent is not None:
        extent = np.asarray(extent, dtype=float)
        if extent.shape != (4,):
            raise ValueError("extent must be (xmin, xmax, ymin, ymax).")
        return extent
    if X is not None:
        pts = np.asarray(X, dtype=float)[:, :2]
    else:
        means = model.means_.reshape(-1, 2)
        sd = np.sqrt(np.diagonal(model.covariances_.reshape(-1, 2, 2), axis1=1, axis2=2))
        pts = np.vstack([means - 2 * sd, means + 2 * sd])
    att = model.attractors_ if _is_sequencer(model) else model.attractor_[None]
    pts = np.vstack([pts, att])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    lo, hi = lo - pad * span, hi + pad * span
    return np.array([lo[0], hi[0], lo[1], hi[1]])


def _grid(extent, n_grid):
    xs = np.linspace(extent[0], extent[1], n_grid)
    ys = np.linspace(extent[2], extent[3], n_grid)
    xx, yy = np.meshgrid(xs, ys)
    return xs, ys, xx, yy, np.column_stack([xx.ravel(), yy.ravel()])


def _sequences(X, sequence_ids):
    X = np.asarray(X, dtype=float)[:, :2]
    if sequence_ids is None:
        return [X]
    ids = np.asarray(sequence_ids)
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    return np.split(X, change)


def _draw_demonstrations(ax, X, sequence_ids, color="k", **kwargs):
    style = dict(color=color, linewidth=1.0, alpha=0.8)
    style.update(kwargs)
    lines = []
    for k, seg in enumerate(_sequences(X, sequence_ids)):
        label = "demonstrations" if k == 0 else None
        lines.extend(ax.plot(seg[:, 0], seg[:, 1], label=label, **style))
    return lines


def _draw_attractor(ax, points, color="tab:red", label="attractor", size=220):
    points = np.atleast_2d(points)
    return ax.scatter(points[:, 0], points[:, 1], marker="*", s=size, c=[color],
                      edgecolors="k", linewidths=0.8, zorder=5, label=label)


def _finish(ax, extent):
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(r"$\xi_1$")
    ax.set_ylabel(r"$\xi_2$")


def plot_demonstrations(X, sequence_ids=None, *, ax=None, color="k", **kwargs):
    """Draw demonstrated trajectories (the first two columns of ``X``).

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Samples; the first two columns are the 2-D state.
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration label of each sample (contiguous, in time order); one
        line per demonstration. None draws one line.
    ax : matplotlib Axes, default=None
        Axes to draw on; None creates a figure.
    color : color, default="k"
    **kwargs
        Passed to :meth:`matplotlib.axes.Axes.plot`.

    Returns
    -------
    Bunch
        ``ax`` and ``lines`` (list of :class:`~matplotlib.lines.Line2D`).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from lpv_estimators.datasets import load_lasa
    >>> from lpv_estimators.plotting import plot_demonstrations
    >>> lasa = load_lasa("Angle", subsample=10)
    >>> out = plot_demonstrations(lasa.data, lasa.sequence_ids)
    >>> len(out.lines)
    7
    """
    ax = _axes(ax)
    lines = _draw_demonstrations(ax, X, sequence_ids, color=color, **kwargs)
    ax.set_aspect("equal", adjustable="datalim")
    return Bunch(ax=ax, lines=lines)


def plot_streamlines(model, X=None, *, sequence_ids=None, subtask=None, ax=None,
                     extent=None, n_grid=100, density=1.2, color="tab:blue",
                     color_by_speed=False, cmap="viridis"):
    """Streamlines of a fitted 2-D model, with demonstrations and attractor.

    Parameters
    ----------
    model : StableLPVRegressor, SEDSRegressor or HMMLPVSequencer
        A fitted quasi-LPV model of a 2-D state. For an HMMLPVSequencer,
        ``subtask`` selects the subtask whose dynamics are drawn.
    X : array-like of shape (n_samples, 2), default=None
        Demonstrations to overlay (and the plotted region); None draws only
        the field, over the region of the mixture components.
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration label of each row of ``X`` (one line each).
    subtask : int, default=None
        Subtask of an HMMLPVSequencer; must be None for the other models.
    ax : matplotlib Axes, default=None
        Axes to draw on; None creates a figure.
    extent : (xmin, xmax, ymin, ymax), default=None
        Plotted region; None fits ``X`` (or the components) and the
        attractor(s) with a 10% margin.
    n_grid : int, default=100
        Grid points per axis where the velocity is evaluated.
    density : float, default=1.2
        Streamline density (see :meth:`matplotlib.axes.Axes.streamplot`).
    color : color, default="tab:blue"
        Streamline colour when ``color_by_speed`` is False.
    color_by_speed : bool, default=False
        Colour the streamlines by the speed of the field (with ``cmap``).
    cmap : str, default="viridis"

    Returns
    -------
    Bunch
        ``ax``; ``streamlines`` (:class:`~matplotlib.streamplot.StreamplotSet`);
        ``demonstrations`` (list of Line2D, empty without ``X``);
        ``attractor`` (:class:`~matplotlib.collections.PathCollection`);
        ``extent``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.datasets import load_lasa
    >>> from lpv_estimators.plotting import plot_streamlines
    >>> lasa = load_lasa("Angle", subsample=10)
    >>> model = StableLPVRegressor(n_components=5, random_state=0)
    >>> model = model.fit(lasa.data, lasa.target)
    >>> out = plot_streamlines(model, lasa.data, sequence_ids=lasa.sequence_ids)
    >>> len(out.demonstrations), out.ax.get_aspect()
    (7, 1.0)
    """
    block = _check_model(model, subtask)
    ax = _axes(ax)
    extent = _extent(model, X, extent)
    xs, ys, xx, yy, points = _grid(extent, int(n_grid))
    v, _ = _mixture_field(block, points)
    u, w = v[:, 0].reshape(xx.shape), v[:, 1].reshape(xx.shape)
    style = dict(density=density, linewidth=0.8, arrowsize=0.9)
    if color_by_speed:
        style.update(color=np.hypot(u, w), cmap=cmap)
    else:
        style.update(color=color)
    stream = ax.streamplot(xs, ys, u, w, **style)
    demos = [] if X is None else _draw_demonstrations(ax, X, sequence_ids)
    att = _draw_attractor(ax, block.attractor)
    _finish(ax, extent)
    return Bunch(ax=ax, streamlines=stream, demonstrations=demos, attractor=att,
                 extent=extent)


def _ellipse(mean, cov, n_std, color):
    from matplotlib.patches import Ellipse

    w, V = np.linalg.eigh(cov)
    angle = np.degrees(np.arctan2(V[1, 1], V[0, 1]))
    width, height = 2 * n_std * np.sqrt(np.maximum(w[::-1], 0))
    return Ellipse(mean, width, height, angle=angle, facecolor="none", edgecolor=color,
                   linewidth=1.5)


def plot_activations(model, X=None, *, sequence_ids=None, subtask=None, ax=None,
                     extent=None, n_grid=200, n_std=2.0, alpha=0.35):
    """Activation regions ``argmax_c h_c(xi)`` of the components of a 2-D model.

    Each region is where one local linear system dominates the mixture
    (eq. 6); the ellipses are the components' Gaussians ``mu_c, Sigma_c``
    at ``n_std`` standard deviations.

    Parameters
    ----------
    model : StableLPVRegressor, SEDSRegressor or HMMLPVSequencer
        A fitted quasi-LPV model of a 2-D state (``subtask`` selects the
        subtask of an HMMLPVSequencer).
    X : array-like of shape (n_samples, 2), default=None
        Demonstrations to overlay.
    sequence_ids : array-like of shape (n_samples,), default=None
    subtask : int, default=None
    ax : matplotlib Axes, default=None
    extent : (xmin, xmax, ymin, ymax), default=None
    n_grid : int, default=200
    n_std : float, default=2.0
        Size of the ellipses in standard deviations.
    alpha : float, default=0.35
        Opacity of the filled regions.

    Returns
    -------
    Bunch
        ``ax``; ``regions`` (:class:`~matplotlib.contour.QuadContourSet`);
        ``ellipses`` (list of :class:`~matplotlib.patches.Ellipse`, one per
        component); ``means`` (PathCollection); ``attractor``;
        ``demonstrations``; ``colors`` (one per component); ``extent``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.datasets import load_lasa
    >>> from lpv_estimators.plotting import plot_activations
    >>> lasa = load_lasa("Angle", subsample=10)
    >>> model = StableLPVRegressor(n_components=5, random_state=0)
    >>> model = model.fit(lasa.data, lasa.target)
    >>> out = plot_activations(model, lasa.data, sequence_ids=lasa.sequence_ids)
    >>> len(out.ellipses)
    5
    """
    block = _check_model(model, subtask)
    ax = _axes(ax)
    extent = _extent(model, X, extent)
    _, _, xx, yy, points = _grid(extent, int(n_grid))
    _, h = _mixture_field(block, points)
    C = h.shape[1]
    colors = _colors(C)
    label = np.argmax(h, axis=1).reshape(xx.shape)
    regions = ax.contourf(xx, yy, label, levels=np.arange(C + 1) - 0.5, colors=colors,
                          alpha=alpha)
    ellipses = []
    for c in range(C):
        e = _ellipse(block.means[c], block.covariances[c], n_std, colors[c])
        ax.add_patch(e)
        ellipses.append(e)
    means = ax.scatter(block.means[:, 0], block.means[:, 1], c=colors, s=30,
                       edgecolors="k", zorder=4)
    for c in range(C):
        ax.annotate(str(c), block.means[c], textcoords="offset points",
                    xytext=(4, 4), fontsize=8)
    demos = [] if X is None else _draw_demonstrations(ax, X, sequence_ids, alpha=0.6)
    att = _draw_attractor(ax, block.attractor)
    _finish(ax, extent)
    return Bunch(ax=ax, regions=regions, ellipses=ellipses, means=means, attractor=att,
                 demonstrations=demos, colors=colors, extent=extent)


def _termination_probability(model, s, points):
    return np.exp(model.policy_.termination(points)[0][:, s])


def plot_subtasks(model, X=None, *, sequence_ids=None, ax=None, extent=None, n_grid=80,
                  density=0.8, levels=(0.1, 0.5, 0.9)):
    """Per-subtask dynamics and termination regions of a fitted HMMLPVSequencer.

    One panel per subtask ``s``: the streamlines of its stable LPV system
    (eq. 6, attractor ``xi*_s``), the contours of its termination
    probability ``P(b=1 | s, xi)`` (eq. 14; it is 1 at ``xi*_s``) and, with
    ``X``, the samples that the Viterbi path assigns to ``s`` (in the
    subtask's colour; the other samples in grey). The last subtask of a
    left-to-right model never terminates and has no termination contours.

    Parameters
    ----------
    model : HMMLPVSequencer
        Fitted on a 2-D state, quasi-LPV.
    X : array-like of shape (n_samples, 2), default=None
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

    Returns
    -------
    Bunch
        ``axes`` (ndarray of Axes); ``streamlines`` (list of StreamplotSet);
        ``termination`` (list of QuadContourSet, None for an absorbing
        subtask); ``attractors`` (list of PathCollection); ``samples``
        (list of PathCollection, empty without ``X``); ``labels`` (Viterbi
        subtask of each sample, or None); ``colors``; ``extent``.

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
    """
    if not _is_sequencer(model):
        raise TypeError("plot_subtasks needs a fitted HMMLPVSequencer.")
    _check_model(model, 0)
    plt = _pyplot()
    S = model.attractors_.shape[0]
    if ax is None:
        _, axes = plt.subplots(1, S, figsize=(4.2 * S, 4.2), squeeze=False)
        axes = axes.ravel()
    else:
        axes = np.ravel(np.asarray(ax, dtype=object))
        if len(axes) != S:
            raise ValueError(f"ax must hold n_subtasks={S} Axes, got {len(axes)}.")
    levels = np.sort(np.asarray(levels, dtype=float))
    if levels.size == 0 or levels[0] <= 0 or levels[-1] > 1:
        raise ValueError("levels must be probabilities in (0, 1].")
    extent = _extent(model, X, extent)
    xs, ys, xx, yy, points = _grid(extent, int(n_grid))
    colors = _colors(S)
    labels = None
    if X is not None:
        labels = model.predict_subtasks(np.asarray(X, dtype=float), sequence_ids)
    streams, terms, atts, samples = [], [], [], []
    absorbing = model.topology == "left-to-right"
    for s, a in enumerate(axes):
        block = _check_model(model, s)
        v, _ = _mixture_field(block, points)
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
            P = np.asarray(X, dtype=float)[:, :2]
            mine = labels == s
            a.scatter(P[~mine, 0], P[~mine, 1], s=3, c="0.75", zorder=2)
            samples.append(a.scatter(P[mine, 0], P[mine, 1], s=4, color="k", zorder=3))
        atts.append(_draw_attractor(a, block.attractor, color=colors[s], size=180))
        title = f"subtask {s}"
        if absorbing and s == S - 1:
            title += " (last: never terminates)"
        a.set_title(title, fontsize=10)
        _finish(a, extent)
    return Bunch(axes=axes, streamlines=streams, termination=terms, attractors=atts,
                 samples=samples, labels=labels, colors=colors, extent=extent)


def plot_rollouts(trajectory, subtasks=None, *, model=None, corrected=None, ax=None,
                  linewidth=2.0, color="tab:green", X=None, sequence_ids=None):
    """Simulated trajectories, coloured by the current subtask.

    Parameters
    ----------
    trajectory : array-like of shape (n_starts, n_steps + 1, 2) or (n_steps + 1, 2)
        Rollouts, e.g. from ``simulate``.
    subtasks : array-like of shape (n_starts, n_steps + 1), default=None
        Current subtask of every state (``HMMLPVSequencer.simulate``'s
        second output); each segment is coloured by the subtask at its
        start. None draws each rollout in ``color``.
    model : fitted estimator, default=None
        Draws its attractor(s), an HMMLPVSequencer's in the subtasks'
        colours.
    corrected : array-like of shape (n_starts, n_steps), default=None
        Where the stabilizing input was active (``simulate``'s third
        output of an HMMLPVSequencer), marked with small crosses.
    ax : matplotlib Axes, default=None
    linewidth : float, default=2.0
    color : color, default="tab:green"
        Colour of the rollouts without ``subtasks``.
    X : array-like of shape (n_samples, 2), default=None
        Demonstrations to draw underneath (in light grey).
    sequence_ids : array-like of shape (n_samples,), default=None

    Returns
    -------
    Bunch
        ``ax``; ``lines`` (list of :class:`~matplotlib.collections.LineCollection`,
        one per rollout); ``starts`` (PathCollection); ``corrections``
        (PathCollection or None); ``attractors`` (PathCollection or None);
        ``demonstrations``.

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
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    ax = _axes(ax)
    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim == 2:
        traj = traj[None]
    if traj.ndim != 3 or traj.shape[2] != 2:
        raise ValueError(f"trajectory must be (n_starts, n_steps + 1, 2), got {traj.shape}.")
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
        demos = _draw_demonstrations(ax, X, sequence_ids, color="0.7", linewidth=0.8)
    lines = []
    for k, path in enumerate(traj):
        if sub is None:  # one polyline per rollout
            segments, seg_colors = [path], [color]
        else:  # one segment per step, coloured by the subtask at its start
            segments = np.stack([path[:-1], path[1:]], axis=1)
            seg_colors = [colors[s] for s in sub[k, :-1]]
        lc = LineCollection(segments, colors=seg_colors, linewidths=linewidth, zorder=3,
                            capstyle="round", joinstyle="round")
        ax.add_collection(lc)
        lines.append(lc)
    starts = ax.scatter(traj[:, 0, 0], traj[:, 0, 1], marker="o", s=40, facecolors="w",
                        edgecolors="k", zorder=4, label="start")
    corrections = None
    if corrected is not None:
        mask = np.asarray(corrected, dtype=bool).reshape(traj.shape[0], -1)
        pts = traj[:, :-1][mask]
        corrections = ax.scatter(pts[:, 0], pts[:, 1], marker="x", s=12, c="tab:red",
                                 linewidths=0.8, zorder=4, label="stabilizing input")
    attractors = None
    if model is not None:
        check_is_fitted(model)
        if _is_sequencer(model):
            att = model.attractors_
            attractors = ax.scatter(att[:, 0], att[:, 1], marker="*", s=200,
                                    c=colors[:len(att)], edgecolors="k", zorder=5,
                                    label="attractors")
        else:
            attractors = _draw_attractor(ax, model.attractor_)
    handles = []
    if sub is not None:
        handles = [Line2D([], [], color=colors[s], linewidth=linewidth,
                          label=f"subtask {s}") for s in range(n_colors)]
    handles.append(starts)
    if corrections is not None and len(pts):
        handles.append(corrections)
    ax.legend(handles=handles, fontsize=8, loc="best")
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(r"$\xi_1$")
    ax.set_ylabel(r"$\xi_2$")
    return Bunch(ax=ax, lines=lines, starts=starts, corrections=corrections,
                 attractors=attractors, demonstrations=demos)
