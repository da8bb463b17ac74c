"""Smoke tests: every script in examples/ runs headless and quickly."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
# files each example writes with --output
FIGURES = {
    "plot_lasa_shape.py": ["lasa_CShape.png"],
    "own_demonstrations.py": ["own_demonstrations_3d.png"],
    "task_sequence.py": ["task_sequence_subtasks.png", "task_sequence_rollouts.png"],
    "seds_vs_lpv.py": ["seds_vs_lpv_Angle.png"],
    "export_policy.py": ["sshape_policy.json", "sequence_policy.json"],
    "model_selection.py": [],
    "dask_grid_search.py": [],  # prints its search results, writes no file
}
# optional packages an example needs beyond the "test" extra
REQUIRES = {"dask_grid_search.py": "distributed"}


def _run(args, cwd, extra_env=None):
    env = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1", **(extra_env or {}))
    # a hung example fails through the timeout; its speed is not asserted here
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=180)


def test_every_example_is_listed():
    assert {p.name for p in EXAMPLES} <= set(FIGURES)


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    pytest.importorskip("matplotlib")
    if script.name in REQUIRES:
        pytest.importorskip(REQUIRES[script.name])
    result = _run([script, "--output", tmp_path], cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip(), "examples print what they found"
    assert "Traceback" not in result.stderr
    for name in FIGURES[script.name]:
        assert (tmp_path / name).stat().st_size > 1000, name
        # every file written is named by its full path in the output
        assert str((tmp_path / name).resolve()) in result.stdout, name


def test_headless_without_output_saves_and_prints_the_path(tmp_path):
    """With no display, plt.show() would do nothing: the figure is saved here instead."""
    pytest.importorskip("matplotlib")
    result = _run([ROOT / "examples" / "seds_vs_lpv.py"], cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    saved = tmp_path / "seds_vs_lpv_Angle.png"
    assert saved.stat().st_size > 1000
    assert "No display" in result.stdout
    assert str(saved.resolve()) in result.stdout


def test_export_policy_keeps_its_files(tmp_path):
    """The files the example names still exist after it exits (./policies by default)."""
    result = _run([ROOT / "examples" / "export_policy.py"], cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    named = re.findall(r"^(\S+\.json):", result.stdout, flags=re.MULTILINE)
    assert len(named) == 2
    for path in map(Path, named):
        assert path.is_absolute() and path.parent == (tmp_path / "policies").resolve()
        assert path.stat().st_size > 1000
