"""Plots of a fitted system's field: demonstrations, streamlines, activations, ``V``."""

import numpy as np
from sklearn.utils import Bunch

from ._common import (
    _axes, _colors, _check_model, _mixture_field, _plane, _extent, _grid, _draw_lines,
    _draw_attractor, _label_axes, _finish, _equal_3d, _state_width,
)


def plot_demonstrations(X, sequence_ids=None, *, ax=None, color="k", n_state=None,
                        **kwargs):
    """Draw demonstrated trajectories, in 2-D or 3-D.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Samples; the first ``n_state`` columns are the state drawn.
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration label of each sample (contiguous, in time order); one
        line per demonstration. None draws one line.
    ax : matplotlib Axes, default=None
        Axes to draw on (3-D axes for a 3-D state); None creates a figure.
    color : color, default="k"
    n_state : {2, 3}, default=None
        How many leading columns of ``X`` are the state. None: 3 if ``ax`` is
        a 3-D Axes, or if ``ax`` is None and ``X`` has exactly 3 columns;
        otherwise 2.
    **kwargs
        Passed to :meth:`matplotlib.axes.Axes.plot`.

    Returns
    -------
    Bunch
        ``ax`` and ``lines`` (list of :class:`~matplotlib.lines.Line2D`, one
        per demonstration).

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
    P, n = _state_width(X, n_state, ax)
    ax = _axes(ax, three_d=n == 3)
    lines = _draw_lines(ax, P, sequence_ids, color=color, **kwargs)
    if n == 3:
        _equal_3d(ax, P)
    else:
        ax.set_aspect("equal", adjustable="datalim")
    _label_axes(ax)
    return Bunch(ax=ax, lines=lines)


def plot_streamlines(model, X=None, *, sequence_ids=None, subtask=None, ax=None,
                     extent=None, n_grid=100, density=1.2, color="tab:blue",
                     color_by_speed=False, cmap="viridis", dims=(0, 1), through=None):
    """Streamlines of a fitted model, with demonstrations and attractor.

    For a 2-D state, the streamlines of the learned field. For a state of
    more dimensions, the streamlines of its projection onto a 2-D slice
    through the attractor: at every point of the plane spanned by the state
    coordinates ``dims`` that passes through the attractor, the ``dims``
    components of the velocity (the other coordinates of the point held at
    the attractor's). Trajectories leave such a plane, so its streamlines are
    a picture of the field, not of rollouts (use :func:`plot_rollouts` in
    3-D for those).

    Parameters
    ----------
    model : StableLPVRegressor, SEDSRegressor or HMMLPVSequencer
        A fitted quasi-LPV model. For an HMMLPVSequencer, ``subtask``
        selects the subtask whose dynamics are drawn.
    X : array-like of shape (n_samples, n_state), default=None
        Demonstrations to overlay (projected onto the plane: their ``dims``
        coordinates); they also set the plotted region. None draws only the
        field, over the region of the mixture components.
    sequence_ids : array-like of shape (n_samples,), default=None
        Demonstration label of each row of ``X`` (one line each).
    subtask : int, default=None
        Subtask index (0-based) of an HMMLPVSequencer; must be None for the
        other models.
    ax : matplotlib Axes, default=None
        Axes to draw on; None creates a figure.
    extent : (xmin, xmax, ymin, ymax), default=None
        Plotted region of the ``dims`` coordinates; None fits ``X`` (or the
        components) and the attractor(s) with a 10% margin.
    n_grid : int, default=100
        Grid points per axis where the velocity is evaluated.
    density : float, default=1.2
        Streamline density (see :meth:`matplotlib.axes.Axes.streamplot`).
    color : color, default="tab:blue"
        Streamline colour when ``color_by_speed`` is False.
    color_by_speed : bool, default=False
        Colour the streamlines by the speed of the (projected) field, with
        ``cmap``.
    cmap : str, default="viridis"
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
        ``ax``; ``streamlines`` (:class:`~matplotlib.streamplot.StreamplotSet`);
        ``demonstrations`` (list of Line2D, empty without ``X``);
        ``attractor`` (:class:`~matplotlib.collections.PathCollection`);
        ``extent``; ``dims`` and ``through`` (the plane drawn);
        ``slice_label`` (the Text naming the fixed coordinates, None for a
        2-D state).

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
    plane = _plane(block, dims, through)
    ax = _axes(ax)
    extent = _extent(model, X, extent, plane)
    xs, ys, xx, yy, uv = _grid(extent, int(n_grid))
    v, _ = _mixture_field(block, plane.lift(uv))
    v = plane.project(v)
    u, w = v[:, 0].reshape(xx.shape), v[:, 1].reshape(xx.shape)
    style = dict(density=density, linewidth=0.8, arrowsize=0.9)
    if color_by_speed:
        style.update(color=np.hypot(u, w), cmap=cmap)
    else:
        style.update(color=color)
    stream = ax.streamplot(xs, ys, u, w, **style)
    demos = [] if X is None else _draw_lines(ax, plane.project(X), sequence_ids)
    att = _draw_attractor(ax, plane.project(block.attractor))
    label = _finish(ax, extent, plane)
    return Bunch(ax=ax, streamlines=stream, demonstrations=demos, attractor=att,
                 extent=extent, dims=plane.dims, through=plane.through,
                 slice_label=label)


def _ellipse(mean, cov, n_std, color):
    from matplotlib.patches import Ellipse

    w, V = np.linalg.eigh(cov)
    angle = np.degrees(np.arctan2(V[1, 1], V[0, 1]))
    width, height = 2 * n_std * np.sqrt(np.maximum(w[::-1], 0))
    return Ellipse(mean, width, height, angle=angle, facecolor="none", edgecolor=color,
                   linewidth=1.5)


def plot_activations(model, X=None, *, sequence_ids=None, subtask=None, ax=None,
                     extent=None, n_grid=200, n_std=2.0, alpha=0.35, dims=(0, 1),
                     through=None):
    """Activation regions ``argmax_c h_c(xi)`` of the components of a model.

    Each region is where one local linear system dominates the mixture
    (eq. 6); the ellipses are the components' Gaussians ``mu_c, Sigma_c``
    at ``n_std`` standard deviations, labelled 1..C. For a state of more
    than 2 dimensions, the regions are those on the slice through the
    attractor (see :func:`plot_streamlines`) and the ellipses are the
    Gaussians' marginals on the ``dims`` coordinates.

    Parameters
    ----------
    model : StableLPVRegressor, SEDSRegressor or HMMLPVSequencer
        A fitted quasi-LPV model (``subtask`` selects the subtask of an
        HMMLPVSequencer).
    X : array-like of shape (n_samples, n_state), default=None
        Demonstrations to overlay (projected onto the plane).
    sequence_ids : array-like of shape (n_samples,), default=None
    subtask : int, default=None
        Subtask index (0-based) of an HMMLPVSequencer.
    ax : matplotlib Axes, default=None
    extent : (xmin, xmax, ymin, ymax), default=None
    n_grid : int, default=200
    n_std : float, default=2.0
        Size of the ellipses in standard deviations.
    alpha : float, default=0.35
        Opacity of the filled regions.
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
        ``ax``; ``regions`` (:class:`~matplotlib.contour.QuadContourSet`);
        ``ellipses`` (list of :class:`~matplotlib.patches.Ellipse`, one per
        component); ``means`` (PathCollection); ``attractor``;
        ``demonstrations``; ``colors`` (one per component); ``extent``;
        ``dims``, ``through`` and ``slice_label`` (see
        :func:`plot_streamlines`).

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
    plane = _plane(block, dims, through)
    ax = _axes(ax)
    extent = _extent(model, X, extent, plane)
    _, _, xx, yy, uv = _grid(extent, int(n_grid))
    _, h = _mixture_field(block, plane.lift(uv))
    C = h.shape[1]
    colors = _colors(C)
    label = np.argmax(h, axis=1).reshape(xx.shape)
    regions = ax.contourf(xx, yy, label, levels=np.arange(C + 1) - 0.5, colors=colors,
                          alpha=alpha)
    d = list(plane.dims)
    means_x, covariances_x = _components_in_state(block)
    means2 = means_x[:, d]
    ellipses = []
    for c in range(C):
        e = _ellipse(means2[c], covariances_x[c][np.ix_(d, d)], n_std, colors[c])
        ax.add_patch(e)
        ellipses.append(e)
    means = ax.scatter(means2[:, 0], means2[:, 1], c=colors, s=30, edgecolors="k",
                       zorder=4)
    for c in range(C):
        ax.annotate(str(c + 1), means2[c], textcoords="offset points", xytext=(4, 4),
                    fontsize=8)
    demos = [] if X is None else _draw_lines(ax, plane.project(X), sequence_ids,
                                             alpha=0.6)
    att = _draw_attractor(ax, plane.project(block.attractor))
    text = _finish(ax, extent, plane)
    return Bunch(ax=ax, regions=regions, ellipses=ellipses, means=means, attractor=att,
                 demonstrations=demos, colors=colors, extent=extent, dims=plane.dims,
                 through=plane.through, slice_label=text)


def _components_in_state(block):
    """Means and covariances of the components in state coordinates.

    For a warped policy the mixture lives in ``z = Phi(x)``: its means are
    mapped back by ``Phi^{-1}`` and its covariances by the inverse Jacobian
    there (to first order, ``J^{-1} Sigma J^{-T}``).
    """
    warp = getattr(block, "warp", None)
    if warp is None:
        return block.means, block.covariances
    means = warp.inverse(block.means)
    _, J = warp.transform_jacobian(means)
    J_inv = np.linalg.inv(J)
    return means, J_inv @ block.covariances @ np.swapaxes(J_inv, 1, 2)


def plot_lyapunov(model, X=None, *, sequence_ids=None, subtask=None, ax=None, extent=None,
                  n_grid=100, levels=6, cmap="Blues_r", dims=(0, 1), through=None):
    """Level sets of the certificate ``V`` of a fitted model, in state coordinates.

    ``V(x) = (x - x*)^T P (x - x*)``, or ``(Phi(x) - z*)^T P (Phi(x) - z*)``
    for a model with a warp: every trajectory crosses every level set
    inwards. Levels are spaced evenly in ``sqrt(V)`` up to the largest
    ``sqrt(V)`` of ``X`` (of the plotted region without ``X``). For a state
    of more dimensions, the slice through the attractor described in
    :func:`plot_streamlines`.

    Parameters
    ----------
    model : StableLPVRegressor, SEDSRegressor or HMMLPVSequencer
        A fitted quasi-LPV model (``subtask`` selects an HMMLPVSequencer's).
    X, sequence_ids, subtask, ax, extent, n_grid, dims, through
        As in :func:`plot_streamlines`.
    levels : int, default=6
        Number of level sets.
    cmap : str, default="Blues_r"

    Returns
    -------
    Bunch
        ``ax``, ``contours`` (:class:`~matplotlib.contour.QuadContourSet`),
        ``levels`` (the values of ``V``), ``demonstrations``, ``attractor``,
        ``extent``, ``dims``, ``through``, ``slice_label``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from lpv_estimators import StableLPVRegressor
    >>> from lpv_estimators.datasets import load_lasa
    >>> from lpv_estimators.plotting import plot_lyapunov
    >>> lasa = load_lasa("Leaf_1", subsample=10)
    >>> model = StableLPVRegressor(n_components=4, warp=20, random_state=0)
    >>> model = model.fit(lasa.data, lasa.target, sequence_ids=lasa.sequence_ids)
    >>> out = plot_lyapunov(model, lasa.data, sequence_ids=lasa.sequence_ids, levels=4)
    >>> len(out.levels)
    4
    """
    block = _check_model(model, subtask)
    plane = _plane(block, dims, through)
    ax = _axes(ax)
    extent = _extent(model, X, extent, plane)
    _, _, xx, yy, uv = _grid(extent, int(n_grid))
    V = block.lyapunov_value(plane.lift(uv)).reshape(xx.shape)
    top = np.sqrt(V.max() if X is None else block.lyapunov_value(
        np.asarray(X, dtype=float)[:, :block.n_state]).max())
    values = (top * np.arange(1, int(levels) + 1) / int(levels)) ** 2
    contours = ax.contour(xx, yy, V, levels=values, cmap=cmap, linewidths=0.9)
    demos = [] if X is None else _draw_lines(ax, plane.project(X), sequence_ids, alpha=0.6)
    att = _draw_attractor(ax, plane.project(block.attractor))
    text = _finish(ax, extent, plane)
    return Bunch(ax=ax, contours=contours, levels=values, demonstrations=demos,
                 attractor=att, extent=extent, dims=plane.dims, through=plane.through,
                 slice_label=text)
