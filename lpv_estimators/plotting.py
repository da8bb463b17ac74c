"""Plots of fitted policies (matplotlib, the optional ``plot`` extra).

Every function draws on an existing :class:`~matplotlib.axes.Axes` when
``ax`` is given (or creates a figure when ``ax=None``) and returns a
:class:`~sklearn.utils.Bunch` of the matplotlib objects it made, so they can
be restyled or tested. matplotlib is imported only when a function is
called; install it with the ``plot`` extra (``pip install '.[plot]'`` from the
repository) or ``pip install matplotlib``.

The field plots (:func:`plot_streamlines`, :func:`plot_activations`,
:func:`plot_subtasks`) need a quasi-LPV model (``alpha = xi``, the case that
can be simulated). For a 2-D state they draw the whole field. For a state of
more dimensions they draw a **2-D slice through the attractor**: the plane
``{xi : xi_k = xi*_k for every k not in dims}`` spanned by the two state
coordinates ``dims`` (default ``(0, 1)``), passing through the attractor
``xi*`` (or the point ``through``). At every point of the plane they show the
``dims`` components of the model's velocity (its projection onto the plane)
and the activations there; demonstrations are drawn as their projections onto
the plane. :func:`plot_rollouts` and :func:`plot_demonstrations` draw 2-D
states on ordinary axes and 3-D states on 3-D axes.

Subtasks and components are numbered from 1 in the figures (``subtask 1 ..
S``, as in the paper), while the ``subtask=`` arguments and
``predict_subtasks`` use Python indices ``0 .. S-1``: index ``k`` is drawn as
subtask ``k + 1``.
"""

import numpy as np
from sklearn.utils import Bunch
from sklearn.utils.validation import check_is_fitted

from .policy.fitted import SequencePolicy
from .policy.rotations import quaternion_angle, rotate

__all__ = [
    "plot_activations",
    "plot_angle_to_goal",
    "plot_demonstrations",
    "plot_lyapunov",
    "plot_pose_paths",
    "plot_rollouts",
    "plot_streamlines",
    "plot_subtasks",
]

_MISSING = (
    "lpv_estimators.plotting needs matplotlib, which is not installed; install the "
    "'plot' extra (pip install '.[plot]' from the repository) or pip install matplotlib"
)


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - exercised with matplotlib hidden
        raise ImportError(_MISSING) from exc
    return plt


def _is_3d(ax):
    return getattr(ax, "name", "") == "3d"


def _axes(ax, three_d=False):
    plt = _pyplot()
    if ax is None:
        if three_d:
            fig = plt.figure(figsize=(6.0, 5.0))
            ax = fig.add_subplot(projection="3d")
        else:
            _, ax = plt.subplots(figsize=(5.0, 4.5))
    elif three_d and not _is_3d(ax):
        raise ValueError(
            "A 3-D state needs 3-D axes: create them with "
            "fig.add_subplot(projection='3d'), or pass ax=None.")
    elif not three_d and _is_3d(ax):
        raise ValueError("A 2-D state is drawn on 2-D axes; ax is a 3-D Axes.")
    return ax


def _colors(n):
    """Distinct colours for components / subtasks (tab10, then tab20)."""
    plt = _pyplot()
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(k % cmap.N) for k in range(n)]


def _is_sequencer(model):
    return isinstance(model.policy_, SequencePolicy)


def _check_model(model, subtask=None):
    """A fitted quasi-LPV model of a state of 2 or more dimensions; returns
    the mixture policy to draw (the subtask's for an HMMLPVSequencer)."""
    check_is_fitted(model)
    policy = model.policy_
    if policy.n_state < 2:
        raise ValueError(
            f"The plots need a state of at least 2 dimensions; this model has "
            f"n_state_={policy.n_state}."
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
            raise ValueError(f"subtask must be in [0, {S}), got {subtask!r} (figures "
                             "label subtask index k as 'subtask k+1').")
        return policy.subtasks[int(subtask)]
    if subtask is not None:
        raise ValueError("subtask= is only for an HMMLPVSequencer.")
    return policy


def _mixture_field(block, points):
    """Velocities (eq. 6) and activations of a mixture policy at ``points``."""
    return block.velocity(points, points), block.activations(points)


class _Plane:
    """The 2-D slice of the state space that a field plot draws.

    ``{xi : xi_k = through_k for k not in dims}``: the plane through
    ``through`` spanned by the state coordinates ``dims``. For a 2-D state
    with ``dims=(0, 1)`` it is the whole state space.
    """

    def __init__(self, n_state, dims, through):
        dims = tuple(int(d) for d in dims)
        if len(dims) != 2 or dims[0] == dims[1] or not all(0 <= d < n_state for d in dims):
            raise ValueError(f"dims must be two different state coordinates in [0, "
                             f"{n_state}), got {dims!r}.")
        through = np.asarray(through, dtype=float).ravel()
        if through.shape != (n_state,) or not np.all(np.isfinite(through)):
            raise ValueError(f"through must be a finite point of shape ({n_state},), "
                             f"got shape {through.shape}.")
        self.dims, self.through, self.n_state = dims, through, n_state
        self.fixed = [k for k in range(n_state) if k not in dims]

    def lift(self, uv):
        """Full states of the plane's points ``uv`` (n, 2)."""
        points = np.tile(self.through, (uv.shape[0], 1))
        points[:, self.dims[0]] = uv[:, 0]
        points[:, self.dims[1]] = uv[:, 1]
        return points

    def project(self, X):
        """The ``dims`` coordinates of states ``X`` (n, >= n_state)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        return X[:, list(self.dims)]

    def describe(self):
        """'xi_3 = 0.12' for the coordinates held fixed (empty for the full plane)."""
        return ", ".join(rf"$\xi_{k + 1}$ = {self.through[k]:.3g}" for k in self.fixed)


def _plane(block, dims, through):
    return _Plane(block.n_state, dims, block.attractor if through is None else through)


def _extent(model, X, extent, plane, pad=0.1):
    if extent is not None:
        extent = np.asarray(extent, dtype=float)
        if extent.shape != (4,):
            raise ValueError("extent must be (xmin, xmax, ymin, ymax).")
        return extent
    d = list(plane.dims)
    if X is not None:
        pts = plane.project(X)
    else:
        n = plane.n_state
        means = model.means_.reshape(-1, n)[:, d]
        variances = np.diagonal(model.covariances_.reshape(-1, n, n), axis1=1, axis2=2)
        sd = np.sqrt(variances[:, d])
        pts = np.vstack([means - 2 * sd, means + 2 * sd])
    att = model.attractors_ if _is_sequencer(model) else model.attractor_[None]
    pts = np.vstack([pts, att[:, d]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    lo, hi = lo - pad * span, hi + pad * span
    return np.array([lo[0], hi[0], lo[1], hi[1]])


def _grid(extent, n_grid):
    xs = np.linspace(extent[0], extent[1], n_grid)
    ys = np.linspace(extent[2], extent[3], n_grid)
    xx, yy = np.meshgrid(xs, ys)
    return xs, ys, xx, yy, np.column_stack([xx.ravel(), yy.ravel()])


def _segments(P, sequence_ids):
    """Split the rows of ``P`` into one array per demonstration."""
    if sequence_ids is None:
        return [P]
    ids = np.asarray(sequence_ids)
    if ids.shape != (P.shape[0],):
        raise ValueError(f"sequence_ids must have shape ({P.shape[0]},), got {ids.shape}.")
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    return np.split(P, change)


def _draw_lines(ax, P, sequence_ids, color="k", label="demonstrations", **kwargs):
    """One line per demonstration of the (n, 2) or (n, 3) points ``P``."""
    style = dict(color=color, linewidth=1.0, alpha=0.8)
    style.update(kwargs)
    lines = []
    for k, seg in enumerate(_segments(P, sequence_ids)):
        lines.extend(ax.plot(*seg.T, label=label if k == 0 else None, **style))
    return lines


def _draw_attractor(ax, points, color="tab:red", label="attractor", size=220):
    points = np.atleast_2d(points)
    return ax.scatter(*points.T, marker="*", s=size, c=[color], edgecolors="k",
                      linewidths=0.8, zorder=5, label=label)


def _label_axes(ax, dims=(0, 1, 2)):
    ax.set_xlabel(rf"$\xi_{dims[0] + 1}$")
    ax.set_ylabel(rf"$\xi_{dims[1] + 1}$")
    if _is_3d(ax):
        ax.set_zlabel(rf"$\xi_{dims[2] + 1}$")


def _finish(ax, extent, plane):
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal", adjustable="box")
    _label_axes(ax, plane.dims)
    text = plane.describe()
    if not text:
        return None
    return ax.text(0.01, 0.01, "slice " + text, transform=ax.transAxes, fontsize=8,
                   va="bottom", ha="left",
                   bbox=dict(boxstyle="round,pad=0.2", facecolor="w", alpha=0.7,
                             edgecolor="none"))


def _equal_3d(ax, points):
    """Equal scale on the three axes of a 3-D plot of ``points``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-9) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def _state_width(X, n_state, ax):
    """How many leading columns of ``X`` are the drawn state (2 or 3)."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (n_samples, n_features), got shape {X.shape}.")
    if n_state is None:
        n_state = 3 if (_is_3d(ax) if ax is not None else X.shape[1] == 3) else 2
    if n_state not in (2, 3):
        raise ValueError(f"n_state must be 2 or 3 (the drawn state), got {n_state!r}.")
    if X.shape[1] < n_state:
        raise ValueError(f"X has {X.shape[1]} columns; the state to draw has {n_state}.")
    return X[:, :n_state], n_state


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
    if three_d:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection as Collection
    else:
        from matplotlib.collections import LineCollection as Collection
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
    lines = []
    for k, path in enumerate(traj):
        if sub is None:  # one polyline per rollout
            segments, seg_colors = [path], [color]
        else:  # one segment per step, coloured by the subtask at its start
            segments = np.stack([path[:-1], path[1:]], axis=1)
            seg_colors = [colors[s] for s in sub[k, :-1]]
        lc = Collection(segments, colors=seg_colors, linewidths=linewidth, zorder=3,
                        capstyle="round", joinstyle="round")
        if three_d:
            ax.add_collection3d(lc)
        else:
            ax.add_collection(lc)
        lines.append(lc)
    starts = ax.scatter(*traj[:, 0].T, marker="o", s=40, facecolors="w",
                        edgecolors="k", zorder=4, label="start")
    corrections, pts = None, np.empty((0, n))
    if corrected is not None:
        mask = np.asarray(corrected, dtype=bool).reshape(traj.shape[0], -1)
        pts = traj[:, :-1][mask]
        corrections = ax.scatter(*pts.T, marker="x", s=12, c="tab:red",
                                 linewidths=0.8, zorder=4, label="stabilizing input")
    attractors, att = None, np.empty((0, n))
    if model is not None:
        check_is_fitted(model)
        if _is_sequencer(model):
            att = model.attractors_[:, :n]
            attractors = ax.scatter(*att.T, marker="*", s=200, c=colors[:len(att)],
                                    edgecolors="k", zorder=5, label="attractors")
        else:
            att = model.attractor_[None, :n]
            attractors = _draw_attractor(ax, att)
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


def _pose_paths(poses):
    P = np.asarray(poses, dtype=float)
    P = P[None] if P.ndim == 2 else P
    if P.ndim != 3 or P.shape[2] != 7:
        raise ValueError("poses must be (n_paths, n_steps, 7) or (n_steps, 7): position, "
                         f"then a unit quaternion scalar-last; got shape {P.shape}.")
    return P


def plot_pose_paths(poses, *, ax=None, frame_every=25, frame_length=None, color="tab:green",
                    label=None, goal=None, linewidth=1.5):
    """3-D paths of poses, with the orientation drawn as frames along them.

    Every ``frame_every``-th pose gets its body axes x, y, z (red, green,
    blue), of length ``frame_length``.

    Parameters
    ----------
    poses : array-like of shape (n_paths, n_steps, 7) or (n_steps, 7)
        Position, then a unit quaternion (scalar-last), e.g. from
        :meth:`~lpv_estimators.PoseLPVRegressor.simulate` or demonstrations.
    ax : 3-D matplotlib Axes, default=None
        None creates them.
    frame_every : int, default=25
    frame_length : float, default=None
        In the position unit; default 6% of the paths' extent.
    color : color, default="tab:green"
    label : str, default=None
        Legend entry of the first path.
    goal : array-like of shape (7,), default=None
        A goal pose, drawn as a star and its frame.
    linewidth : float, default=1.5

    Returns
    -------
    Bunch
        ``ax``, ``lines`` (one per path), ``frames`` (Line3DCollection of
        every frame's three axes, or None), ``n_frames`` (how many frames),
        ``goal`` (PathCollection or None).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from lpv_estimators.plotting import plot_pose_paths
    >>> t = np.linspace(0, 1, 50)
    >>> poses = np.c_[t, t ** 2, 0 * t, 0 * t, 0 * t, np.sin(t / 2), np.cos(t / 2)]
    >>> out = plot_pose_paths(poses, frame_every=10)
    >>> len(out.lines), out.n_frames
    (1, 5)
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    P = _pose_paths(poses)
    ax = _axes(ax, three_d=True)
    points = P[..., :3].reshape(-1, 3)
    if goal is not None:
        goal = np.asarray(goal, dtype=float)
        points = np.vstack([points, goal[None, :3]])
    if frame_length is None:
        frame_length = 0.06 * max(float(np.ptp(points, axis=0).max()), 1e-9)
    lines = [ax.plot(*path[:, :3].T, color=color, linewidth=linewidth,
                     label=label if k == 0 else None)[0] for k, path in enumerate(P)]
    marked = P[:, ::max(int(frame_every), 1)].reshape(-1, 7)
    if goal is not None:
        marked = np.vstack([marked, goal[None]])
    frames = None
    if len(marked):
        axes = [rotate(marked[:, 3:], np.eye(3)[j]) * frame_length for j in range(3)]
        segments = [np.stack([p, p + a[i]]) for i, p in enumerate(marked[:, :3])
                    for a in axes]
        colors = ["tab:red", "tab:green", "tab:blue"] * len(marked)
        frames = Line3DCollection(segments, colors=colors, linewidths=1.0)
        ax.add_collection3d(frames)
    star = None if goal is None else _draw_attractor(ax, goal[None, :3], label="goal pose")
    _equal_3d(ax, points)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    return Bunch(ax=ax, lines=lines, frames=frames, n_frames=len(marked), goal=star)


def plot_angle_to_goal(poses, goal, *, dt=1.0, ax=None, color="tab:green", label=None):
    """The geodesic angle (degrees) between each path's orientation and the goal's, over time.

    Parameters
    ----------
    poses : array-like of shape (n_paths, n_steps, 7) or (n_steps, 7)
    goal : array-like of shape (7,) or (4,)
        The goal pose (or its quaternion, scalar-last).
    dt : float, default=1.0
        Time between samples.
    ax : matplotlib Axes, default=None
    color : color, default="tab:green"
    label : str, default=None

    Returns
    -------
    Bunch
        ``ax`` and ``lines`` (one per path).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from lpv_estimators.plotting import plot_angle_to_goal
    >>> t = np.linspace(0, 1, 50)
    >>> poses = np.c_[0 * t, 0 * t, 0 * t, 0 * t, 0 * t, np.sin(1 - t), np.cos(1 - t)]
    >>> out = plot_angle_to_goal(poses, [0, 0, 0, 1.0], dt=0.02)
    >>> round(float(out.lines[0].get_ydata()[0]), 1)      # 2 rad at the start
    114.6
    """
    P = _pose_paths(poses)
    goal = np.asarray(goal, dtype=float)[-4:]
    ax = _axes(ax)
    lines = []
    for k, path in enumerate(P):
        angle = np.degrees(quaternion_angle(goal, path[:, 3:]))
        lines.extend(ax.plot(dt * np.arange(len(path)), angle, color=color,
                             label=label if k == 0 else None))
    ax.set_xlabel("time")
    ax.set_ylabel("angle to the goal orientation (deg)")
    return Bunch(ax=ax, lines=lines)
