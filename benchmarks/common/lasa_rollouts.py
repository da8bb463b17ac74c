"""Rollouts of a fitted LASA model and the benchmark's rollout measures.

Everything here works from the public surface of a fitted estimator
(``policy_``, ``predict``, ``attractor_``) and one shape's demonstrations:

* :func:`stack_demos`: the demos' rows stacked, with their sequence ids;
* :func:`rollouts`: RK4 rollouts from every demo's start, each at the demo's
  own time step for the demo's length (DTW and swept area compare them with
  the demos point by point); :func:`mean_dtw`: their mean DTW;
* :func:`arrival_ratios`: first arrival within ``CONVERGENCE_TOL`` mm of the
  attractor (explicit Euler) divided by the demo's duration;
* :func:`far_starts` / :func:`far_start_metrics`: 3 starts ``FAR_DISTANCE`` mm
  outside the training states' bounding box, integrated with LSODA;
* :func:`rollout_metrics`: DTW, swept area, convergence and arrival ratio of
  one fit, as CSV fields.
"""

import numpy as np

from lpv_estimators.metrics import swept_error_area
from lpv_estimators.policy.rollout import euler_step, rk4_step

from .checks import path_dtw

ROLLOUT_HORIZON = 10.0  # convergence: integrate on (LSODA) for this many demo durations
CONVERGENCE_TOL = 1.0  # mm from the model's attractor
ARRIVAL_HORIZON = 20.0  # arrival ratio: Euler rollouts for at most this many demo durations
FAR_DISTANCE = 150.0  # mm beyond the training states' bounding box


def demo_arrays(lasa, which):
    """``[(X, y, t), ...]`` of the demos ``which`` (indices into ``lasa.sequence_ids``)."""
    out = []
    for k in which:
        m = lasa.sequence_ids == k
        out.append((lasa.data[m], lasa.target[m], lasa.time[m]))
    return out


def stack_demos(demos):
    """``(X, y, sequence_ids)``: the rows of ``[(X, y, t), ...]`` one demo under another."""
    X = np.vstack([d[0] for d in demos])
    y = np.vstack([d[1] for d in demos])
    return X, y, np.concatenate([np.full(len(d[0]), k) for k, d in enumerate(demos)])


def _velocity_fn(model):
    # The fitted policy's batched velocity (the quasi-LPV dynamics that
    # ``simulate`` integrates) skips predict's per-call input validation, which
    # dominates for a handful of states per step.
    policy = model.policy_
    if not policy.is_quasi_lpv:
        return model.predict
    return lambda x: policy.velocity(x, x)


def rollouts(model, demos):
    """RK4 rollouts from every demo's start, each at its own time step, for its length.

    Returns a list of arrays, one ``(len(demo), n_state)`` rollout per demo.
    ``simulate`` takes one time step for all starts; LASA demos of one shape
    have time steps up to 40% apart, hence this per-row integrator.
    """
    f = _velocity_fn(model)
    x = np.array([d[0][0] for d in demos], dtype=float)
    dt = np.array([float(np.median(np.diff(d[2]))) for d in demos])[:, None]
    n = max(len(d[0]) for d in demos)
    path = np.empty((n, len(demos), x.shape[1]))
    path[0] = x
    with np.errstate(all="ignore"):
        for t in range(1, n):
            x = rk4_step(f, x, dt)
            if not np.all(np.isfinite(x)):
                x = np.where(np.isfinite(x), x, np.inf)
            path[t] = x
    return [path[:len(d[0]), i] for i, d in enumerate(demos)]


def mean_dtw(model, demos):
    """The mean DTW of the rollouts from the demos' starts, and the rollouts."""
    paths = rollouts(model, demos)
    return float(np.mean([path_dtw(x, p) for (x, _, _), p in zip(demos, paths)])), paths


def _settle(model, x0, horizon, stop_within=None):
    """Integrate from ``x0`` (n_starts, n) for ``horizon`` seconds (LSODA); the end states.

    With ``stop_within`` (mm), integration stops early once every state is
    within that distance of the model's attractor.
    """
    from scipy.integrate import solve_ivp

    f = _velocity_fn(model)
    shape = np.shape(x0)
    if not np.all(np.isfinite(x0)):
        return np.full(shape, np.inf)
    events = None
    if stop_within is not None:
        goal = np.asarray(model.attractor_, dtype=float)

        def arrived(t, z):
            return np.max(np.linalg.norm(z.reshape(shape) - goal, axis=1)) - stop_within
        arrived.terminal = True
        events = arrived
    with np.errstate(all="ignore"):
        sol = solve_ivp(lambda t, z: f(z.reshape(shape)).ravel(), (0.0, horizon),
                        np.ravel(x0), method="LSODA", rtol=1e-6, atol=1e-6, events=events)
    if not sol.success:
        return np.full(shape, np.inf)
    return sol.y[:, -1].reshape(shape)


def arrival_ratios(model, demos, *, tol=CONVERGENCE_TOL, horizon=ARRIVAL_HORIZON):
    """Per demo: first arrival within ``tol`` mm of the model's attractor / the demo's duration.

    Explicit Euler from the demo's start at the demo's own median time step,
    for at most ``horizon`` demo durations (``inf`` if not there by then).
    """
    f = _velocity_fn(model)
    goal = np.asarray(model.attractor_, dtype=float)
    x = np.array([d[0][0] for d in demos], dtype=float)
    dt = np.array([float(np.median(np.diff(d[2]))) for d in demos])
    duration = np.array([float(d[2][-1] - d[2][0]) for d in demos])
    max_steps = np.ceil(horizon * duration / dt).astype(int)
    arrival = np.full(len(demos), np.inf)
    done = np.linalg.norm(x - goal, axis=1) < tol
    arrival[done] = 0.0
    with np.errstate(all="ignore"):
        for k in range(1, int(max_steps.max()) + 1):
            if done.all():
                break
            x = euler_step(f, x, dt[:, None])
            dist = np.linalg.norm(x - goal, axis=1)
            new = ~done & (dist < tol) & (k <= max_steps)
            arrival[new] = k * dt[new]
            done |= new | (k >= max_steps) | ~np.isfinite(dist)
    return arrival / duration


def far_starts(X_train, distance=FAR_DISTANCE):
    """The 3 far starts: ``distance`` mm from the training states' bounding box.

    Right of the box at mid height, above it at mid width, and beyond its
    lower-left corner on the diagonal (further dimensions at the box centre).
    """
    lo, hi = np.min(X_train, axis=0), np.max(X_train, axis=0)
    mid = 0.5 * (lo + hi)
    starts = np.tile(mid, (3, 1))
    starts[0, 0] = hi[0] + distance
    starts[1, 1] = hi[1] + distance
    starts[2, :2] = lo[:2] - distance / np.sqrt(2.0)
    return starts


def far_start_metrics(model, X_train, demos):
    """Convergence of the 3 far starts (LSODA, ``ROLLOUT_HORIZON`` longest-demo durations)."""
    horizon = ROLLOUT_HORIZON * max(float(d[2][-1] - d[2][0]) for d in demos)
    ends = _settle(model, far_starts(X_train), horizon, stop_within=0.5 * CONVERGENCE_TOL)
    final = np.linalg.norm(ends - model.attractor_, axis=1)
    final = np.where(np.isfinite(final), final, np.inf)
    return dict(far_starts_converged=bool(np.all(final < CONVERGENCE_TOL)),
                far_final_distance_max=float(final.max()))


def rollout_metrics(model, demos):
    """DTW, swept area and convergence of rollouts from the demos' starts."""
    paths = rollouts(model, demos)
    dtws, dtwn, seas = [], [], []
    for (x, _, _), path in zip(demos, paths):
        dtws.append(path_dtw(x, path))
        dtwn.append(dtws[-1] / (2 * len(x)))
        seas.append(swept_error_area(x, path) if np.isfinite(dtws[-1]) else np.inf)
    horizon = ROLLOUT_HORIZON * max(float(d[2][-1] - d[2][0]) for d in demos)
    ends = _settle(model, np.array([p[-1] for p in paths]), horizon)
    final = np.linalg.norm(ends - model.attractor_, axis=1)
    goal = np.linalg.norm(ends, axis=1)
    final = np.where(np.isfinite(final), final, np.inf)
    ok = final < CONVERGENCE_TOL
    arrival = arrival_ratios(model, demos)
    return dict(
        dtw_mean=float(np.mean(dtws)), dtw_normalized_mean=float(np.mean(dtwn)),
        sea_mean=float(np.mean(seas)), n_rollouts=len(ok), n_rollouts_converged=int(ok.sum()),
        rollouts_converged=bool(ok.all()), final_distance_max=float(final.max()),
        final_goal_distance_max=float(np.where(np.isfinite(goal), goal, np.inf).max()),
        arrival_ratio_max=float(np.max(arrival)),
    )
