"""Choose the number of components C and of subtasks S by cross-validation.

Folds are split by demonstration (``GroupKFold`` with the sequence ids as
groups), so a model is never tested on a trajectory it was trained on.

1. ``StableLPVRegressor``: ``GridSearchCV`` over ``n_components`` scored by
   the velocity R^2, next to the BIC of each candidate fitted on all data.
   The search fits ``warp=None`` (the paper's model: ``C`` is a property of
   the LPV system, and each fit is about 20x cheaper than with the default
   warp search); fit the chosen ``C`` with the default ``warp="auto"``.
2. ``HMMLPVSequencer``: its ``fit`` and ``score`` need the sequence ids of the
   samples of each fold; scikit-learn's metadata routing hands the ``groups``
   to both (``set_fit_request`` / ``set_score_request``), also through a
   ``Pipeline``. The score is the mean per-sample log-likelihood. It rises
   with the number of subtasks on trajectories (more states in sequence fit
   a path better), so it picks too many; ``estimate_n_subtasks`` counts the
   places where the demonstrations stop, which is S for goal-directed
   subtasks.

To run a large search on a cluster, wrap ``search.fit`` in
``joblib.parallel_config(backend="dask")`` with a ``dask.distributed.Client``
(see the user guide); nothing else changes.

    python examples/model_selection.py
"""

import argparse
from pathlib import Path

import sklearn
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer

from lpv_estimators import HMMLPVSequencer, StableLPVRegressor, estimate_n_subtasks
from lpv_estimators.datasets import load_lasa, make_lasa_sequence


def at_grid_edge(search, name, values, advice):
    """A note when cross-validation picked the largest value of the grid."""
    best = search.best_params_[name]
    if best == max(values):
        print(f"  note: {name.split('__')[-1]}={best} is the largest value of the grid, "
              f"so the grid does not show where the score peaks; {advice}")


def select_components(shape):
    lasa = load_lasa(shape, subsample=10)
    grid = {"n_components": [3, 5, 7]}
    search = GridSearchCV(StableLPVRegressor(warp=None, random_state=0), grid,
                          cv=GroupKFold(n_splits=7))          # LASA: 7 demonstrations
    search.fit(lasa.data, lasa.target, groups=lasa.sequence_ids)
    print(f"StableLPVRegressor on {shape}: held-out velocity R^2 by n_components")
    for params, mean, std in zip(search.cv_results_["params"],
                                 search.cv_results_["mean_test_score"],
                                 search.cv_results_["std_test_score"]):
        model = StableLPVRegressor(warp=None, random_state=0, **params).fit(
            lasa.data, lasa.target)
        print(f"  C={params['n_components']}: R^2 = {mean:.3f} +- {std:.3f}, "
              f"BIC = {model.bic(lasa.data, lasa.target):.0f}")
    print(f"  best: {search.best_params_}")
    at_grid_edge(search, "n_components", grid["n_components"],
                 "extend the grid upward before taking it.")
    return search


def select_subtasks(shapes):
    seq = make_lasa_sequence(shapes, subsample=25, random_state=0)
    X, y, ids = seq.data, seq.target, seq.sequence_ids
    grid = {"n_subtasks": [1, 2, 3, 4]}
    with sklearn.config_context(enable_metadata_routing=True):
        est = HMMLPVSequencer(n_components=3, max_iter=200, random_state=0)
        est.set_fit_request(sequence_ids="groups").set_score_request(sequence_ids="groups")
        search = GridSearchCV(est, grid, cv=GroupKFold(n_splits=3))
        search.fit(X, y, groups=ids)
        # the same through a Pipeline (any preprocessing that keeps the row order)
        pipe = make_pipeline(FunctionTransformer(), est)
        piped = GridSearchCV(pipe, {"hmmlpvsequencer__n_subtasks": [2, 3]},
                             cv=GroupKFold(n_splits=3))
        piped.fit(X, y, groups=ids)
    print(f"HMMLPVSequencer on {'-'.join(shapes)} (truth: {len(shapes)} subtasks): "
          "held-out log-likelihood per sample by n_subtasks")
    for params, mean in zip(search.cv_results_["params"],
                            search.cv_results_["mean_test_score"]):
        print(f"  S={params['n_subtasks']}: {mean:.3f}")
    print(f"  best: {search.best_params_}; the same search through a Pipeline over S in [2, 3]: "
          f"{piped.best_params_}")
    at_grid_edge(search, "n_subtasks", grid["n_subtasks"],
                 "the held-out likelihood rises with S on trajectories (more states in "
                 "sequence fit a path better), so cross-validation cannot choose S: count "
                 "the subtasks with estimate_n_subtasks instead (below).")
    bic = {S: HMMLPVSequencer(n_subtasks=S, n_components=3, max_iter=200, random_state=0)
           .fit(X, y, sequence_ids=ids).bic(X, y, sequence_ids=ids) for S in grid["n_subtasks"]}
    print(f"  lowest BIC: S={min(bic, key=bic.get)}; "
          f"stops counted by estimate_n_subtasks: S={estimate_n_subtasks(X, y, ids)}")
    return search, piped


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="Angle",
                        help="LASA shape for the choice of n_components (default: Angle)")
    parser.add_argument("--output", type=Path, default=None,
                        help="accepted for symmetry with the other examples (no figure)")
    args = parser.parse_args(argv)
    select_components(args.shape)
    select_subtasks(["Angle", "CShape", "Sshape"])
    if args.output is not None:
        args.output.mkdir(parents=True, exist_ok=True)


if __name__ == "__main__":
    main()
