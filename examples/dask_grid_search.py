"""Model selection on a dask cluster: GridSearchCV and cross_validate through joblib's dask backend.

The three estimators are searched over their number of components C with
folds split by demonstration (``GroupKFold``, the sequence ids as
``groups``). With metadata routing the same ids reach every fold's ``fit`` as
``sequence_ids`` (and, for ``HMMLPVSequencer``, its ``score``), sliced to the
fold's samples by scikit-learn in this process; each fit is then one joblib
task that dask runs on a worker process. Nothing in the estimators changes:
they are pickled to the workers, fitted there and pickled back.

By default the example starts a ``LocalCluster`` on this machine (2 worker
processes with one thread each, on the loopback interface) and shuts it down
at the end. To use a real cluster, start it and pass its address::

    dask scheduler                                          # prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nworkers 4 --nthreads 1   # on every worker machine
    python examples/dask_grid_search.py --scheduler tcp://HOST:8786

(every worker needs ``lpv_estimators`` installed: ``pip install '.[distributed]'``).
With ``--compare`` the searches run a second time on joblib's default backend
(local processes) and the example checks that the scores are the same.
Warnings raised in a fit (e.g. a ``ConvergenceWarning`` of Baum-Welch stopping
at ``max_iter``) are printed by the worker that ran it.

    python examples/dask_grid_search.py
"""

import argparse
import sys
import time
from pathlib import Path

import joblib
import numpy as np
import sklearn
from sklearn.model_selection import GridSearchCV, GroupKFold, cross_validate

from lpv_estimators import HMMLPVSequencer, SEDSRegressor, StableLPVRegressor
from lpv_estimators.datasets import load_lasa, make_lasa_sequence


def searches():
    """``(name, search, X, y, groups)`` for the three estimators."""
    lasa = load_lasa("Angle", subsample=20)      # 7 demos, 50 samples each
    seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], subsample=25, random_state=0)
    # warp=None: the grid chooses C for the LPV system (see model_selection.py)
    lpv = StableLPVRegressor(warp=None, random_state=0).set_fit_request(sequence_ids="groups")
    seds = SEDSRegressor(random_state=0).set_fit_request(sequence_ids="groups")
    hmm = HMMLPVSequencer(n_subtasks=3, random_state=0)
    hmm.set_fit_request(sequence_ids="groups").set_score_request(sequence_ids="groups")
    return [
        ("StableLPVRegressor", GridSearchCV(lpv, {"n_components": [2, 3, 5]},
                                            cv=GroupKFold(n_splits=7), n_jobs=-1),
         lasa.data, lasa.target, lasa.sequence_ids),
        ("SEDSRegressor", GridSearchCV(seds, {"n_components": [2, 3]},
                                       cv=GroupKFold(n_splits=7), n_jobs=-1),
         lasa.data, lasa.target, lasa.sequence_ids),
        ("HMMLPVSequencer", GridSearchCV(hmm, {"n_components": [2, 3]},
                                         cv=GroupKFold(n_splits=3), n_jobs=-1),
         seq.data, seq.target, seq.sequence_ids),
    ]


def run_all():
    """Fit every search and one cross_validate under the current joblib backend."""
    results = {}
    for name, search, X, y, groups in searches():
        t0 = time.perf_counter()
        search.fit(X, y, groups=groups)
        results[name] = search
        score = "log-likelihood per sample" if "HMM" in name else "R^2"
        print(f"  {name}: best {search.best_params_}, mean held-out {score} by C "
              + ", ".join(f"{p['n_components']}: {s:.3f}" for p, s in
                          zip(search.cv_results_["params"],
                              search.cv_results_["mean_test_score"]))
              + f"  ({len(search.cv_results_['params']) * search.n_splits_} fits, "
                f"{time.perf_counter() - t0:.1f} s)", flush=True)
    # cross_validate of the selected HMM-LPV model: the same routing, one fit per fold.
    name, search, X, y, groups = searches()[2]
    best = search.estimator.set_params(**results[name].best_params_)
    cv = cross_validate(best, X, y, cv=GroupKFold(n_splits=3), n_jobs=-1,
                        params={"groups": groups})   # routing on: groups go through params
    results["cross_validate"] = cv
    print(f"  cross_validate HMMLPVSequencer {results[name].best_params_}: test scores "
          + ", ".join(f"{s:.3f}" for s in cv["test_score"]), flush=True)
    return results


def same_scores(a, b):
    """Equal held-out scores in two result sets of :func:`run_all`."""
    return all(np.allclose(a[k].cv_results_["mean_test_score"],
                           b[k].cv_results_["mean_test_score"], rtol=1e-9, atol=0)
               for k in a if k != "cross_validate") and np.allclose(
        a["cross_validate"]["test_score"], b["cross_validate"]["test_score"], rtol=1e-9, atol=0)


def _ignore_joblib_dask_cleanup_race():
    """Drop one harmless message of joblib's dask backend for the rest of the run.

    When the backend shuts down it forgets the arrays it sent to the workers;
    a weak-reference callback of joblib then fails with a ``KeyError`` when
    such an array is freed later, and Python prints "Exception ignored in
    ... on_destroy ... KeyError" on stderr (a race in joblib, seen about
    once in three runs on a busy machine). Every other unraisable exception
    is reported as usual.
    """
    previous = sys.unraisablehook

    def hook(unraisable):
        where = getattr(unraisable.object, "__qualname__", "")
        module = getattr(unraisable.object, "__module__", "") or ""
        if not (unraisable.exc_type is KeyError and where.endswith("on_destroy")
                and module.startswith("joblib")):
            previous(unraisable)

    sys.unraisablehook = hook


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of a running dask scheduler, e.g. tcp://HOST:8786 "
                             "(default: start a LocalCluster of 2 single-threaded workers)")
    parser.add_argument("--compare", action="store_true",
                        help="also run on joblib's default backend and compare the scores")
    parser.add_argument("--output", type=Path, default=None,
                        help="accepted for symmetry with the other examples (no figure)")
    args = parser.parse_args(argv)
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise SystemExit("This example needs dask.distributed: pip install '.[distributed]' "
                         "(from the repository).") from None

    sklearn.set_config(enable_metadata_routing=True)
    cluster = None
    if args.scheduler is None:
        # dask's nanny sets MALLOC_TRIM_THRESHOLD_ in its workers' environment, which made
        # these fits ~30% slower (see docs/model_selection.rst); start the workers without it.
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
    try:
        with Client(args.scheduler or cluster) as client:
            n = sum(client.nthreads().values())
            print(f"dask cluster {client.scheduler.address}: {len(client.nthreads())} workers, "
                  f"{n} threads")
            t0 = time.perf_counter()
            _ignore_joblib_dask_cleanup_race()
            with joblib.parallel_config(backend="dask"):
                on_dask = run_all()
            print(f"on dask: {time.perf_counter() - t0:.1f} s")
    finally:
        if cluster is not None:
            cluster.close()
    if args.compare:
        t0 = time.perf_counter()
        print("joblib's default backend (local processes):")
        local = run_all()
        print(f"locally: {time.perf_counter() - t0:.1f} s; same scores as on dask: "
              f"{same_scores(on_dask, local)}")
    if args.output is not None:
        args.output.mkdir(parents=True, exist_ok=True)


if __name__ == "__main__":
    main()
