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
    return StableLPVRegressor(n_components=5, random_state=0).fit(lasa.data, lasa.target)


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
        plot_rollouts(np.zeros((2, 5, 3)))
    _save(out.ax.figure, out_dir, "rollouts_lpv")


def test_demonstrations(lasa, out_dir):
    out = plot_demonstrations(lasa.data, lasa.sequence_ids, color="tab:gray")
    assert len(out.lines) == len(np.unique(lasa.sequence_ids))
    assert len(plot_demonstrations(lasa.data).lines) == 1
    _save(out.ax.figure, out_dir, "demonstrations")


def test_rejects_unsupported_models():
    rng = np.random.default_rng(0)
    X3 = rng.uniform(-1, 1, size=(200, 3))
    model3 = StableLPVRegressor(n_components=2, random_state=0).fit(X3, -X3)
    with pytest.raises(ValueError, match="2-D state"):
        plot_streamlines(model3)
    X = np.hstack([X3[:, :2], X3[:, 2:]])
    external = StableLPVRegressor(n_components=2, random_state=0).fit(X, -X[:, :2])
    with pytest.raises(ValueError, match="quasi-LPV"):
        plot_activations(external)
    model2 = StableLPVRegressor(n_components=2, random_state=0).fit(X[:, :2], -X[:, :2])
    with pytest.raises(ValueError, match="only for an HMMLPVSequencer"):
        plot_streamlines(model2, subtask=0)


def test_clear_error_without_matplotlib(monkeypatch, lpv):
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    with pytest.raises(ImportError, match=r"lpv-estimators\[plot\]"):
        plot_streamlines(lpv)


def test_plotted_fields_are_the_models(lpv, sequence, lasa):
    """The plots evaluate eq. 6 from the fitted attributes: check against the estimators."""
    from lpv_estimators.plotting import _check_model, _mixture_field

    v, h = _mixture_field(_check_model(lpv), lasa.data)
    np.testing.assert_allclose(v, lpv.predict(lasa.data), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(h, lpv.predict_proba(lasa.data), rtol=1e-9, atol=1e-12)
    model, seq = sequence
    per_subtask = model.policy_.evaluate(seq.data, seq.data)[0]
    for s in range(model.n_subtasks):
        v, _ = _mixture_field(_check_model(model, s), seq.data)
        np.testing.assert_allclose(v, per_subtask[:, s], rtol=1e-9, atol=1e-9)
