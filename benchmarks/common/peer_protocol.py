"""The LASA protocol both peer scripts run: fits, rollouts, DTW and the CSV rows.

``full``: fit on the 7 demos, evaluate on the 7; ``split``: fit on demos 0-3,
evaluate on 4-6. A peer is a function ``fit(X, y, attractor) -> (f, A, P,
fit_s)`` with ``f`` its batched velocity field ``x_dot = f(x)``, ``A`` its
(K, n, n) matrices in the convention ``x_dot = sum_k gamma_k A_k (x - x*)``
and ``P`` its Lyapunov matrix.
"""

import csv
import sys
import traceback
from types import SimpleNamespace

import numpy as np

from lpv_estimators.datasets import lasa_shape_names, load_lasa
from lpv_estimators.metrics import dtw_distance, velocity_rmse

from .lasa_rollouts import demo_arrays, rollouts

PROTOCOLS = {"full": (range(7), range(7)), "split": (range(4), range(4, 7))}
FIELDS = ["shape", "protocol", "fit_s", "dtw", "velocity_rmse", "max_lmi_eig", "certified", "K"]


def evaluate(fit, lasa, protocol):
    """One peer fit on one shape and protocol: the CSV row's measured fields."""
    train, test = PROTOCOLS[protocol]
    m = np.isin(lasa.sequence_ids, list(train))
    f, A, P, fit_s = fit(lasa.data[m], lasa.target[m], lasa.attractor)
    model = SimpleNamespace(policy_=SimpleNamespace(is_quasi_lpv=False), predict=f)
    demos = demo_arrays(lasa, test)
    dtw = np.mean([dtw_distance(d[0], p) for d, p in zip(demos, rollouts(model, demos))])
    lmi, ok = peer_certificate(A, P)
    return dict(fit_s=fit_s, dtw=dtw, velocity_rmse=velocity_rmse(lasa.target[m], f(lasa.data[m])),
                max_lmi_eig=lmi, certified=ok, K=len(A))


def peer_certificate(A, P):
    """``(max_lmi_eig, certified)`` of a peer's fit: the largest eigenvalue of ``A_k^T P +
    P A_k`` over k (``x_dot = sum_k gamma_k A_k (x - x*)``), and whether it is < 0 with
    ``P`` positive definite."""
    lmi = float(max(np.linalg.eigvalsh(Ak.T @ P + P @ Ak).max() for Ak in A))
    positive = np.linalg.eigvalsh((P + P.T) / 2).min() > 0
    return lmi, bool(lmi < 0 and positive)


def write_results(path, fit, shapes=None, protocols=tuple(PROTOCOLS), failures=(Exception,)):
    """Every shape and protocol, one CSV row each (a failed fit: empty fields, not certified)."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, FIELDS)
        w.writeheader()
        for name in shapes or lasa_shape_names("single"):
            lasa = load_lasa(name, subsample=2)
            for protocol in protocols:
                row = dict(shape=name, protocol=protocol)
                try:
                    row.update(evaluate(fit, lasa, protocol))
                except failures as e:
                    print(f"{name} {protocol}: FAILED {type(e).__name__}: {e}", file=sys.stderr)
                    traceback.print_exc()
                    row.update(fit_s="", dtw="", velocity_rmse="", max_lmi_eig="",
                               certified=False, K="")
                w.writerow(row)
                fh.flush()
                print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                for k, v in row.items()), flush=True)
