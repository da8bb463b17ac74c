r"""Peer baseline: SunannnSun/dsopt on the real 3-D KUKA demonstrations, our KUKA protocol.

The same peer model as ``dsopt_lasa.py`` (a scikit-learn ``GaussianMixture``
with K = 7 on the positions, then dsopt's ``begin()``: its convex P, then the
A_k under ``A_k^T P + P A_k <= -1e-3 I``), on the six ``3D_*`` tasks of
penn-figueroa-lab/ds-opt-py's ``datasets`` folder (mm, mm/s, s), with the
protocol of ``warp_default.py --kuka`` and ``lyapunov_step.py --kuka``:

* ``full``: fit on every demo, evaluate on every demo; ``split``: fit on the
  even demos, evaluate on the odd ones;
* the attractor, which dsopt must be given, is the mean of the training demos'
  last positions (as dsopt's own pipeline takes it);
* ``home``: RK4 rollouts from the evaluated demos' starts at their own time
  step, for 3 demo durations, within 10 mm of that attractor; ``dtw``: the
  mean over the evaluated demos of the DTW between the demo and the rollout's
  first ``len(demo)`` samples (``lyapunov_step.homecoming``, the function our
  rows use);
* ``max_lmi_eig``: the largest eigenvalue of ``A_k^T P + P A_k``;
  ``certified``: it is < 0 and P is positive definite.

dsopt calls ``prob.solve()`` with cvxpy's default solver (SCS here, minutes
per fit on these 4,000-9,000 samples, and its answers miss the LMI by up to
1e-2); ``--solver CLARABEL`` forces another and writes
``dsopt_kuka_<solver>.csv`` instead of ``dsopt_kuka.csv``. Like the LASA peer
scripts it needs cvxpy and casadi and a checkout of the peer::

    git clone https://github.com/SunannnSun/dsopt /work/peers/dsopt   # commit 66bf91b
    OPENBLAS_NUM_THREADS=1 python benchmarks/peers/dsopt_kuka.py \
        --dsopt-path /work/peers/dsopt --kuka <ds-opt-py>/datasets --solver CLARABEL \
        --out docs/results/warp_default

``warp_default.py --peers DIR`` reads these files next to our rows.
"""

import argparse
import contextlib
import csv
import io
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common
from common.dsopt_data import kuka_tasks  # noqa: E402
from common.lasa_rollouts import stack_demos  # noqa: E402
from lyapunov_step import homecoming  # noqa: E402
from peers.dsopt_lasa import fit_dsopt, import_dsopt  # noqa: E402

FIELDS = ["task", "protocol", "fit_s", "home", "n_demos", "dtw", "max_lmi_eig", "certified"]


def kuka_row(dsopt_class, name, protocol, train, test):
    """One dsopt fit on one task and protocol: its CSV row."""
    X, y, _ = stack_demos(train)
    attractor = np.mean([x[-1] for x, _, _ in train], axis=0)
    with contextlib.redirect_stdout(io.StringIO()):
        f, A, P, fit_s = fit_dsopt(dsopt_class, X, y, attractor)
    model = SimpleNamespace(policy_=SimpleNamespace(is_quasi_lpv=False), predict=f,
                            attractor_=attractor)
    home, dtw = homecoming(model, test)
    lmi = max(np.linalg.eigvalsh(Ak.T @ P + P @ Ak).max() for Ak in A)
    positive = np.linalg.eigvalsh((P + P.T) / 2).min() > 0
    return dict(task=name, protocol=protocol, fit_s=fit_s, home=home, n_demos=len(test),
                dtw=dtw, max_lmi_eig=float(lmi), certified=bool(lmi < 0 and positive))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dsopt-path", default=os.environ.get("DSOPT_PATH"),
                    help="checkout of SunannnSun/dsopt (holds dsopt_class.py)")
    ap.add_argument("--kuka", required=True, metavar="DIR",
                    help="folder of ds-opt-py's 3D_*.mat files")
    ap.add_argument("--solver", help="cvxpy solver for dsopt's solves (default: cvxpy's choice)")
    ap.add_argument("--out", default="docs/results/warp_default")
    args = ap.parse_args(argv)
    dsopt_class = import_dsopt(ap, args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / (f"dsopt_kuka_{args.solver.lower()}.csv" if args.solver else "dsopt_kuka.csv")
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        writer.writeheader()
        for name, demos in kuka_tasks(args.kuka).items():
            for protocol, train, test in (("full", demos, demos),
                                          ("split", demos[0::2], demos[1::2])):
                try:
                    row = kuka_row(dsopt_class, name, protocol, train, test)
                except (Exception, SystemExit) as e:  # dsopt calls exit() when cvxpy fails
                    print(f"{name} {protocol}: FAILED {type(e).__name__}: {e}", file=sys.stderr)
                    row = dict(task=name, protocol=protocol, certified=False)
                writer.writerow(row)
                fh.flush()
                print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                for k, v in row.items()), flush=True)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
