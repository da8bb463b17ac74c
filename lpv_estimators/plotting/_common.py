"""What the plots share: matplotlib on demand, axes, planes and slices, extents, lines."""

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ..policy.fitted import SequencePolicy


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
