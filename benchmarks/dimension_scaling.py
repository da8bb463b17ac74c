"""Fit time, EM iterations, solver work and accuracy of StableLPVRegressor against the state dimension.

Two globally stable nonlinear systems, 7 demonstrations from random starts at
distance 100, Euler steps of 0.01 s (``make_system``):

* ``skew``: ``x_dot = -(1.5 I + 0.8 tanh(x_0 / 50) S) x`` with ``S`` a random
  skew matrix (certified by ``P = I``);
* ``quadratic``: ``x_dot = -P^{-1} (Q + tanh(x_0 / 50) S) x`` with ``P`` of
  condition number 10 and ``Q`` symmetric positive definite: ``V = x^T P x``
  certifies it, while ``A(x) + A(x)^T`` is indefinite, so only a learned
  ``P`` can fit it;
* ``conditioned``: the same form with ``P`` of condition number 100 and a
  random ``Q`` (eigenvalues 1-3), a second construction of known ``P``;
* ``varying``: ``x_dot = -P^{-1} (Q + K(x)) x`` with ``P`` of condition
  number 10, ``Q`` as in ``conditioned`` and a skew ``K(x) = 3 sum_j
  sin(x_j / 25) S_j`` over the first three coordinates (unit-spectral-radius
  random skew ``S_j``): the local systems change within each component's
  region, the family on which the descent-only ``P`` loses most (issue 33).

Beside R^2 every row has the *same-gates ceiling* (``r2_ceiling``): the R^2 of
unconstrained per-component least squares with the fitted model's own
activations and attractor, what a stable model with the right ``P`` reaches
(the true local systems satisfy the LMI with the true ``P``); and the
learned ``P`` against the true one: ``cond_p`` / ``cond_p_true`` and
``p_error``, the relative Frobenius distance of the two, each scaled to
``lambda_min = 1`` as the estimator scales ``P``.

For every dimension and Lyapunov form (``likelihood``: the descent ``P``
refined for the fit; ``learned``: the descent ``P``; ``identity``) the script fits
``StableLPVRegressor(n_components=7, warp=None)`` (attractor unknown, ``sequence_ids``
given, defaults otherwise) ``--repeats`` times and reports the median fit
time, EM iterations, QP solves, Newton steps of the barrier method, R^2 on
the demonstrations and whether every component is certified. With cvxpy
installed (``pip install cvxpy``), the forward M-step of the fitted model is
also solved as a semidefinite program by cvxpy (Clarabel) in the same run:
the ratio of the two solve times is the side-by-side reference.

    python benchmarks/dimension_scaling.py                  # quick: n in 2, 3, 5, 7
    python benchmarks/dimension_scaling.py --full           # n in 2-7, 10; N in 1e3-1e5
    python benchmarks/dimension_scaling.py --out docs/results/dimension_scaling
    python benchmarks/dimension_scaling.py --skip-dimensions --sizes 100000 1000000 \
        --scaling-dims 7                                     # 1e5 vs 1e6 samples in 7-D
    python benchmarks/dimension_scaling.py --skip-dimensions --degenerate   # tiny data

The quick run takes about two minutes on 2 cores.
"""

import argparse
import csv
import statistics
import time
from pathlib import Path

import numpy as np

from common.checks import certified, timed_fit

from lpv_estimators import StableLPVRegressor
from lpv_estimators.lpv.mstep_blocks import m_step_forward
from lpv_estimators.policy.lyapunov import LyapunovConstraint
from lpv_estimators._core.units import Standardizer

QUICK_DIMS = [2, 3, 5, 7]
FULL_DIMS = [2, 3, 4, 5, 6, 7, 10]
FULL_SIZES = [1000, 10000, 100000]
SYSTEMS = ("skew", "quadratic", "conditioned", "varying")
FORMS = ("likelihood", "learned", "identity")


def make_system(n, kind="skew", n_demos=7, n_samples=500, seed=0, dt=0.01, scale=100.0,
                return_lyapunov=False):
    """Demonstrations of a stable nonlinear system in ``n`` dimensions.

    Returns ``X`` (positions), ``y`` (velocities) and ``sequence_ids``; with
    ``return_lyapunov`` also the ``P`` whose ``V = x^T P x`` certifies it.
    """
    rng = np.random.default_rng(seed)
    G = rng.standard_normal((n, n))
    S = G - G.T
    S *= 3.0 / max(np.abs(np.linalg.eigvals(S)).max(), 1e-12) if n > 1 else 0.0
    if kind == "skew":
        base, P = 1.5 * np.eye(n), np.eye(n)
    elif kind == "quadratic":
        U = np.linalg.qr(rng.standard_normal((n, n)))[0]
        P = U @ np.diag(np.geomspace(1.0, 10.0, n)) @ U.T
        base = 1.5 * np.eye(n)
    else:
        U = np.linalg.qr(rng.standard_normal((n, n)))[0]
        P = U @ np.diag(np.geomspace(1.0, 100.0 if kind == "conditioned" else 10.0, n)) @ U.T
        W = np.linalg.qr(rng.standard_normal((n, n)))[0]
        base = W @ np.diag(rng.uniform(1.0, 3.0, n)) @ W.T
    if kind == "varying":
        skews = []
        for _ in range(min(n, 3)):
            G = rng.standard_normal((n, n))
            skews.append((G - G.T) / max(np.abs(np.linalg.eigvals(G - G.T)).max(), 1e-12))

        def K(x):
            return 3.0 * sum(np.sin(x[j] / 25.0) * S_j for j, S_j in enumerate(skews))
    else:
        def K(x):
            return 0.8 * np.tanh(x[0] / 50.0) * S
    P_inv = np.linalg.inv(P)
    X, Y = [], []
    for _ in range(n_demos):
        x = rng.standard_normal(n)
        x *= scale / np.linalg.norm(x)
        for _ in range(n_samples):
            v = -P_inv @ (base + K(x)) @ x
            X.append(x.copy())
            Y.append(v)
            x = x + dt * v
    ids = np.repeat(np.arange(n_demos), n_samples)
    if return_lyapunov:
        return np.array(X), np.array(Y), ids, 0.5 * (P + P.T)
    return np.array(X), np.array(Y), ids


def same_gates_ceiling(model, X, y):
    """R^2 of unconstrained per-component least squares under the model's gates.

    With the fitted activations ``h_c`` and attractor ``x*``, each ``A_c``
    minimizes ``sum_i h_ic |y_i + A_c (x_i - x*)|^2`` (no stability
    constraint); the score is the R^2 of their mixture ``-sum_c h_c A_c d``.
    """
    h = model.predict_proba(X)
    n = y.shape[1]
    d = X[:, :n] - model.attractor_
    prediction = np.zeros_like(y)
    for c in range(h.shape[1]):
        w = h[:, c]
        sdd = (d * w[:, None]).T @ d
        svd = (y * w[:, None]).T @ d
        A = -np.linalg.lstsq(sdd, svd.T, rcond=None)[0].T  # minimum norm where singular
        prediction -= w[:, None] * (d @ A.T)
    residual = np.sum((y - prediction) ** 2)
    return 1.0 - residual / np.sum((y - y.mean(axis=0)) ** 2)


def lyapunov_agreement(learned, true):
    """``(cond(learned), cond(true), |P~ - P~_true|_F / |P~_true|_F)``, ``P~ = P / lambda_min(P)``."""
    w, w_true = np.linalg.eigvalsh(learned), np.linalg.eigvalsh(true)
    scaled, scaled_true = learned / w[0], true / w_true[0]
    return (float(w[-1] / w[0]), float(w_true[-1] / w_true[0]),
            float(np.linalg.norm(scaled - scaled_true) / np.linalg.norm(scaled_true)))


def resample(X, y, ids, n_total, seed=0):
    """``n_total`` samples: every k-th row, or rows tiled with 1e-3 jitter."""
    if n_total <= len(X):
        keep = np.round(np.linspace(0, len(X) - 1, n_total)).astype(int)
        return X[keep], y[keep], ids[keep]
    reps = int(np.ceil(n_total / len(X)))
    rng = np.random.default_rng(seed)
    Xt = np.tile(X, (reps, 1))[:n_total]
    Xt = Xt + 1e-3 * rng.standard_normal(Xt.shape)
    order = np.argsort(np.tile(ids, reps)[:n_total], kind="stable")
    return Xt[order], np.tile(y, (reps, 1))[:n_total][order], np.tile(ids, reps)[:n_total][order]


def fit_once(X, y, ids, lyapunov):
    # warnings silenced; convergence is counted from converged_
    return timed_fit(StableLPVRegressor(n_components=7, lyapunov=lyapunov, warp=None,
                                        random_state=0),
                     X, y, ids)


def forward_reference(model, X, y, repeats=3):
    """The forward M-step at the fitted model, ours vs cvxpy's SDP of the same problem.

    Responsibilities are the model's activations, the data standardized as
    the estimator does, the Lyapunov matrix the fitted one, the noise
    precision the identity, and ``eps`` raised to twice the fitted margin so
    that the LMI is active. Returns ``(ours s, cvxpy s, relative objective
    gap ours - cvxpy)`` or None without cvxpy.
    """
    try:
        import cvxpy as cp
    except ImportError:
        return None
    scaler = Standardizer(X, y, X, True)
    state, velocity, _ = scaler.transform(X, y, X)
    resp = model.predict_proba(X)
    n, n_comp = state.shape[1], resp.shape[1]
    constraint = LyapunovConstraint(model.lyapunov_matrix_)
    attractor = (model.attractor_ - scaler.offset) / scaler.scale
    eps = 2.0 * model.stability_margin_ * scaler.time_scale
    noise_prec = np.broadcast_to(np.eye(n), (n_comp, n, n))
    ours = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        A, _ = m_step_forward(state, velocity, resp, attractor, noise_prec, eps, "osqp",
                              constraint=constraint)
        ours.append(time.perf_counter() - t0)
    d = state - attractor
    R = np.linalg.cholesky(constraint.matrix).T  # P = R^T R
    R_inv = np.linalg.inv(R)
    t0 = time.perf_counter()
    total = 0.0
    for c in range(n_comp):
        Ac = cp.Variable((n, n))
        r = np.sqrt(resp[:, c])[:, None]
        N = R @ Ac @ R_inv
        problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(r * velocity + (r * d) @ Ac.T)),
                             [0.5 * (N + N.T) >> (eps / 2) * np.eye(n)])
        problem.solve(solver="CLARABEL")
        total += problem.value
    theirs = time.perf_counter() - t0
    mine = sum(0.5 * np.sum(resp[:, c, None] * (velocity + d @ A[c].T) ** 2)
               for c in range(n_comp))
    return statistics.median(ours), theirs, (mine - total) / max(abs(total), 1e-300)


def run(dims, sizes, systems, forms, repeats, reference):
    rows = []
    for kind in systems:
        for n in dims:
            X0, y0, ids0, P_true = make_system(n, kind, return_lyapunov=True)
            for n_total in sizes:
                X, y, ids = resample(X0, y0, ids0, n_total) if n_total else (X0, y0, ids0)
                for lyapunov in forms:
                    times, model = [], None
                    for _ in range(repeats):
                        model, elapsed = fit_once(X, y, ids, lyapunov)
                        times.append(elapsed)
                    info = model.solver_info_
                    row = dict(
                        system=kind, n_state=n, n_samples=len(X), lyapunov=lyapunov,
                        fit_s=statistics.median(times), em_iter=model.n_iter_,
                        converged=model.converged_, qp_solves=info["n_solves"],
                        newton_steps=info["n_newton"], problems=info["n_calls"],
                        max_repair=info["max_repair"], r2=model.score(X, y),
                        r2_ceiling=same_gates_ceiling(model, X, y), certified=certified(model))
                    row.update(zip(("cond_p", "cond_p_true", "p_error"),
                                   lyapunov_agreement(model.lyapunov_matrix_, P_true)))
                    if reference and n_total in (0, 3500):
                        ref = forward_reference(model, X, y)
                        if ref is not None:
                            row.update(mstep_ours_s=ref[0], mstep_cvxpy_s=ref[1],
                                       mstep_rel_objective_gap=ref[2])
                    rows.append(row)
                    print(_format(row), flush=True)
    return rows


def run_degenerate(dims, forms):
    """Tiny and degenerate data: 40 samples, the same repeated 10x, 5 noise scheduling columns."""
    rng = np.random.default_rng(0)
    rows = []
    for n in dims:
        X, y, ids = make_system(n, n_demos=2, n_samples=20)
        X_big, y_big, ids_big = make_system(n, n_samples=100)
        cases = {
            "40 samples": (X, y, ids),
            "40 samples x 10 copies": (np.repeat(X, 10, axis=0), np.repeat(y, 10, axis=0),
                                       np.repeat(ids, 10)),
            "700 samples + 5 noise columns": (
                np.hstack([X_big, rng.standard_normal((len(X_big), 5))]), y_big, ids_big),
        }
        for case, (Xc, yc, idc) in cases.items():
            for lyapunov in forms:
                model, elapsed = fit_once(Xc, yc, idc, lyapunov)
                rows.append(dict(system=f"degenerate: {case}", n_state=n, n_samples=len(Xc),
                                 lyapunov=lyapunov, fit_s=elapsed, em_iter=model.n_iter_,
                                 converged=model.converged_,
                                 qp_solves=model.solver_info_["n_solves"],
                                 newton_steps=model.solver_info_["n_newton"],
                                 problems=model.solver_info_["n_calls"],
                                 max_repair=model.solver_info_["max_repair"],
                                 r2=model.score(Xc, yc), certified=certified(model)))
                print(_format(rows[-1]), flush=True)
    return rows


def _format(row):
    text = (f"{row['system']:9s} n={row['n_state']:2d} N={row['n_samples']:6d} "
            f"{row['lyapunov']:8s} fit {row['fit_s']:7.2f} s  EM it {row['em_iter']:3d} "
            f"QP {row['qp_solves']:4d}  Newton {row['newton_steps']:5d}  "
            f"R2 {row['r2']:.3f}  certified {row['certified']}")
    if "r2_ceiling" in row:
        text += (f"  ceiling {row['r2_ceiling']:.3f}  cond(P) {row['cond_p']:.1f} "
                 f"(true {row['cond_p_true']:.1f}, error {row['p_error']:.2f})")
    if "mstep_cvxpy_s" in row:
        text += (f"  | forward M-step ours {1e3 * row['mstep_ours_s']:.1f} ms, cvxpy SDP "
                 f"{1e3 * row['mstep_cvxpy_s']:.0f} ms "
                 f"({row['mstep_cvxpy_s'] / row['mstep_ours_s']:.0f}x), objective "
                 f"gap {row['mstep_rel_objective_gap']:+.1e}")
    return text


def save(rows, out):
    out.mkdir(parents=True, exist_ok=True)
    keys = sorted({k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k)
                  if k in rows[0] else 99)
    with open(out / "dimension_scaling.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    # a panel per system run at 3,500 samples (--systems may leave some out)
    systems = [k for k in SYSTEMS
               if any(r["system"] == k and r["n_samples"] == 3500 for r in rows)]
    if not systems:
        return
    fig, axes = plt.subplots(2, len(systems), figsize=(5 * len(systems), 7.5),
                             constrained_layout=True, squeeze=False)
    markers = {"likelihood": "^", "learned": "o", "identity": "s"}
    for kind, (ax_time, ax_gap) in zip(systems, axes.T):
        for lyapunov, marker in markers.items():
            sel = [r for r in rows if r["system"] == kind and r["lyapunov"] == lyapunov
                   and r["n_samples"] == 3500]
            if sel:
                n = [r["n_state"] for r in sel]
                label = f'lyapunov="{lyapunov}"'
                ax_time.plot(n, [r["fit_s"] for r in sel], marker=marker, label=label)
                ax_gap.plot(n, [max(r["r2_ceiling"] - r["r2"], 1e-4) for r in sel],
                            marker=marker, label=label)
        ax_time.set_yscale("log")
        ax_time.set_ylabel("fit time (s, median)")
        ax_time.set_title(f"{kind} system, 3,500 samples, C = 7")
        ax_gap.set_yscale("log")
        ax_gap.axhline(0.02, color="grey", ls="--", lw=1)
        ax_gap.set_ylabel("same-gates ceiling - R^2 (floor 1e-4)")
        for ax in (ax_time, ax_gap):
            ax.set_xlabel("state dimension n")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
    fig.savefig(out / "dimension_scaling.png", dpi=80)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--full", action="store_true",
                        help="dimensions 2-7 and 10, and N in 1e3, 1e4, 1e5 at n = 2 and 7")
    parser.add_argument("--dims", type=int, nargs="+", help="state dimensions to run")
    parser.add_argument("--sizes", type=int, nargs="+", metavar="N",
                        help="sample scaling at these N (skew system, learned P; with --full: "
                             "1e3, 1e4, 1e5)")
    parser.add_argument("--scaling-dims", type=int, nargs="+", default=[2, 7],
                        help="state dimensions of the sample scaling (default 2 and 7)")
    parser.add_argument("--skip-dimensions", action="store_true",
                        help="only the sample scaling")
    parser.add_argument("--degenerate", action="store_true",
                        help="also tiny and degenerate data (3, 5, 7-D): 40 samples, repeated "
                             "rows, noise scheduling columns")
    parser.add_argument("--repeats", type=int, default=3, help="fits per cell (median)")
    parser.add_argument("--systems", nargs="+", choices=SYSTEMS, default=list(SYSTEMS),
                        help="which test systems")
    parser.add_argument("--forms", nargs="+", choices=FORMS, default=list(FORMS),
                        help="Lyapunov forms to fit")
    parser.add_argument("--no-reference", action="store_true",
                        help="skip the cvxpy SDP of the forward M-step")
    parser.add_argument("--out", type=Path, help="folder for the CSV and the figure")
    args = parser.parse_args(argv)
    dims = args.dims or (FULL_DIMS if args.full else QUICK_DIMS)
    print("StableLPVRegressor(n_components=7, warp=None), attractor unknown; median of "
          f"{args.repeats} fits per row")
    rows = [] if args.skip_dimensions else run(
        dims, [3500], args.systems, args.forms, args.repeats,
        not args.no_reference)
    sizes = args.sizes or (FULL_SIZES if args.full else None)
    if sizes:
        print("\nsample scaling (skew system)")
        rows += run(args.scaling_dims, sizes, ["skew"], ("learned",),
                    max(1, args.repeats // 2), False)
    if args.degenerate:
        print("\ntiny and degenerate data (C = 7, one fit each)")
        rows += run_degenerate([3, 5, 7], ("learned", "identity"))
    if args.out:
        save(rows, args.out)
        print(f"\nwrote {args.out / 'dimension_scaling.csv'}")


if __name__ == "__main__":
    main()
