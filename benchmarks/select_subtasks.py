"""Choosing the number of subtasks S on chained LASA sequences: cross-validation, BIC, stops.

For each sequence of real LASA shapes (``make_lasa_sequence``, 7
demonstrations, true S from 2 to 5), the number of subtasks picked by

- ``GridSearchCV`` over ``n_subtasks`` with ``GroupKFold`` by demonstration
  (metadata routing hands the sequence ids to ``fit`` and ``score``; the
  score is the held-out log-likelihood per sample),
- the lowest ``bic`` of fits on all demonstrations,
- ``estimate_n_subtasks``: the distinct places where the demonstrations stop.

    python benchmarks/select_subtasks.py           # 5 sequences, seed 0, ~10 min
    python benchmarks/select_subtasks.py --quick   # 2 sequences, S in 1..4, ~20 s
"""

import argparse
import time
import warnings

import numpy as np
import sklearn
from sklearn.model_selection import GridSearchCV, GroupKFold

from lpv_estimators import HMMLPVSequencer, estimate_n_subtasks
from lpv_estimators.datasets import make_lasa_sequence

SEQUENCES = [
    (["Worm", "Sine"], False),
    (["Line", "Worm", "GShape"], False),
    (["GShape", "Line", "Sine"], True),
    (["Worm", "GShape", "Line", "DoubleBendedLine"], False),
    (["Angle", "CShape", "Sshape", "Line", "Worm"], False),
]

LEGEND = """\
columns:
  shapes      the LASA shapes chained into the sequence; true S = their number
  top         ltr: left-to-right; per: periodic (2 cycles)
  CV          n_subtasks of GridSearchCV(HMMLPVSequencer(topology=...), cv=GroupKFold(k))
  held-out    its mean held-out log-likelihood per sample for each S of the grid
  BIC         n_subtasks with the lowest bic(X, y, sequence_ids) of fits on all data
  stops       estimate_n_subtasks(X, y, sequence_ids)
  time (s)    wall time of the grid search"""


def select(shapes, periodic, grid, n_splits, seed, subsample):
    seq = make_lasa_sequence(shapes, periodic=periodic, subsample=subsample,
                             random_state=seed)
    X, y, ids = seq.data, seq.target, seq.sequence_ids
    topology = "periodic" if periodic else "left-to-right"
    grid = [S for S in grid if S >= 2] if periodic else grid
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught, \
            sklearn.config_context(enable_metadata_routing=True):
        warnings.simplefilter("always")
        est = HMMLPVSequencer(topology=topology, random_state=seed)
        est.set_fit_request(sequence_ids="groups").set_score_request(sequence_ids="groups")
        search = GridSearchCV(est, {"n_subtasks": grid}, cv=GroupKFold(n_splits=n_splits))
        search.fit(X, y, groups=ids)
        elapsed = time.perf_counter() - t0
        bic = {S: HMMLPVSequencer(n_subtasks=S, topology=topology, random_state=seed)
               .fit(X, y, sequence_ids=ids).bic(X, y, sequence_ids=ids) for S in grid}
    return dict(shapes="-".join(shapes), topology="per" if periodic else "ltr",
                true=len(shapes), cv=search.best_params_["n_subtasks"],
                grid=grid, scores=search.cv_results_["mean_test_score"],
                bic=min(bic, key=bic.get), stops=estimate_n_subtasks(X, y, ids), time=elapsed,
                n_warnings=len(caught))


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=LEGEND,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help="the first 2 sequences, S in 1..4, 3 folds")
    parser.add_argument("--seed", type=int, default=0,
                        help="random_state of the sequences and the fits (default: 0)")
    parser.add_argument("--subsample", type=int, default=10,
                        help="keep every k-th sample of each demonstration (default: 10)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    sequences = SEQUENCES[:2] if args.quick else SEQUENCES
    grid = [1, 2, 3, 4] if args.quick else [1, 2, 3, 4, 5, 6]
    n_splits = 3 if args.quick else 7
    print(LEGEND)
    print()
    print(f"{'shapes':<34} {'top':<4} {'true':>4} {'CV':>3} {'BIC':>3} {'stops':>5} "
          f"{'time (s)':>8}  held-out log-likelihood by S")
    hits = {"CV": 0, "BIC": 0, "stops": 0}
    n_warnings = 0
    for shapes, periodic in sequences:
        r = select(shapes, periodic, grid, n_splits, args.seed, args.subsample)
        n_warnings += r["n_warnings"]
        for key, name in (("cv", "CV"), ("bic", "BIC"), ("stops", "stops")):
            hits[name] += r[key] == r["true"]
        scores = " ".join(f"S={S}: {s:.2f}" for S, s in zip(r["grid"], np.asarray(r["scores"])))
        print(f"{r['shapes']:<34} {r['topology']:<4} {r['true']:>4} {r['cv']:>3} "
              f"{r['bic']:>3} {r['stops']:>5} {r['time']:>8.0f}  {scores}", flush=True)
    recovered = ", ".join(f"{k} {v}/{len(sequences)}" for k, v in hits.items())
    print(f"\ntrue S recovered: {recovered}")
    print(f"warnings during the fits: {n_warnings} (ConvergenceWarning: a fold's or a BIC "
          "fit's Baum-Welch stopped at max_iter; the scores are those of its last iteration)")


if __name__ == "__main__":
    main()
