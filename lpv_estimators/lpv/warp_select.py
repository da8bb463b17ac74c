"""``warp="auto"``: which warp a StableLPVRegressor keeps.

The candidates (no warp, and greedy warps towards monotone targets) are each
fitted by LPV-EM; the one whose rollouts from the demonstrations' starts
follow them best is kept and refined in rounds (:func:`choose_warp`); a
warp so chosen is kept only if it also follows held-out demonstrations
better than no warp (:func:`held_out_errors`). The estimator hands in its
LPV-EM run (``run_em``) and its initialization, so this module holds the
choice and nothing else.
"""

from dataclasses import replace

import numpy as np
from scipy.special import logsumexp
from sklearn.utils import check_random_state

from .em import log_joint
from .warp_fit import refine_warp, rollout_errors

__all__ = [
    "AUTO_HELDOUT_FOLDS", "AUTO_MIN_DEMO_SAMPLES", "AUTO_REFINE_ROUNDS", "AUTO_REFINE_STEPS",
    "AUTO_WARP_SLOPES", "AUTO_WARP_STEPS", "choose_warp", "held_out_errors", "posterior",
    "search_skipped",
]

#: warp steps of ``warp="auto"``
AUTO_WARP_STEPS = 24
#: decrease of the warp's target distance to the goal per unit path length; "auto" tries
#: each (and no warp), an int the first
AUTO_WARP_SLOPES = (0.05, 0.2)
#: rounds of "auto"'s refinement (steps that bring the demonstrations onto the kept
#: model's own rollouts) and the steps each may add
AUTO_REFINE_ROUNDS = 3
AUTO_REFINE_STEPS = 12
#: "auto" compares rollouts only where some demonstration has this many samples; with
#: shorter recordings it keeps no warp (``warp_skipped_`` says why)
AUTO_MIN_DEMO_SAMPLES = 10
#: folds of demonstrations on which "auto" checks the warp it chose against no warp
AUTO_HELDOUT_FOLDS = 3


def choose_warp(fits, z, u, a, bounds, settings, run_em, initial_responsibilities, seed,
                n_components):
    """The candidate ``warp="auto"`` keeps, after refinement rounds and the held-out check.

    ``fits`` are ``(best, warp)`` of the candidates (the identity warp
    first), each fitted by ``run_em(z, u, a, warp, settings, initial)``.
    Returns ``(fits, choice, info)``: the candidates with the refinement
    rounds' two each (the kept system under the refined warp, LPV-EM refitted
    under it), the index kept, and ``warp_rollout_errors`` /
    ``warp_heldout_errors`` for the estimator's attributes.
    """
    errors = [rollout_errors(best.params, warp, z, u, bounds) for best, warp in fits]
    choice = int(np.argmin([np.mean(e) for e in errors]))
    # then steps that bring the demonstrations onto the kept system's flow
    # (z* moves with them, x* stays); each round's fixed-system candidate
    # is lower than the round's start
    for _ in range(AUTO_REFINE_ROUNDS):
        best, warp = fits[choice]
        refined = refine_warp(best.params, warp, z, u, bounds, AUTO_REFINE_STEPS,
                              errors[choice])
        if refined is None:
            break
        # the kept system under the refined warp, and LPV-EM refitted under it
        warp, params, kept_errors = refined
        # LPV-EM refitted from the kept system's responsibilities (its own
        # local optimum under the new warp, in a few iterations)
        refit = run_em(z, u, a, warp, settings, lambda a, z, u: [posterior(a, z, u, params)])
        fits = fits + [(replace(best, params=params), warp), refit]
        errors += [kept_errors, rollout_errors(refit[0].params, warp, z, u, bounds)]
        choice = int(np.argmin([np.mean(e) for e in errors]))
    info = {"warp_rollout_errors": np.array([np.mean(e) for e in errors]),
            "warp_heldout_errors": None}
    if choice != 0:
        # the training demonstrations chose a warp; held-out ones decide whether
        # it generalizes better than no warp
        held_out = held_out_errors([fits[0][1], fits[choice][1]], z, u, bounds, settings,
                                   run_em, initial_responsibilities, seed, n_components)
        info["warp_heldout_errors"] = held_out
        if held_out is not None and not held_out[1] < held_out[0]:
            choice = 0
    return fits, choice, info


def held_out_errors(warps, z, u, bounds, settings, run_em, initial_responsibilities,
                seed, n_components):
    """Mean rollout error on held-out demonstrations of LPV-EM under each warp.

    The demonstrations are dealt round-robin to ``AUTO_HELDOUT_FOLDS``
    folds; under every warp (held fixed), LPV-EM is fitted on the other
    folds (one k-means start) and its rollouts are compared with each
    held-out demonstration (:func:`~lpv_estimators.lpv.warp_fit.rollout_errors`).
    None when there are fewer than two demonstrations, or a fold leaves
    too few samples to fit (quasi-LPV data, dimensionless units).
    """
    if len(bounds) < 2:
        return None
    fold = np.arange(len(bounds)) % min(len(bounds), AUTO_HELDOUT_FOLDS)
    totals = np.zeros(len(warps))
    for k in np.unique(fold):
        train = [b for b, f in zip(bounds, fold) if f != k]
        test = [b for b, f in zip(bounds, fold) if f == k]
        rows = np.concatenate([np.arange(a, b) for a, b in train])
        if len(rows) < max(2 * n_components, 10):
            return None
        ends = np.cumsum([b - a for a, b in train])[:-1] - 1
        sub = replace(settings, demo_ends=ends if len(ends) else None)
        z_test = np.concatenate([z[a:b] for a, b in test])
        u_test = np.concatenate([u[a:b] for a, b in test])
        edges = np.concatenate([[0], np.cumsum([b - a for a, b in test])])
        test_bounds = list(zip(edges[:-1], edges[1:]))

        def initial(a, z, u):
            return [initial_responsibilities(a, check_random_state(seed))]

        z_train = z[rows]  # quasi-LPV: the scheduling parameters are the state itself
        for j, warp in enumerate(warps):
            best, _ = run_em(z_train, u[rows], z_train, warp, sub, initial)
            totals[j] += np.sum(rollout_errors(best.params, warp, z_test, u_test,
                                               test_bounds))
    return totals / len(bounds)


def posterior(alpha, state, velocity, params):
    """The responsibilities of LPV parameters ``params`` for the samples (dimensionless)."""
    log_p = log_joint(alpha, state, velocity, params)
    return np.exp(log_p - logsumexp(log_p, axis=1, keepdims=True))


def search_skipped(warp, quasi, bounds):
    """Why ``warp="auto"`` searches no warp on these data (None: it searches).

    Its choice compares rollouts with the demonstrations, which says nothing
    on recordings of a few samples each.
    """
    if warp != "auto" or not quasi:
        return None
    longest = max((b - a for a, b in bounds), default=0)
    if longest < AUTO_MIN_DEMO_SAMPLES:
        return (f"no warp searched: the longest demonstration has {longest} samples, "
                f"fewer than AUTO_MIN_DEMO_SAMPLES={AUTO_MIN_DEMO_SAMPLES}")
    return None
