r"""Peer baseline: SunannnSun/dsopt on the real 3-D KUKA demonstrations, our KUKA protocol.

The same peer model as ``dsopt_lasa.py`` (a scikit-learn ``GaussianMixture``
with K = 7 on the positions, then dsopt's ``begin()``: its convex P, then the
A_k under ``A_k^T P + P A_k <= -1e-3 I``), on the six ``3D_*`` tasks of
penn-figueroa-lab/ds-opt-py's ``datasets`` folder, with the protocol of
``warp_default.py --kuka`` and ``lyapunov_step.py --kuka``:

* ``full``: fit on every demo, evaluate on every demo; ``split``: fit on the
  even demos, evaluate on the odd ones;
* the attractor, which dsopt must be given, is the mean of the training demos'
  last positions, and (as dsopt's own pipeline, SunannnSun/lpvds's
  ``load_tools._pre_process``, prepares its data) every training demo is
  shifted to end there and the fit is in metres. ``--raw`` fits the demos as
  recorded, in mm, as our estimator gets them;
* ``home``: RK4 rollouts from the evaluated demos' recorded starts at their own
  time step, for 3 demo durations, within 10 mm of that attractor; ``dtw``: the
  mean over the evaluated demos of the DTW (mm) between the recorded demo and
  the rollout's first ``len(demo)`` samples (``lyapunov_step.homecoming``, the
  function our rows use);
* ``max_lmi_eig``: the largest eigenvalue of ``A_k^T P + P A_k``;
  ``certified``: it is < 0 and P is positive definite. A row whose fit failed
  has empty fields and its reason in ``status``.

dsopt calls ``prob.solve()`` with cvxpy's default solver (SCS here: minutes
per fit on these recordings, and its answers need not satisfy the LMI);
``--solver CLARABEL`` forces another. The output is ``dsopt_kuka[_<solver>]
[_raw].csv`` in ``--out``. Like the LASA peer scripts it needs cvxpy, casadi
and a checkout of the peer, and ``lpv_estimators`` importable (the rollouts and
the data loader are the benchmark's)::

    git clone https://github.com/SunannnSun/dsopt /work/peers/dsopt   # commit 66bf91b
    OPENBLAS_NUM_THREADS=1 PYTHONPATH=/work/main python benchmarks/peers/dsopt_kuka.py \
        --dsopt-path /work/peers/dsopt --kuka <ds-opt-py>/datasets --solver CLARABEL \
        --out docs/results/kuka_peers

``warp_default.py --peers DIR`` reads these files next to our rows.
"""

import argparse
import csv
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common
from common.dsopt_data import kuka_protocols, kuka_tasks  # noqa: E402
from common.lasa_rollouts import stack_demos  # noqa: E402
from common.peer_protocol import peer_certificate  # noqa: E402
from lyapunov_step import homecoming  # noqa: E402
from peers.dsopt_lasa import fit_dsopt, import_dsopt  # noqa: E402

FIELDS = ["task", "protocol", "fit_s", "home", "n_demos", "dtw", "max_lmi_eig", "certified",
          "status"]
MM_PER_M = 1000.0


def kuka_row(dsopt_class, name, protocol, train, test, raw=False):
    """One dsopt fit on one task and protocol: its CSV row.

    Parameters
    ----------
    dsopt_class : type
        The peer's ``dsopt_class``.
    name, protocol : str
    train, test : list of (X, y, t)
        Demonstrations in mm, mm/s and s (``common.dsopt_data``).
    raw : bool, default=False
        Fit the training demos as recorded, in mm; else as dsopt's pipeline
        prepares them (each shifted to end at the attractor, metres).

    Returns
    -------
    dict
        The :data:`FIELDS` of the row.
    """
    attractor = np.mean([x[-1] for x, _, _ in train], axis=0)
    if not raw:
        train = [(x + attractor - x[-1], y, t) for x, y, t in train]
    X, y, _ = stack_demos(train)
    scale = 1.0 if raw else MM_PER_M
    f, A, P, fit_s = fit_dsopt(dsopt_class, X / scale, y / scale, attractor / scale)
    lmi, certified = peer_certificate(A, P)

    def velocity(x):  # mm/s at states in mm; NaN where a rollout has left every finite state
        out = np.full(x.shape, np.nan)
        ok = np.all(np.isfinite(x), axis=1)
        out[ok] = scale * f(x[ok] / scale)
        return out

    model = SimpleNamespace(policy_=SimpleNamespace(is_quasi_lpv=False), predict=velocity,
                            attractor_=attractor)
    home, dtw = homecoming(model, test)
    return dict(task=name, protocol=protocol, fit_s=fit_s, home=home, n_demos=len(test),
                dtw=dtw, max_lmi_eig=lmi, certified=certified, status="ok")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dsopt-path", default=os.environ.get("DSOPT_PATH"),
                    help="checkout of SunannnSun/dsopt (holds dsopt_class.py)")
    ap.add_argument("--kuka", required=True, metavar="DIR",
                    help="folder of ds-opt-py's 3D_*.mat files")
    ap.add_argument("--solver", help="cvxpy solver for dsopt's solves (default: cvxpy's choice)")
    ap.add_argument("--raw", action="store_true",
                    help="fit the demos as recorded, in mm (default: as dsopt's pipeline "
                         "prepares them)")
    ap.add_argument("--out", default="docs/results/kuka_peers",
                    help="output folder (default: docs/results/kuka_peers)")
    args = ap.parse_args(argv)
    dsopt_class = import_dsopt(ap, args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / ("dsopt_kuka" + (f"_{args.solver.lower()}" if args.solver else "")
                  + ("_raw" if args.raw else "") + ".csv")
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        writer.writeheader()
        for name, demos in kuka_tasks(args.kuka).items():
            for protocol, train, test in kuka_protocols(demos):
                try:
                    row = kuka_row(dsopt_class, name, protocol, train, test, args.raw)
                except Exception as e:
                    print(f"{name} {protocol}: FAILED {type(e).__name__}: {e}", file=sys.stderr)
                    row = dict(task=name, protocol=protocol, certified=False,
                               status=f"failed: {type(e).__name__}: {e}"[:200])
                writer.writerow(row)
                fh.flush()
                print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                for k, v in row.items()), flush=True)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
