"""Task sequences built without ``make_lasa_sequence``, the way a new user would.

Each segment is one LASA demonstration (``load_lasa``) mapped by a similarity
of the plane (rotation, uniform scale, translation, as a 2x2 matrix) that
sends its first sample to waypoint ``k`` and its last sample to waypoint
``k + 1``; every ``every``-th sample is kept from the first one on, so a
segment's last sample (LASA's only sample exactly at rest) is kept only when
the demo length allows it. The waypoints are an irregular polygon (not
``make_lasa_sequence``'s regular one); which LASA demo goes where is drawn
per route position as a permutation (no two chains share a LASA demo there,
as recordings would not). The benchmark and the tests use these chains to check that the
segmentation holds on data built independently of the package's generator.
"""

import numpy as np
from sklearn.utils import Bunch

from lpv_estimators.datasets import load_lasa

__all__ = ["chain_lasa_demos", "irregular_waypoints"]


def irregular_waypoints(n_points, *, radius=45.0, seed=0):
    """``n_points`` waypoints on a jittered circle (angles and radii +-20%)."""
    rng = np.random.default_rng(seed + 1000)
    angles = 2 * np.pi * (np.arange(n_points) + rng.uniform(-0.2, 0.2, n_points)) / n_points
    radii = radius * rng.uniform(0.8, 1.2, n_points)
    return np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])


def _similarity_matrix(p0, p1, q0, q1):
    """``M, b`` with ``M p0 + b = q0``, ``M p1 + b = q1``, ``M`` a scaled rotation."""
    u, v = p1 - p0, q1 - q0
    scale = np.linalg.norm(v) / np.linalg.norm(u)
    angle = np.arctan2(v[1], v[0]) - np.arctan2(u[1], u[0])
    c, s = np.cos(angle), np.sin(angle)
    M = scale * np.array([[c, -s], [s, c]])
    return M, q0 - M @ p0


def chain_lasa_demos(shapes, *, periodic=False, n_cycles=2, every=4, n_demos=7, seed=0):
    """Chain LASA demonstrations through waypoints.

    Parameters
    ----------
    shapes : list of str
        One LASA shape per subtask.
    periodic : bool
        True: the subtasks repeat ``n_cycles`` times through ``len(shapes)``
        waypoints (subtask ``k`` ends at waypoint ``k``); False: ``len(shapes)
        + 1`` waypoints, the first one the start.
    every : int
        Keep every ``every``-th sample of each segment, from its first one.
    n_demos : int
        Demonstrations (each LASA shape has 7).
    seed : int
        Which LASA demo is used for which segment (a permutation of the 7 per
        route position) and the waypoints' jitter.

    Returns
    -------
    Bunch
        ``data``, ``target``, ``sequence_ids``, ``subtasks``, ``time``,
        ``attractors``, ``periodic`` as ``make_lasa_sequence`` returns them.
    """
    S = len(shapes)
    rng = np.random.default_rng(seed)
    demos = {}
    for name in set(shapes):
        lasa = load_lasa(name)
        demos[name] = [(lasa.data[lasa.sequence_ids == j], lasa.target[lasa.sequence_ids == j],
                        lasa.time[lasa.sequence_ids == j]) for j in range(7)]
    points = irregular_waypoints(S if periodic else S + 1, seed=seed)
    if periodic:
        attractors = points
        route = [((k - 1) % S, k) for k in range(S)] * n_cycles
    else:
        attractors = points[1:]
        route = [(k, k + 1) for k in range(S)]
    pairing = [rng.permutation(7)[:n_demos] for _ in route]
    X, V, ids, labels, times = [], [], [], [], []
    for d in range(n_demos):
        t_offset = 0.0
        for r, (start, end) in enumerate(route):
            k = end if periodic else start
            pos, vel, time = demos[shapes[k]][pairing[r][d]]
            M, b = _similarity_matrix(pos[0], pos[-1], points[start], points[end])
            X.append(pos[::every] @ M.T + b)
            V.append(vel[::every] @ M.T)
            labels.append(np.full(len(X[-1]), k))
            ids.append(np.full(len(X[-1]), d))
            # each segment on its own LASA clock, one step after the previous one
            step = time[every] - time[0] if len(time) > every else 0.0
            times.append(time[::every] - time[0] + t_offset)
            t_offset = times[-1][-1] + step
    return Bunch(data=np.vstack(X), target=np.vstack(V), sequence_ids=np.concatenate(ids),
                 subtasks=np.concatenate(labels), time=np.concatenate(times),
                 attractors=attractors, shapes=list(shapes), periodic=bool(periodic))
