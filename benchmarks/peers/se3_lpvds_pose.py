r"""Peer adapter: SE(3) LPV-DS (SunannnSun/se3_lpvds, Sun & Figueroa 2024) on pose demos.

The peer is *not* part of this repository; point ``repo_dir`` / ``--repo`` at a
checkout of https://github.com/SunannnSun/se3_lpvds (its ``src/`` package is
imported from there, its files are not modified). Its dependencies besides
numpy/scipy are scikit-learn, cvxpy (with clarabel) and matplotlib::

    OPENBLAS_NUM_THREADS=1 python benchmarks/peers/se3_lpvds_pose.py \
        --repo /path/to/se3_lpvds --data /path/to/se3_lpvds/dataset/clfd --task pouring

Pipeline (the peer's ``main.py`` without its ``pre_process``): ``compute_output``,
``extract_state`` (goal = the first demonstration's last pose),
``rollout_list``, ``se3_class(..., dt, K_init=k_init).begin()`` (its
``BayesianGaussianMixture`` clustering on position + log-map orientation, then
the cvxpy solves for the A_k of position, orientation and the orientation's
dual cover), and rollouts with ``se3_class._step``. ``dt`` handed to
``se3_class`` is the mean sampling interval of the data, pooled over the demos
(the peer's loaders take that of the first demo; identical for clfd).

Substitutions, local to each call:

* the peer solves with ``solver=cp.MOSEK``, for which there is no licence:
  ``cvxpy.Problem.solve`` is wrapped while it runs so that a MOSEK request goes
  to CLARABEL (also interior point); the statuses are returned;
* its ``src/util/plot_tools.py`` imports ``dtw`` (dtw-python) at import time
  but none of the functions called here use it: when ``dtw`` is not installed
  a stand-in module (whose ``dtw`` raises) is put in ``sys.modules`` for the
  import only; dtw-python is not installed by this adapter;
* the checkout is put on ``sys.path`` only for the import of ``src``; the
  matplotlib rc change made by ``plot_tools`` at import is undone, the
  ``np.seterr`` made by its ``quat_tools`` is confined to the call, its prints
  are swallowed and ``begin()`` writes its ``output.json`` to a temporary
  directory instead of the checkout.

Determinism: the peer's ``gmm_class`` fixes ``random_state=2`` for its
``BayesianGaussianMixture`` (not configurable without editing it, and not
needed); nothing else is random.
"""

import argparse
import contextlib
import importlib
import importlib.util
import io
import os
import sys
import tempfile
import time
import types
import warnings
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation as R

CLFD_TASKS = ("bottle2shelf", "openbox", "platestandingtolying", "pouring")
CLFD_DURATION = 10.0  # seconds per clfd demonstration, as the peer's loader assumes
SAVGOL_WINDOW, SAVGOL_ORDER = 80, 2
N_TIMED_STEPS = 200


def _stand_in_dtw():
    """Module ``dtw`` whose ``dtw`` function raises (never called by this adapter)."""
    module = types.ModuleType("dtw")

    def dtw(*args, **kwargs):
        raise NotImplementedError("dtw-python is not installed (stand-in module)")

    module.dtw = dtw
    return module


def _load_peer(repo_dir):
    """Import ``src.se3_class`` and ``src.util.process_tools`` from a checkout.

    Parameters
    ----------
    repo_dir : str or path-like
        Checkout of se3_lpvds (holds ``src/se3_class.py``).

    Returns
    -------
    se3_class : type
    process_tools : module
    """
    repo_dir = str(Path(repo_dir).resolve())
    src_dir = os.path.join(repo_dir, "src")
    if not os.path.isfile(os.path.join(src_dir, "se3_class.py")):
        raise FileNotFoundError(f"no src/se3_class.py under {repo_dir}")
    loaded = sys.modules.get("src")
    if loaded is not None:
        paths = [os.path.realpath(p) for p in getattr(loaded, "__path__", [])]
        if os.path.realpath(src_dir) not in paths:
            raise RuntimeError(f"a different package 'src' is already imported: {paths}")

    import matplotlib

    stand_in = None
    if "dtw" not in sys.modules and importlib.util.find_spec("dtw") is None:
        stand_in = sys.modules["dtw"] = _stand_in_dtw()
    sys.path.insert(0, repo_dir)
    try:
        with matplotlib.rc_context():  # plot_tools sets a global font at import
            se3_module = importlib.import_module("src.se3_class")
            process_tools = importlib.import_module("src.util.process_tools")
    finally:
        sys.path.remove(repo_dir)
        if stand_in is not None and sys.modules.get("dtw") is stand_in:
            del sys.modules["dtw"]
    return se3_module.se3_class, process_tools


@contextlib.contextmanager
def _clarabel_for_mosek(statuses):
    """Send ``Problem.solve(solver=MOSEK)`` to CLARABEL; append each status to ``statuses``."""
    import cvxpy as cp

    original = cp.Problem.solve

    def solve(self, *args, **kwargs):
        if str(kwargs.get("solver", "")).upper() == cp.MOSEK:
            kwargs["solver"] = cp.CLARABEL
        try:
            return original(self, *args, **kwargs)
        finally:
            statuses.append(self.status)

    cp.Problem.solve = solve
    try:
        yield
    finally:
        cp.Problem.solve = original


@contextlib.contextmanager
def _quiet(caught):
    """Swallow stdout, confine ``np.seterr`` changes, record warning messages in ``caught``."""
    with contextlib.redirect_stdout(io.StringIO()), np.errstate(), \
            warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            caught.extend(f"{w.category.__name__}: {w.message}" for w in records)


def _pose(p, q):
    """(7,) array: position, quaternion scalar-last, from a (1, 3) array and a Rotation."""
    return np.concatenate([np.ravel(p), q.as_quat()])


def fit_and_rollout(repo_dir, positions, quaternions, times, *, k_init=4, step_size=None,
                    starts=None, n_steps=0):
    """Fit se3_lpvds on pose demonstrations and roll it out from each demo's start.

    Parameters
    ----------
    repo_dir : str or path-like
        Checkout of SunannnSun/se3_lpvds.
    positions : list of ndarray, shape (T_l, 3)
    quaternions : list of ndarray, shape (T_l, 4)
        Unit quaternions, scalar-last (scipy's ``as_quat`` order).
    times : list of ndarray, shape (T_l,)
        Time stamps in seconds.
    k_init : int, default=4
        ``K_init`` of ``se3_class`` (components of its Bayesian GMM).
    step_size : float, optional
        Integration step of ``_step``; default the data's mean sampling interval.
    starts : ndarray of shape (k, 7), optional
        Further start poses (scalar-last), each rolled out for ``n_steps``.
    n_steps : int, default=0

    Returns
    -------
    dict
        ``fit_time`` : float, seconds of ``se3_class(...)`` + ``begin()``;
        ``rollouts`` : list of ndarray (T_l, 7), [position, quaternion
        scalar-last], from each demo's first pose, ``T_l - 1`` steps of
        ``_step`` (no early stop); ``goal`` : ndarray (7,), the goal pose given
        to se3_lpvds (the first demo's last pose); ``velocity_time`` : float,
        median seconds of one ``_step`` call over 200 calls integrated from the
        first demo's start. Also ``K`` (number of components kept),
        ``solver_status`` (the three cvxpy statuses) and ``warnings``
        (messages raised during fit and rollouts); ``start_rollouts`` : ndarray
        (k, n_steps + 1, 7) from ``starts`` (None without).

    Notes
    -----
    The demonstrations must already be pre-processed (common end pose, e.g.
    by :func:`preprocess_clfd`); the peer's ``pre_process`` is not called.
    """
    se3_class, process_tools = _load_peer(repo_dir)
    p_list = [np.asarray(p, dtype=float).reshape(-1, 3) for p in positions]
    q_list = [[R.from_quat(q) for q in np.asarray(qs, dtype=float)] for qs in quaternions]
    t_list = [np.asarray(t, dtype=float).ravel() for t in times]
    if not (len(p_list) == len(q_list) == len(t_list)) or any(
            len(p) != len(q) or len(p) != len(t) for p, q, t in zip(p_list, q_list, t_list)):
        raise ValueError("positions, quaternions and times must match in number and length")
    dt = float(np.mean(np.concatenate([np.diff(t) for t in t_list])))
    step = dt if step_size is None else float(step_size)

    statuses, caught = [], []
    with _quiet(caught), _clarabel_for_mosek(statuses), tempfile.TemporaryDirectory() as tmp:
        p_out, q_out = process_tools.compute_output(p_list, q_list, t_list)
        _, _, p_att, q_att = process_tools.extract_state(p_list, q_list)
        # rollout_list extends its first inner lists in place: hand it copies
        p_in, q_in, p_out, q_out = process_tools.rollout_list(
            list(p_list), [list(q) for q in q_list], p_out, [list(q) for q in q_out])

        t0 = time.perf_counter()
        model = se3_class(p_in, q_in, p_out, q_out, p_att, q_att, dt, K_init=k_init)
        model.output_path = os.path.join(tmp, "output.json")
        model.begin()
        fit_time = time.perf_counter() - t0

        def rollout(p, q, length):
            path = np.empty((length, 7))
            path[0] = _pose(p, q)
            for i in range(1, length):
                p, q, *_ = model._step(p, q, step)
                path[i] = _pose(p, q)
            return path

        rollouts = [rollout(p_demo[:1], q_demo[0], len(p_demo))
                    for p_demo, q_demo in zip(p_list, q_list)]
        start_rollouts = None if starts is None else np.array([
            rollout(np.asarray(x[:3], dtype=float)[None], R.from_quat(x[3:]), n_steps + 1)
            for x in np.asarray(starts, dtype=float)])

        p, q = p_list[0][:1], q_list[0][0]
        durations = np.empty(N_TIMED_STEPS)
        for i in range(N_TIMED_STEPS):
            t0 = time.perf_counter()
            p, q, *_ = model._step(p, q, step)
            durations[i] = time.perf_counter() - t0

    return dict(fit_time=fit_time, rollouts=rollouts, goal=_pose(p_att, q_att),
                velocity_time=float(np.median(durations)), K=int(model.K),
                start_rollouts=start_rollouts,
                solver_status=statuses, warnings=sorted(set(caught)))


def preprocess_clfd(array_scalar_first, *, every=4):
    """Pre-process one clfd task array as the peer's pipeline intends.

    Savitzky-Golay smoothing of the positions (window 80, order 2, mode
    ``'nearest'``) at the full rate, then every ``every``-th sample, then each
    demo is shifted so that its last position is the mean last position and
    its orientations are left-multiplied by ``q_mean_end * q_end_l^{-1}`` (scipy
    ``Rotation.mean``), so all demos end at the same pose. Times are
    ``linspace(0, 10, T, endpoint=False)`` (the data has no time stamps),
    subsampled alike.

    Parameters
    ----------
    array_scalar_first : ndarray, shape (L, T, 7)
        Position, then unit quaternion scalar-first (w, x, y, z).
    every : int, default=4
        Subsampling step.

    Returns
    -------
    positions : list of ndarray, shape (T', 3)
    quaternions : list of ndarray, shape (T', 4)
        Scalar-last.
    times : list of ndarray, shape (T',)
    """
    data = np.asarray(array_scalar_first, dtype=float)
    if data.ndim != 3 or data.shape[2] != 7:
        raise ValueError(f"expected shape (L, T, 7), got {data.shape}")
    n_samples = data.shape[1]
    pos = savgol_filter(data[:, :, :3], SAVGOL_WINDOW, SAVGOL_ORDER, axis=1, mode="nearest")
    pos = pos[:, ::every]
    quat = data[:, ::every][:, :, [4, 5, 6, 3]]
    t = np.linspace(0.0, CLFD_DURATION, n_samples, endpoint=False)[::every]

    p_end = pos[:, -1]
    p_mean = p_end.mean(axis=0)
    q_end = R.from_quat(quat[:, -1])
    q_mean = q_end.mean()
    positions = [pos[l] + (p_mean - p_end[l]) for l in range(len(pos))]
    quaternions = [(q_mean * q_end[l].inv() * R.from_quat(quat[l])).as_quat()
                   for l in range(len(quat))]
    return positions, quaternions, [t.copy() for _ in positions]


def _angle_deg(q_a, q_b):
    """Rotation angle in degrees between two scalar-last quaternions."""
    return float(np.degrees((R.from_quat(q_a).inv() * R.from_quat(q_b)).magnitude()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", required=True, help="checkout of SunannnSun/se3_lpvds")
    ap.add_argument("--data", required=True, help="its dataset/clfd folder (TASK.npy files)")
    ap.add_argument("--task", required=True, choices=CLFD_TASKS)
    ap.add_argument("--every", type=int, default=4, help="subsampling step (default 4)")
    ap.add_argument("--k-init", type=int, default=4, help="K_init of se3_class (default 4)")
    args = ap.parse_args(argv)

    positions, quaternions, times = preprocess_clfd(
        np.load(os.path.join(args.data, f"{args.task}.npy")), every=args.every)
    res = fit_and_rollout(args.repo, positions, quaternions, times, k_init=args.k_init)
    goal = res["goal"]
    print(f"{args.task}: {len(positions)} demos x {len(times[0])} samples, K = {res['K']}, "
          f"solver status {res['solver_status']}")
    print(f"fit time {res['fit_time']:.3f} s, one _step {1e3 * res['velocity_time']:.3f} ms")
    for l, path in enumerate(res["rollouts"]):
        err = np.linalg.norm(path[-1, :3] - goal[:3])
        print(f"demo {l}: final position error {err:.4g} (data units), "
              f"angle to goal {_angle_deg(path[-1, 3:], goal[3:]):.3f} deg"
              + ("  [NaN in rollout]" if np.isnan(path).any() else ""))
    for message in res["warnings"]:
        print("warning:", message)


if __name__ == "__main__":
    main()
