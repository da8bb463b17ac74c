"""The 3-D robot demonstrations of the ds-opt datasets (``datasets/3D_*.mat``).

penn-figueroa-lab/ds-opt-py ships kinesthetic KUKA LWR demonstrations as
MATLAB files: ``data`` is a cell array of ``(6, T)`` arrays (position in m,
then velocity in m/s) and ``dt`` the sampling step (absent from some files).
They are not part of this repository; fetch the repository and pass its
``datasets`` folder::

    git clone https://github.com/penn-figueroa-lab/ds-opt-py /work/peers/ds-opt-py
    python benchmarks/lyapunov_step.py --kuka /work/peers/ds-opt-py/datasets
"""

from pathlib import Path

import numpy as np
import scipy.io

KUKA_TASKS = ("3D_Cshape_bottom", "3D_Cshape_top", "3D_sink", "3D_viapoint_1",
              "3D_viapoint_2", "3D_viapoint_3")


def load_dsopt_demos(path):
    """``[(X, y, t), ...]`` in mm, mm/s and s, one per demonstration of a ``.mat`` file.

    Where the file has no ``dt``, it is the median of ``|x_{t+1} - x_t| /
    |x_dot_t|``: the step that turns the recorded velocities into the
    recorded displacements.
    """
    raw = scipy.io.loadmat(path)
    arrays = [np.asarray(cell[0], dtype=float) for cell in raw["data"]]
    if "dt" in raw:
        dt = float(np.ravel(raw["dt"])[0])
    else:
        ratios = [np.linalg.norm(np.diff(a[:3], axis=1), axis=0)
                  / np.maximum(np.linalg.norm(a[3:6, :-1], axis=0), 1e-12) for a in arrays]
        dt = float(np.median(np.concatenate(ratios)))
    return [(1000.0 * a[:3].T, 1000.0 * a[3:6].T, dt * np.arange(a.shape[1])) for a in arrays]


def kuka_tasks(folder):
    """``{task: demos}`` for the :data:`KUKA_TASKS` found in ``folder``."""
    folder = Path(folder)
    return {name: load_dsopt_demos(folder / f"{name}.mat") for name in KUKA_TASKS
            if (folder / f"{name}.mat").exists()}


def kuka_protocols(demos):
    """``(protocol, train, test)`` of the KUKA benchmarks: ``full`` fits and measures every
    demo; ``split`` fits the even demos and measures the odd ones."""
    return (("full", demos, demos), ("split", demos[0::2], demos[1::2]))
