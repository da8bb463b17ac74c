"""Plots of fitted models, headless (Agg). Each test saves its figure as a PNG.

Set ``LPV_PLOT_DIR=/some/dir`` to keep the PNGs for inspection.
"""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection, PathCollection  # noqa: E402
from matplotlib.contour import QuadContourSet  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402
from matplotlib.streamplot import StreamplotSet  # noqa: E402

from lpv_estimators import HMMLPVSequencer, SEDSRegressor, StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import load_lasa, make_lasa_sequence  # noqa: E402
from lpv_estimators.plotting import (  # noqa: E402
    plot_activations, plot_demonstrations, plot_rollouts, plot_streamlines, plot_subtasks,
)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture
def out_dir(tmp_path):
    keep = os.environ.get("LPV_PLOT_DIR")
    path = Path(keep) if keep else tmp_path
    path.mkdir(parents=True, exist_ok=True)
    return path


def _save(fig, out_dir, name):
    path = out_dir / f"{name}.png"
    fig.savefig(path, dpi=80)
    assert path.stat().st_size > 5000  # a real picture, not an empty canvas
    return path


@pytest.fixture(scope="module")
def lasa():
    return load_lasa("CShape", subsample=8)


@pytest.fixture(scope="module")
def lpv(lasa):
    return StableLPVRegressor(warp=None, n_components=5, random_state=0).fit(
        lasa.data, lasa.target)


@pytest.fixture(scope="module")
def seds(lasa):
    return SEDSRegressor(n_components=3, random_state=0).fit(lasa.data, lasa.target)


@pytest.fixture(scope="module", params=["left-to-right", "periodic"])
def sequence(request):
    periodic = request.param == "periodic"
    seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], periodic=periodic,
                             subsample=20, random_state=0)
    model = HMMLPVSequencer(n_subtasks=3, n_components=3, topology=request.param,
                            n_init=2 if periodic else 1, random_state=0)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    return model, seq


@pytest.mark.parametrize("which", ["lpv", "seds"])
def test_streamlines(which, lpv, seds, lasa, out_dir):
    model = {"lpv": lpv, "seds": seds}[which]
    out = plot_streamlines(model, lasa.data, sequence_ids=lasa.sequence_ids)
    assert isinstance(out.streamlines, StreamplotSet)
    assert len(out.streamlines.lines.get_segments()) > 50
    assert len(out.demonstrations) == len(np.unique(lasa.sequence_ids))
    assert all(isinstance(line, Line2D) for line in out.demonstrations)
    assert isinstance(out.attractor, PathCollection)
    np.testing.assert_allclose(out.attractor.get_offsets()[0], model.attractor_)
    # the plotted region holds the data and the attractor
    x0, x1 = out.ax.get_xlim()
    assert x0 <= lasa.data[:, 0].min() and x1 >= lasa.data[:, 0].max()
    _save(out.ax.figure, out_dir, f"streamlines_{which}")


def test_streamlines_on_given_axes_without_data(lpv, out_dir):
    fig, ax = plt.subplots()
    out = plot_streamlines(lpv, ax=ax, extent=(-60, 20, -20, 60), n_grid=40,
                           color_by_speed=True)
    assert out.ax is ax
    assert out.demonstrations == []
    assert ax.get_xlim() == (-60, 20) and ax.get_ylim() == (-20, 60)
    _save(fig, out_dir, "streamlines_speed")


def test_activations(lpv, lasa, out_dir):
    out = plot_activations(lpv, lasa.data, sequence_ids=lasa.sequence_ids)
    assert isinstance(out.regions, QuadContourSet)
    assert len(out.ellipses) == lpv.n_components
    assert out.slice_label is None  # a 2-D state: the whole plane, nothing held fixed
    numbers = sorted(int(t.get_text()) for t in out.ax.texts)
    assert numbers == list(range(1, lpv.n_components + 1))  # components 1..C
    assert all(isinstance(e, Ellipse) for e in out.ellipses)
    np.testing.assert_allclose([e.center for e in out.ellipses], lpv.means_)
    np.testing.assert_allclose(out.means.get_offsets(), lpv.means_)
    assert len(out.colors) == lpv.n_components
    # the filled regions are those of predict_proba's argmax: check at the means,
    # where the own component usually dominates
    own = np.argmax(lpv.predict_proba(lpv.means_), axis=1)
    assert np.mean(own == np.arange(lpv.n_components)) >= 0.6
    _save(out.ax.figure, out_dir, "activations_lpv")


def test_sequencer_streamlines_and_activations(sequence, out_dir):
    model, seq = sequence
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    out = plot_streamlines(model, seq.data, sequence_ids=seq.sequence_ids, subtask=1,
                           ax=axes[0])
    np.testing.assert_allclose(out.attractor.get_offsets()[0], model.attractors_[1])
    act = plot_activations(model, subtask=2, ax=axes[1])
    np.testing.assert_allclose(act.means.get_offsets(), model.means_[2])
    _save(fig, out_dir, f"sequencer_subtask_fields_{model.topology}")
    with pytest.raises(ValueError, match="subtask"):
        plot_streamlines(model)
    with pytest.raises(ValueError, match="subtask"):
        plot_streamlines(model, subtask=3)


def test_subtasks(sequence, out_dir):
    model, seq = sequence
    out = plot_subtasks(model, seq.data, sequence_ids=seq.sequence_ids)
    S = model.n_subtasks
    assert len(out.axes) == len(out.streamlines) == len(out.attractors) == S
    assert all(isinstance(s, StreamplotSet) for s in out.streamlines)
    np.testing.assert_array_equal(out.labels,
                                  model.predict_subtasks(seq.data, seq.sequence_ids))
    for s in range(S):
        np.testing.assert_allclose(out.attractors[s].get_offsets()[0], model.attractors_[s])
        assert len(out.samples[s].get_offsets()) == np.sum(out.labels == s)
    if model.topology == "left-to-right":
        assert all(isinstance(t, QuadContourSet) for t in out.termination[:-1])
        assert out.termination[-1] is None
        assert "never terminates" in out.axes[-1].get_title()
    else:
        assert all(isinstance(t, QuadContourSet) for t in out.termination)
    # subtasks are numbered 1..S in the figures, as in the paper and the docs
    assert [a.get_title().split(" (")[0] for a in out.axes] == [
        f"subtask {s}" for s in range(1, S + 1)]
    _save(out.axes[0].figure, out_dir, f"subtasks_{model.topology}")


def test_subtasks_on_given_axes(sequence):
    model, _ = sequence
    fig, axes = plt.subplots(3, 1)
    out = plot_subtasks(model, ax=axes, n_grid=30)
    assert list(out.axes) == list(axes)
    assert out.labels is None and out.samples == []
    with pytest.raises(ValueError, match="n_subtasks=3"):
        plot_subtasks(model, ax=axes[:2])
    with pytest.raises(ValueError, match="levels"):
        plot_subtasks(model, levels=(0.0, 2.0))


def test_subtasks_needs_a_sequencer(lpv):
    with pytest.raises(TypeError, match="HMMLPVSequencer"):
        plot_subtasks(lpv)


def test_rollouts_coloured_by_subtask(sequence, out_dir):
    model, seq = sequence
    ids = seq.sequence_ids
    x0 = seq.data[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])][:3]
    rng = np.random.default_rng(0)
    push = np.zeros((3, 1500, 2))
    push[:, 250::250] = rng.normal(0, 8.0, size=push[:, 250::250].shape)
    traj, subtasks, corrected = model.simulate(x0, dt=0.02, n_steps=1500,
                                               perturbation=push)
    out = plot_rollouts(traj, subtasks, model=model, corrected=corrected, X=seq.data,
                        sequence_ids=ids)
    assert len(out.lines) == 3
    assert all(isinstance(lc, LineCollection) for lc in out.lines)
    colors = out.lines[0].get_colors()
    assert len(colors) == traj.shape[1] - 1
    # segments of different subtasks have different colours, equal subtasks equal ones
    first, last = 0, int(np.flatnonzero(subtasks[0, :-1] != subtasks[0, 0])[0])
    assert not np.allclose(colors[first], colors[last])
    np.testing.assert_allclose(colors[first], colors[1])
    assert len(out.corrections.get_offsets()) == corrected.sum()
    np.testing.assert_allclose(out.attractors.get_offsets(), model.attractors_)
    np.testing.assert_allclose(out.starts.get_offsets(), x0)
    assert len(out.demonstrations) == len(np.unique(ids))
    legend = [t.get_text() for t in out.ax.get_legend().get_texts()]
    assert legend[:3] == ["subtask 1", "subtask 2", "subtask 3"]
    _save(out.ax.figure, out_dir, f"rollouts_{model.topology}")


def test_rollouts_of_a_single_system(lpv, lasa, out_dir):
    starts = lasa.data[lasa.time == 0]
    paths = lpv.simulate(starts, dt=0.02, n_steps=400)
    out = plot_rollouts(paths, model=lpv, color="tab:purple")
    assert len(out.lines) == len(starts)
    assert out.corrections is None
    np.testing.assert_allclose(out.attractors.get_offsets()[0], lpv.attractor_)
    single = plot_rollouts(paths[0])
    assert len(single.lines) == 1 and single.attractors is None
    with pytest.raises(ValueError, match="trajectory"):
        plot_rollouts(np.zeros((2, 5, 4)))
    with pytest.raises(ValueError, match="3-D axes"):
        plot_rollouts(np.zeros((2, 5, 3)), ax=plt.subplots()[1])
    _save(out.ax.figure, out_dir, "rollouts_lpv")


def test_demonstrations(lasa, out_dir):
    out = plot_demonstrations(lasa.data, lasa.sequence_ids, color="tab:gray")
    assert len(out.lines) == len(np.unique(lasa.sequence_ids))
    assert len(plot_demonstrations(lasa.data).lines) == 1
    _save(out.ax.figure, out_dir, "demonstrations")


def test_rejects_unsupported_models():
    rng = np.random.default_rng(0)
    X3 = rng.uniform(-1, 1, size=(200, 3))
    model1 = StableLPVRegressor(n_components=2, random_state=0).fit(X3[:, :1], -X3[:, 0])
    with pytest.raises(ValueError, match="at least 2 dimensions"):
        plot_streamlines(model1)
    X = np.hstack([X3[:, :2], X3[:, 2:]])
    external = StableLPVRegressor(n_components=2, random_state=0).fit(X, -X[:, :2])
    with pytest.raises(ValueError, match="quasi-LPV"):
        plot_activations(external)
    model2 = StableLPVRegressor(n_components=2, random_state=0).fit(X[:, :2], -X[:, :2])
    with pytest.raises(ValueError, match="only for an HMMLPVSequencer"):
        plot_streamlines(model2, subtask=0)


def test_clear_error_without_matplotlib(monkeypatch, lpv):
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    with pytest.raises(ImportError, match=r"pip install '\.\[plot\]'"):
        plot_streamlines(lpv)


def test_plotted_fields_are_the_models(lpv, sequence, lasa):
    """The plots evaluate eq. 6 from the fitted attributes: check against the estimators."""
    from lpv_estimators.plotting._common import _check_model, _mixture_field

    v, h = _mixture_field(_check_model(lpv), lasa.data)
    np.testing.assert_allclose(v, lpv.predict(lasa.data), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(h, lpv.predict_proba(lasa.data), rtol=1e-9, atol=1e-12)
    model, seq = sequence
    per_subtask = model.policy_.evaluate(seq.data, seq.data)[0]
    for s in range(model.n_subtasks):
        v, _ = _mixture_field(_check_model(model, s), seq.data)
        np.testing.assert_allclose(v, per_subtask[:, s], rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------ 3-D states

ATTRACTOR_3D = np.array([1.0, -2.0, 0.5])


def _spiral_demos(attractor, starts, n_steps=150, dt=0.03, seed=0):
    """Demonstrations of a 3-D stable linear system that spirals into ``attractor``."""
    A = np.array([[1.0, -2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 0.8]])
    rng = np.random.default_rng(seed)
    X, Y, ids = [], [], []
    for k, x in enumerate(np.asarray(starts, dtype=float)):
        for _ in range(n_steps):
            v = -A @ (x - attractor)
            X.append(x.copy())
            Y.append(v + 0.01 * rng.standard_normal(3))
            ids.append(k)
            x = x + dt * v
    return np.array(X), np.array(Y), np.array(ids)


@pytest.fixture(scope="module")
def spiral3d():
    starts = ATTRACTOR_3D + np.array([[3.0, 0.0, 2.0], [-2.0, 2.5, -1.5], [0.5, -3.0, 2.5]])
    X, Y, ids = _spiral_demos(ATTRACTOR_3D, starts)
    model = StableLPVRegressor(n_components=3, random_state=0).fit(X, Y, sequence_ids=ids)
    return model, X, Y, ids


def test_3d_demonstrations(spiral3d, out_dir):
    _, X, _, ids = spiral3d
    out = plot_demonstrations(X, ids)
    assert out.ax.name == "3d"
    assert len(out.lines) == 3
    np.testing.assert_allclose(np.array(out.lines[0].get_data_3d()).T, X[ids == 0])
    assert out.ax.get_zlabel() == r"$\xi_3$"
    # the first two columns on ordinary axes, when asked for
    flat = plot_demonstrations(X, ids, n_state=2)
    assert flat.ax.name != "3d"
    np.testing.assert_allclose(np.array(flat.lines[0].get_data()).T, X[ids == 0, :2])
    with pytest.raises(ValueError, match="n_state"):
        plot_demonstrations(X, n_state=4)
    _save(out.ax.figure, out_dir, "demonstrations_3d")


def test_3d_rollouts(spiral3d, out_dir):
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    model, X, _, ids = spiral3d
    starts = X[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])]
    paths = model.simulate(starts, dt=0.03, n_steps=300, method="rk4")
    out = plot_rollouts(paths, model=model, X=X, sequence_ids=ids)
    assert out.ax.name == "3d"
    assert len(out.lines) == 3 and all(isinstance(lc, Line3DCollection) for lc in out.lines)
    assert len(out.demonstrations) == 3
    np.testing.assert_allclose(np.array(out.attractors._offsets3d).ravel(), model.attractor_)
    np.testing.assert_allclose(np.column_stack(out.starts._offsets3d), starts)
    # every rollout converges to the learned attractor
    assert np.linalg.norm(paths[:, -1] - model.attractor_, axis=1).max() < 0.05
    with pytest.raises(ValueError, match="2-D axes"):
        plot_rollouts(paths[..., :2], ax=out.ax)
    _save(out.ax.figure, out_dir, "rollouts_3d")


@pytest.mark.parametrize("dims", [(0, 1), (0, 2), (2, 1)])
def test_3d_streamlines_are_a_slice_through_the_attractor(spiral3d, dims, out_dir):
    model, X, _, ids = spiral3d
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    out = plot_streamlines(model, X, sequence_ids=ids, dims=dims, ax=axes[0], n_grid=40)
    act = plot_activations(model, X, sequence_ids=ids, dims=dims, ax=axes[1], n_grid=60)
    d = list(dims)
    (fixed,) = {0, 1, 2} - set(dims)
    assert out.dims == dims
    np.testing.assert_allclose(out.through, model.attractor_)
    np.testing.assert_allclose(out.attractor.get_offsets()[0], model.attractor_[d])
    assert f"xi_{fixed + 1}" in out.slice_label.get_text()
    assert f"{model.attractor_[fixed]:.3g}" in out.slice_label.get_text()
    assert out.ax.get_xlabel() == rf"$\xi_{dims[0] + 1}$"
    np.testing.assert_allclose(np.array(out.demonstrations[0].get_data()).T, X[ids == 0][:, d])
    assert len(out.streamlines.lines.get_segments()) > 20
    # the ellipses are the components' marginals on dims
    np.testing.assert_allclose([e.center for e in act.ellipses], model.means_[:, d])
    _save(fig, out_dir, f"streamlines_3d_slice_{dims[0]}{dims[1]}")


def test_3d_slice_evaluates_the_model_on_the_plane(spiral3d):
    """The plotted field at a point of the plane is the dims part of predict there."""
    from lpv_estimators.plotting._common import _check_model, _mixture_field, _Plane

    model, *_ = spiral3d
    plane = _Plane(3, (2, 0), model.attractor_)
    uv = np.array([[0.3, -1.0], [2.0, 4.0], [model.attractor_[2], model.attractor_[0]]])
    points = plane.lift(uv)
    np.testing.assert_allclose(points[:, 1], model.attractor_[1])
    np.testing.assert_allclose(points[:, [2, 0]], uv)
    v, _ = _mixture_field(_check_model(model), points)
    np.testing.assert_allclose(plane.project(v), model.predict(points)[:, [2, 0]],
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(plane.project(v)[2], 0.0, atol=1e-12)  # at the attractor
    through = model.attractor_ + [0.0, 1.5, 0.0]
    out = plot_streamlines(model, dims=(0, 2), through=through, n_grid=20)
    np.testing.assert_allclose(out.through, through)
    with pytest.raises(ValueError, match="dims"):
        plot_streamlines(model, dims=(0, 3))
    with pytest.raises(ValueError, match="dims"):
        plot_streamlines(model, dims=(1, 1))
    with pytest.raises(ValueError, match="through"):
        plot_streamlines(model, through=[0.0, 1.0])


def test_3d_sequence(out_dir):
    """A 3-D two-subtask sequence: subtasks, slices and coloured 3-D rollouts."""
    a1, a2 = np.array([2.0, 0.0, 1.0]), np.array([-1.0, 2.0, -1.0])
    rng = np.random.default_rng(1)
    X, Y, ids = [], [], []
    for k in range(4):
        start = np.array([5.0, -3.0, 3.0]) + rng.normal(0, 0.3, 3)
        X1, Y1, _ = _spiral_demos(a1, [start], n_steps=120, seed=k)
        X2, Y2, _ = _spiral_demos(a2, [X1[-1]], n_steps=120, seed=10 + k)
        X += [X1, X2]
        Y += [Y1, Y2]
        ids += [np.full(240, k)]
    X, Y, ids = np.vstack(X), np.vstack(Y), np.concatenate(ids)
    model = HMMLPVSequencer(n_subtasks=2, n_components=2, random_state=0)
    model.fit(X, Y, sequence_ids=ids)
    sub = plot_subtasks(model, X, sequence_ids=ids, dims=(0, 2), n_grid=30)
    assert [a.get_title().split(" (")[0] for a in sub.axes] == ["subtask 1", "subtask 2"]
    for s in range(2):
        np.testing.assert_allclose(sub.attractors[s].get_offsets()[0],
                                   model.attractors_[s][[0, 2]])
    _save(sub.axes[0].figure, out_dir, "subtasks_3d_slice")
    traj, subtasks, corrected = model.simulate(X[:1], dt=0.03, n_steps=600)
    out = plot_rollouts(traj, subtasks, model=model, corrected=corrected, X=X,
                        sequence_ids=ids)
    assert out.ax.name == "3d"
    assert len(out.lines[0].get_colors()) == 600  # one segment per step
    legend = [t.get_text() for t in out.ax.get_legend().get_texts()]
    assert legend[:2] == ["subtask 1", "subtask 2"]
    np.testing.assert_allclose(np.column_stack(out.attractors._offsets3d),
                               model.attractors_)
    _save(out.ax.figure, out_dir, "rollouts_3d_sequence")
