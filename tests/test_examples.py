"""Smoke tests: every script in examples/ runs headless and quickly."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
# figures each example writes with --output
FIGURES = {
    "plot_lasa_shape.py": ["lasa_CShape.png"],
    "task_sequence.py": ["task_sequence_subtasks.png", "task_sequence_rollouts.png"],
    "seds_vs_lpv.py": ["seds_vs_lpv_Angle.png"],
    "export_policy.py": ["sshape_policy.json", "sequence_policy.json"],
    "model_selection.py": [],
}


def test_every_example_is_listed():
    assert {p.name for p in EXAMPLES} == set(FIGURES)


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    pytest.importorskip("matplotlib")
    env = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1")
    t0 = time.perf_counter()
    result = subprocess.run(
        [sys.executable, str(script), "--output", str(tmp_path)],
        capture_output=True, text=True, cwd=tmp_path, env=env, timeout=180,
    )
    elapsed = time.perf_counter() - t0
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip(), "examples print what they found"
    assert "Traceback" not in result.stderr
    for name in FIGURES[script.name]:
        assert (tmp_path / name).stat().st_size > 1000, name
    # the budget is 30 s on an idle machine; leave room for a loaded CI runner
    assert elapsed < 90, f"{script.name} took {elapsed:.0f} s"
