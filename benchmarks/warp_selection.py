"""How well the training demonstrations and the held-out folds choose a warp recipe, on LASA.

``warp="auto"`` makes candidate warps by recipes (no warp; the greedy warp
of a slope of ``AUTO_WARP_SLOPES`` or of the straightened targets, with or
without one joint round; of ``AUTO_WARP_STEPS`` steps, and of
``AUTO_FALLBACK_STEPS`` where that search is on) and chooses among them
on the training rollouts, with held-out folds of the training
demonstrations as a veto. This script measures, per LASA shape and recipe,
in the split protocol (demonstrations 1-4 to fit, 5-7 held out), the three
errors a choice could be made by or is judged by, each the mean rollout
error (dimensionless DTW, ``warp_fit.rollout_errors``) of a fit of the
recipe made as the held-out check makes it (one start,
``warp_select.held_out_errors``):

* ``train``: made on demonstrations 1-4, rolled out from their starts;
* ``folds``: the ``AUTO_HELDOUT_FOLDS`` folds of demonstrations 1-4 (made on
  the others of the four, rolled out from the fold's), as ``"auto"`` checks;
* ``heldout``: made on demonstrations 1-4, rolled out from 5-7 (in the
  units of all 7: the figure a choice is judged by);
* ``perturbed`` (``--perturbed``): made on demonstrations 1-4, rolled out
  from their starts moved across their paths (:func:`perturbed_starts`),
  against the same demonstrations: new starts without refits.

Then it scores selection rules on these numbers: how many shapes a rule's
recipe follows demonstrations 5-7 better than no warp (``wins``), how many
more than 5% worse, and the median ratio to no warp; ``oracle`` (the best
held-out recipe) bounds what any rule can reach. The recipes are made
without the refinement rounds and restarts of the real search, so the rows
approximate ``"auto"``'s candidates; the rules compare like with like.

Writes ``warp_selection.csv`` (one row per shape and recipe) and
``warp_selection.md`` to ``--out``.

Usage::

    python benchmarks/warp_selection.py --out docs/results/warp_selection   # ~10 min
    python benchmarks/warp_selection.py --perturbed --out DIR              # ~14 min
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from common.checks import add_shapes_option  # noqa: E402

from lpv_estimators import StableLPVRegressor  # noqa: E402
from lpv_estimators.datasets import load_lasa  # noqa: E402
from lpv_estimators.lpv import warp_select  # noqa: E402
from lpv_estimators.lpv.runs import LPVEMRuns  # noqa: E402
from lpv_estimators.lpv.sink import initial_attractor  # noqa: E402

SEED = 0
TRAIN, HELD_OUT = [0, 1, 2, 3], [4, 5, 6]


def recipes():
    """``(slope, joint rounds)`` of no warp and of every slope and ``"straight"`` (where
    ``AUTO_STRAIGHTENING``), without and with one round."""
    targets = warp_select.AUTO_WARP_SLOPES + (
        ("straight",) if warp_select.AUTO_STRAIGHTENING > 0 else ())
    return [(None, 0)] + [(slope, j) for slope in targets for j in (0, 1)]


def _prepared(X, y, ids):
    """The estimator's dimensionless data, its LPV-EM runs and the greedy warps' goal."""
    est = StableLPVRegressor(random_state=SEED)
    data = est._fit_data(X, y, ids)
    return data, LPVEMRuns(est, data, None), initial_attractor(data.z, data.u, data.settings)


def _made_and_rolled_out(prepared, train, test, n_steps):
    """Mean rollout error per recipe: made on demonstrations ``train``, from ``test``'s starts
    (``test="perturbed"``: from ``train``'s starts moved across, :func:`perturbed_starts`)."""
    data, runs, goal = prepared
    z, u, bounds = data.z, data.u, data.bounds
    z_train, u_train, train_bounds = warp_select._gather(z, u, [bounds[i] for i in train])
    ends = np.array([b for _, b in train_bounds[:-1]], dtype=int)
    settings = replace(data.settings, demo_ends=ends - 1)
    test_rows = (perturbed_starts(z_train, u_train, train_bounds) if test == "perturbed"
                 else warp_select._gather(z, u, [bounds[i] for i in test]))
    totals, _ = warp_select._fold_errors(recipes(), (z_train, u_train, train_bounds, settings),
                                         test_rows, runs.serial(), goal, n_steps, False, None)
    return totals / len(test_rows[2])


def perturbed_starts(z, u, bounds):
    """The demonstrations ``bounds``, copied with their first sample moved across the path.

    Each start moves by the median distance from a start to its nearest
    other start (where other demonstrations of the task begin), both ways
    along every unit normal to its first velocity: ``2 (n - 1)`` copies per
    demonstration. Returns ``(z, u, bounds)`` of the copies.
    """
    starts = np.array([z[a] for a, _ in bounds])
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=2)
    np.fill_diagonal(gaps, np.inf)
    radius = float(np.median(gaps.min(axis=1)))
    pieces, velocities, copies, at = [], [], [], 0
    for a, b in bounds:
        normals = np.linalg.svd(u[a][None])[2][1:]  # orthonormal, across u[a]
        for shift in np.vstack([normals, -normals]):
            piece = z[a:b].copy()
            piece[0] += radius * shift
            pieces.append(piece)
            velocities.append(u[a:b])
            copies.append((at, at + b - a))
            at += b - a
    return np.vstack(pieces), np.vstack(velocities), copies


def _sizes():
    """The greedy warps' sizes ``"auto"`` searches: ``AUTO_WARP_STEPS``, and
    ``AUTO_FALLBACK_STEPS`` where its smaller warps' search is on."""
    small = warp_select.AUTO_FALLBACK_STEPS
    big = warp_select.AUTO_WARP_STEPS
    return (big, small) if 0 < small < big else (big,)


def shape_rows(name, perturbed=False):
    lasa = load_lasa(name, subsample=2)
    first = lasa.sequence_ids < len(TRAIN)
    all_demos = _prepared(lasa.data, lasa.target, lasa.sequence_ids)
    four = _prepared(lasa.data[first], lasa.target[first], lasa.sequence_ids[first])
    rows = []
    for n_steps in _sizes():
        errors = dict(
            train=_made_and_rolled_out(four, TRAIN, TRAIN, n_steps),
            folds=warp_select.held_out_errors(recipes(), four[0], four[1], four[2], n_steps),
            heldout=_made_and_rolled_out(all_demos, TRAIN, HELD_OUT, n_steps))
        if perturbed:
            errors["perturbed"] = _made_and_rolled_out(four, TRAIN, "perturbed", n_steps)
        for k, (slope, joint) in enumerate(recipes()):
            if slope is None and rows:
                continue  # no warp has no size
            rows.append(dict(shape=name, slope="" if slope is None else slope, joint_rounds=joint,
                             steps=0 if slope is None else n_steps,
                             **{key: float(value[k]) for key, value in errors.items()}))
    return rows


#: selection rules: (name, rule(train, folds) -> index of the recipe kept; 0 is no warp)
RULES = [
    ("training rollouts", lambda tr, fo: int(np.argmin(tr))),
    ("training rollouts, folds veto", lambda tr, fo: (
        lambda k: k if fo[k] < (1 - warp_select.AUTO_HELDOUT_MARGIN) * fo[0] else 0)(
            int(np.argmin(tr)))),
    ("folds", lambda tr, fo: int(np.argmin(fo))),
    ("folds, 2% below no warp", lambda tr, fo: (
        lambda k: k if fo[k] < 0.98 * fo[0] else 0)(int(np.argmin(fo)))),
    ("folds, training within 10%", lambda tr, fo: int(np.argmin(
        np.where(tr <= 1.1 * tr[0], fo, np.inf)))),
    ("folds of no warp and the 4 best in training", lambda tr, fo: (
        lambda kept: kept[int(np.argmin(fo[kept]))])(
            np.r_[0, 1 + np.argsort(tr[1:])[:4]].astype(int))),
]


#: rules on the perturbed starts too (``--perturbed``): rule(train, folds, perturbed)
PERTURBED_RULES = [
    ("perturbed starts", lambda tr, fo, pe: int(np.argmin(pe))),
    ("perturbed starts, folds veto", lambda tr, fo, pe: (
        lambda k: k if fo[k] < fo[0] else 0)(int(np.argmin(pe)))),
    ("training + perturbed starts", lambda tr, fo, pe: int(np.argmin(tr + pe))),
    ("folds + perturbed starts", lambda tr, fo, pe: int(np.argmin(fo + pe))),
]


def score_rules(rows):
    """Markdown lines: per rule (and the oracle), wins, losses above 5%, median ratio."""
    by_shape = {}
    for r in rows:
        by_shape.setdefault(r["shape"], []).append(r)
    columns = ("train", "folds", "heldout", "perturbed")
    table = {s: {k: np.array([r[k] for r in rs]) for k in columns if k in rs[0]}
             for s, rs in by_shape.items()}
    lines = ["| rule | held out lower than no warp | more than 5% higher | median ratio "
             "| kept (shape: recipe row, ratio) |", "|---|---|---|---|---|"]
    rules = [(name, lambda t, rule=rule: rule(t["train"], t["folds"])) for name, rule in RULES]
    if all("perturbed" in t for t in table.values()):
        rules += [(name, lambda t, rule=rule: rule(t["train"], t["folds"], t["perturbed"]))
                  for name, rule in PERTURBED_RULES]
    rules += [("oracle (best held out)", None)]
    for name, rule in rules:
        ratios, kept = [], []
        for shape, t in table.items():
            k = int(np.argmin(t["heldout"])) if rule is None else rule(t)
            ratios.append(t["heldout"][k] / t["heldout"][0])
            if k:
                kept.append(f"{shape}: {k}, {ratios[-1]:.2f}")
        ratios = np.array(ratios)
        lines.append(f"| {name} | {np.sum(ratios < 1)} | {np.sum(ratios > 1.05)} | "
                     f"{np.median(ratios):.3f} | {'; '.join(kept)} |")
    return lines


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_shapes_option(parser)
    parser.add_argument("--out", default="warp_selection_results", metavar="DIR",
                        help="folder for warp_selection.csv and warp_selection.md")
    parser.add_argument("--perturbed", action="store_true",
                        help="also roll every recipe out from the training starts moved "
                             "across the paths, and score the rules that use it")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the many one-start fits' convergence warnings
        for name in args.shapes:
            rows += shape_rows(name, args.perturbed)
            print(f"{name}: " + ", ".join(
                f"{r['slope'] or 'none'}/{r['joint_rounds']}/{r['steps']} "
                + " ".join(f"{r[k]:.2f}" for k in ("train", "folds", "perturbed", "heldout")
                           if k in r)
                for r in rows if r["shape"] == name), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "warp_selection.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["# Choosing a warp recipe: training rollouts, held-out folds, demos 5-7 "
             f"(random_state={SEED}; wall time {time.perf_counter() - t0:.0f} s)", "",
             "Recipe rows per shape: 0 no warp, then (slope, joint rounds) for "
             + ", then for ".join(str(n) for n in _sizes()) + " steps, in the CSV's order.",
             ""]
    lines += score_rules(rows)
    (out / "warp_selection.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'warp_selection.csv'} and warp_selection.md")
    return rows


if __name__ == "__main__":
    main()
