import os

# The suite runs in parallel processes (``pytest -n auto --dist loadfile``, as the README
# says): one BLAS thread each, or the processes' BLAS threads contend for the two cores
# (the fits' matrices are small, so BLAS threads buy nothing here). Set before numpy
# loads, and for the examples' and the dask workers' child processes, which inherit it.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

threadpool_limits(1)  # where a plugin loaded numpy before this file


def integrate_quasi_lpv(A, attractor, centers, widths, x0, dt, n_steps):
    """Integrate a known stable quasi-LPV system with Gaussian activations."""
    xs = [np.asarray(x0, dtype=float)]
    vs = []
    for _ in range(n_steps):
        x = xs[-1]
        logits = -0.5 * np.sum((x - centers) ** 2, axis=1) / widths ** 2
        h = np.exp(logits - logits.max())
        h /= h.sum()
        v = -np.einsum("c,cij,j->i", h, A, x - attractor)
        vs.append(v)
        xs.append(x + dt * v)
    return np.array(xs[:-1]), np.array(vs)


def lasa_with_a_turning_tool(shape, subsample):
    """A LASA shape's planar paths as poses whose tool turns 120 degrees as the remaining
    path shrinks: ``(lasa, X, y, sequence_ids)``, ``y`` the twists of
    :func:`~lpv_estimators.pose_velocities`."""
    from scipy.spatial.transform import Rotation

    from lpv_estimators import pose_velocities
    from lpv_estimators.datasets import load_lasa

    lasa = load_lasa(shape, subsample=subsample)
    axis = np.array([0.2, 0.3, 1.0]) / np.linalg.norm([0.2, 0.3, 1.0])
    X, y = [], []
    for k in np.unique(lasa.sequence_ids):
        rows = lasa.sequence_ids == k
        p = np.c_[lasa.data[rows], np.zeros(rows.sum())]
        step = np.linalg.norm(np.diff(p, axis=0), axis=1)
        remaining = np.r_[np.cumsum(step[::-1])[::-1], 0.0] / step.sum()
        q = Rotation.from_rotvec(np.radians(120) * remaining[:, None] * axis).as_quat()
        pose = np.hstack([p, q])
        X.append(pose)
        y.append(pose_velocities(pose, lasa.time[rows]))
    return lasa, np.vstack(X), np.vstack(y), lasa.sequence_ids


@pytest.fixture(scope="session")
def known_system_3d():
    """Noisy samples of a known stable 3-D quasi-LPV system."""
    rng = np.random.default_rng(42)
    attractor = np.array([1.5, -2.0, 0.5])
    A = np.array([
        [[2.0, 1.0, 0.0], [-1.0, 1.5, 0.0], [0.0, 0.0, 1.0]],
        [[1.0, 0.0, 0.5], [0.0, 2.0, -1.0], [-0.5, 1.0, 1.5]],
    ])
    centers = attractor + np.array([[3.0, 0.0, 0.0], [-3.0, 2.0, 1.0]])
    X, V, ids = [], [], []
    for k in range(8):
        x0 = attractor + rng.uniform(-6, 6, size=3)
        x, v = integrate_quasi_lpv(A, attractor, centers, 2.5, x0, 0.01, 300)
        X.append(x)
        V.append(v + 0.02 * rng.standard_normal(v.shape))
        ids.append(np.full(len(x), k))
    return dict(X=np.vstack(X), y=np.vstack(V), ids=np.concatenate(ids),
                attractor=attractor, A=A, centers=centers)
