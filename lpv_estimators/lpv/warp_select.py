"""``warp="auto"``: which warp a StableLPVRegressor keeps.

The candidates (no warp, greedy warps towards monotone targets and one
towards straightened targets) are each fitted by LPV-EM; of those whose
velocities fit the samples nearly as well as no warp's, the one whose rollouts
from the demonstrations' starts follow them best is kept and refined in rounds
(:func:`choose_warp`); a warp so chosen is kept only if it also follows
held-out demonstrations better than no warp (:func:`held_out_errors`, by
``AUTO_HELDOUT_MARGIN``); where they refuse it, the same search with smaller
greedy warps follows (``AUTO_FALLBACK_STEPS``; where none of those helps, its
joint fit also starts from a warp that moves nothing,
:func:`~.warp_joint.blank_warp`), whose warp must also get its rollouts home as
often as no warp (``AUTO_ARRIVAL_FRACTION``). Where there is
nothing to choose by or to warp, nothing is searched (:func:`search_skipped`).
The estimator calls :func:`search_warps` once; every LPV-EM run of the search
goes through the estimator's :class:`~lpv_estimators.lpv.runs.LPVEMRuns`.
"""

from dataclasses import replace

import numpy as np

from .._core.em import warn_about_run
from .sink import initial_attractor
from ..policy.gaussian import cholesky_precisions
from ..policy.mixture import velocity as mixture_velocity
from ..policy.warp import TranslationWarp
from .runs import FromParams
from .warp_fit import (
    arrival_fractions, fit_translation_warp, monotone_targets, path_agreement, refine_warp,
    rollout_errors, straightened_targets,
)
from .warp_joint import blank_warp, optimize_warp

__all__ = [
    "AUTO_ARRIVAL_DURATIONS", "AUTO_ARRIVAL_FRACTION", "AUTO_FALLBACK_STEPS",
    "AUTO_HELDOUT_FOLDS", "AUTO_HELDOUT_MARGIN", "AUTO_HELDOUT_RATIO", "AUTO_JOINT_ROUNDS",
    "AUTO_MAX_STATE_DIM", "AUTO_MAX_VELOCITY_RATIO", "AUTO_MIN_DEMO_SAMPLES",
    "AUTO_MIN_PATH_AGREEMENT", "AUTO_REFINE_ROUNDS", "AUTO_REFINE_STEPS",
    "AUTO_STRAIGHTENING", "AUTO_WARP_SLOPES", "AUTO_WARP_STEPS",
    "choose_warp", "greedy_warp", "held_out_errors", "joint_warp", "search_skipped",
    "search_warps", "velocity_error",
]

#: warp steps of ``warp="auto"``
AUTO_WARP_STEPS = 24
#: steps of the smaller greedy warps "auto" searches where held-out demonstrations refused
#: the warp it chose (0, or not fewer than ``AUTO_WARP_STEPS``: no such search)
AUTO_FALLBACK_STEPS = 12
#: a smaller warp (``AUTO_FALLBACK_STEPS``) is kept only if its rollouts from the
#: demonstrations' starts come within this fraction of their start's distance to the
#: attractor, after ``AUTO_ARRIVAL_DURATIONS``, from as many starts as no warp's do
AUTO_ARRIVAL_FRACTION = 0.01
#: demonstration durations after which ``AUTO_ARRIVAL_FRACTION`` is asked
AUTO_ARRIVAL_DURATIONS = 2
#: decrease of the warp's target distance to the goal per unit path length; "auto" tries
#: each (and no warp), an int the first
AUTO_WARP_SLOPES = (0.05, 0.2)
#: how far "auto"'s third greedy warp moves each sample towards its demonstration's
#: straight path to the goal (:func:`~.warp_fit.straightened_targets`; recipe
#: ``"straight"``); 0: no such candidate
AUTO_STRAIGHTENING = 0.5
#: rounds of "auto"'s refinement (steps that bring the demonstrations onto the kept
#: model's own rollouts) and the steps each may add
AUTO_REFINE_ROUNDS = 3
AUTO_REFINE_STEPS = 12
#: rounds in which "auto" refits every step of its best greedy warp together (the latent
#: system fixed, :func:`~.warp_joint.optimize_warp`), then LPV-EM under the result
AUTO_JOINT_ROUNDS = 1
#: "auto" compares rollouts only where some demonstration has this many samples; with
#: shorter recordings it keeps no warp (``warp_skipped_`` says why)
AUTO_MIN_DEMO_SAMPLES = 10
#: folds of demonstrations on which "auto" checks the warp it chose against no warp
AUTO_HELDOUT_FOLDS = 3
#: a warp whose training rollouts err less than this fraction of no warp's is kept
#: without the held-out check
AUTO_HELDOUT_RATIO = 0.5
#: the held-out check keeps a warp only where its folds' error is below no warp's by more
#: than this fraction of it (differences within it are the folds' noise)
AUTO_HELDOUT_MARGIN = 0.02
#: a candidate whose velocities on the training samples err (RMS) by more than this
#: factor of no warp's is not kept, however its rollouts follow (a warp fitted to noise)
AUTO_MAX_VELOCITY_RATIO = 1.25
#: "auto" searches warps for states of at most this many dimensions
AUTO_MAX_STATE_DIM = 3
#: "auto" searches warps only where the velocities point along the demonstrations' paths
#: by at least this mean cosine (:func:`~.warp_fit.path_agreement`)
AUTO_MIN_PATH_AGREEMENT = 0.5


def search_warps(warp, data, runs):
    """LPV-EM under every warp ``warp`` asks for; ``(fits, choice, info)``.

    Parameters
    ----------
    warp : None, "auto" or int
        The estimator's ``warp``.
    data : FitData
    runs : LPVEMRuns
        The estimator's LPV-EM runs.

    Returns
    -------
    fits : list of (EMResult, TranslationWarp or None)
        Every candidate fitted.
    choice : int
        The index of the one kept.
    info : dict
        The ``warp_*`` attributes of ``warp="auto"``.
    """
    z, u, a, settings, bounds = data.z, data.u, data.a, data.settings, data.bounds
    n_state = z.shape[1]
    candidates, info, slopes, goal = [None], {}, [], None
    skipped = search_skipped(warp, data.quasi, bounds, z, u)
    if skipped is not None:
        candidates, info = [TranslationWarp.identity(n_state)], {"warp_skipped": skipped}
    elif warp == "auto" and data.quasi:
        goal = initial_attractor(z, u, settings)
        greedy = _greedy_candidates(z, bounds, goal, None)
        slopes = [slope for slope, _ in greedy]
        candidates = [TranslationWarp.identity(n_state)] + [w for _, w in greedy]
        info["warp_skipped"] = None if greedy else (
            "no warp searched: the demonstrations approach the goal already (no greedy "
            "warp of AUTO_WARP_SLOPES moves a sample)")
    elif warp is not None:
        candidates = [greedy_warp(z, bounds, initial_attractor(z, u, settings),
                                  AUTO_WARP_SLOPES[0], int(warp))]
    # "auto" compares several runs: they do not warn, the kept one does
    search = len(candidates) > 1
    fits = runs.run_all([(z, u, a, w, settings, None, not search) for w in candidates])
    choice = 0
    if search:
        fold_fits = {}  # no warp's fits on the held-out folds: made once, for both searches
        fits, choice, selected = choose_warp(fits, slopes, data, runs, goal,
                                             fold_fits=fold_fits)
        smaller = AUTO_FALLBACK_STEPS  # read once: the full-data and fold warps alike
        if (choice == 0 and selected["warp_heldout_errors"] is not None
                and 0 < smaller < AUTO_WARP_STEPS):
            fits, choice, selected = _smaller_warps(fits, selected, data, runs, goal, smaller,
                                                    fold_fits)
        info.update(selected)
        if runs.warns:
            warn_about_run(fits[choice][0], "LPV-EM")
    return fits, choice, info


def _smaller_warps(fits, selected, data, runs, goal, n_steps, fold_fits=None):
    """Where held-out demonstrations refused the chosen warp (``fits``, ``selected``: the
    search's, its choice no warp): the same search with greedy warps of ``n_steps`` steps
    (no warp's fit, held-out error and fold fits ``fold_fits`` reused), kept if it keeps a
    warp whose rollouts also get home as often as no warp's (:func:`_arrives`)."""
    z, u, a, settings, bounds = data.z, data.u, data.a, data.settings, data.bounds
    greedy = _greedy_candidates(z, bounds, goal, n_steps)
    if not greedy:
        return fits, 0, selected
    small = [fits[0]] + runs.run_all([(z, u, a, w, settings, None, False) for _, w in greedy])
    small, small_choice, small_selected = choose_warp(
        small, [slope for slope, _ in greedy], data, runs, goal, n_steps,
        no_warp=selected["warp_heldout_errors"][0], fold_fits=fold_fits)
    if small_choice == 0 or not _arrives(small, small_choice, data):
        return fits, 0, selected
    return small, small_choice, small_selected


def _arrives(fits, choice, data):
    """Whether the rollouts of candidate ``choice`` from the demonstrations' starts come
    within ``AUTO_ARRIVAL_FRACTION`` of their start's distance to the attractor, after
    ``AUTO_ARRIVAL_DURATIONS`` demonstration durations, from as many starts as no warp's
    (the first) do: a warp may follow the paths more closely and slower, which the rollouts'
    DTW does not see."""
    z, u, bounds = data.z, data.u, data.bounds
    arrived = [np.sum(arrival_fractions(best.params, warp, z, u, bounds,
                                        AUTO_ARRIVAL_DURATIONS) <= AUTO_ARRIVAL_FRACTION)
               for best, warp in (fits[0], fits[choice])]
    return arrived[1] >= arrived[0]


def _greedy_candidates(state, bounds, goal, n_steps):
    """``(slope, greedy warp)`` of every ``AUTO_WARP_SLOPES`` whose warp moves a sample (one
    that moves none is the identity, fitted already), then of ``"straight"``
    (``AUTO_STRAIGHTENING > 0``) where one of those does: demonstrations that approach
    the goal all the way need no warp for ``V`` to fall along them, straight or not."""
    greedy = [(slope, greedy_warp(state, bounds, goal, slope, n_steps))
              for slope in AUTO_WARP_SLOPES]
    greedy = [(slope, w) for slope, w in greedy if w.n_steps]
    if greedy and AUTO_STRAIGHTENING > 0:
        straight = greedy_warp(state, bounds, goal, "straight", n_steps)
        greedy += [("straight", straight)] if straight.n_steps else []
    return greedy


def start_warp(state, bounds, goal, slope, n_steps=None):
    """The warp a recipe starts from: the :func:`greedy_warp` of ``slope``, or for
    ``slope="blank"`` the :func:`~.warp_joint.blank_warp` of ``n_steps`` (None:
    ``AUTO_WARP_STEPS``)."""
    if slope == "blank":
        return blank_warp(state, AUTO_WARP_STEPS if n_steps is None else n_steps)
    return greedy_warp(state, bounds, goal, slope, n_steps)


def greedy_warp(state, bounds, goal, slope, n_steps=None):
    """``Phi`` (dimensionless) of at most ``n_steps`` steps (None: ``AUTO_WARP_STEPS``,
    read at every call) towards the monotone targets of ``slope`` around ``goal``, or
    for ``slope="straight"`` the straightened targets of ``AUTO_STRAIGHTENING``."""
    if slope == "straight":
        targets = straightened_targets(state, bounds, goal, AUTO_STRAIGHTENING)
    else:
        targets = monotone_targets(state, bounds, goal, slope)
    return fit_translation_warp(state, targets, AUTO_WARP_STEPS if n_steps is None else n_steps)


def choose_warp(fits, slopes, data, runs, goal, n_steps=None, no_warp=None, fold_fits=None):
    """The candidate ``warp="auto"`` keeps: joint and refinement rounds, then the held-out check.

    ``fits`` are ``(best, warp)`` of the candidates: the identity warp, then
    the greedy warps ``greedy_warp(state, bounds, goal, slope, n_steps)`` of
    ``slopes`` (those of ``AUTO_WARP_SLOPES`` and ``"straight"`` whose warp moves
    some sample),
    each fitted by ``runs.run`` on ``data``; ``no_warp``: no warp's held-out
    error where an earlier check measured it, ``fold_fits`` its fits on the folds
    (:func:`held_out_errors`). Returns
    ``(fits, choice, info)``: the candidates with the joint rounds' and
    refinement rounds' two each (the kept system under
    the new warp, LPV-EM refitted under it), the index kept, and
    ``warp_rollout_errors`` / ``warp_heldout_errors`` for the estimator's
    attributes.
    """
    z, u, a, settings, bounds = data.z, data.u, data.a, data.settings, data.bounds
    errors = [rollout_errors(best.params, warp, z, u, bounds) for best, warp in fits]
    # how each candidate was made: (its greedy warp's slope, joint rounds); the
    # held-out check makes it again on the training folds
    recipes = [(None, 0)] + [(slope, 0) for slope in slopes]
    fits, errors, recipes = _joint_rounds(fits, errors, recipes, data, runs, n_steps)
    velocity = [velocity_error(fit.params, w, z, u) for fit, w in fits]
    choice = _kept(errors, velocity)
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
        refit = runs.run(z, u, a, warp, settings, FromParams(params), warn=False)
        fits = fits + [(replace(best, params=params), warp), refit]
        errors += [kept_errors, rollout_errors(refit[0].params, warp, z, u, bounds)]
        velocity += [velocity_error(fit.params, w, z, u) for fit, w in fits[-2:]]
        recipes += [recipes[choice]] * 2
        start, choice = choice, _kept(errors, velocity)
        if choice == start:  # neither is kept: the next round would add the same steps
            break
    mean = np.array([np.mean(e) for e in errors])
    info = {"warp_rollout_errors": mean, "warp_velocity_errors": np.array(velocity),
            "warp_heldout_errors": None}
    if choice != 0 and not mean[choice] < AUTO_HELDOUT_RATIO * mean[0]:
        # the training demonstrations chose a warp, by a margin held-out ones
        # might not confirm: they decide whether the way it was made (or, for a
        # jointly fitted warp, its greedy start) generalizes better than no warp
        slope, joint_rounds = recipes[choice]
        if slope is None:
            # refinement steps on no warp: made without a greedy warp, so the folds
            # could only compare no warp with itself; the refinement is not repeated
            return fits, 0, info
        checked = [(None, 0), (slope, 0)] + ([(slope, joint_rounds)] if joint_rounds else [])
        held_out = held_out_errors(checked, data, runs, goal, n_steps, no_warp, fold_fits)
        info["warp_heldout_errors"] = held_out
        if held_out is not None:
            best = int(np.argmin(held_out))
            # the greedy warp the recipe started from (a blank start is no warp's fit)
            greedy = None if slope == "blank" else recipes.index((slope, 0))
            if best == 0 or not held_out[best] < (1.0 - AUTO_HELDOUT_MARGIN) * held_out[0]:
                choice = 0
            elif best == 1 and joint_rounds and greedy is not None and (
                    velocity[greedy] <= AUTO_MAX_VELOCITY_RATIO * velocity[0]):
                # the greedy warp, without the joint fit; no warp where its own rollouts
                # follow the training demonstrations no better than no warp's
                choice = greedy if mean[greedy] < mean[0] else 0
    return fits, choice, info


def _kept(errors, velocity):
    """The candidate whose rollouts follow best (``errors``), of those whose velocity
    errors do not exceed ``AUTO_MAX_VELOCITY_RATIO`` times no warp's (the first)."""
    mean = np.array([np.mean(e) for e in errors])
    eligible = np.asarray(velocity) <= AUTO_MAX_VELOCITY_RATIO * velocity[0]
    eligible[0] = True
    return int(np.flatnonzero(eligible)[np.argmin(mean[eligible])])


def velocity_error(params, warp, state, velocity):
    """RMS error of the warped policy's velocities ``J_Phi^-1 f(Phi(x))`` on the samples."""
    chol = cholesky_precisions(params.covariances)
    _, predicted = warp.pull_back(state, lambda z: mixture_velocity(
        z, z, params.attractor, params.A, params.weights, params.means, chol))
    return float(np.sqrt(np.mean(np.sum((predicted - velocity) ** 2, axis=1))))


def _joint_rounds(fits, errors, recipes, data, runs, n_steps=None):
    """The candidates, errors and recipes with ``AUTO_JOINT_ROUNDS`` rounds' two each.

    From the greedy candidate (not the identity) whose rollouts follow the
    demonstrations best: all its steps refitted together with the latent
    system fixed (:func:`joint_warp`; the system under the new warp is a
    candidate), then LPV-EM refitted under it from that system's
    responsibilities (the second, and the next round's start). In the
    smaller warps' search (``n_steps`` given), where that greedy warp's
    rollouts follow no better than no warp's, the same rounds also start
    from :func:`~.warp_joint.blank_warp` under no warp's system (recipe
    slope ``"blank"``).
    """
    if len(fits) < 2:
        return fits, errors, recipes
    z, u, a, settings, bounds = data.z, data.u, data.a, data.settings, data.bounds
    k = 1 + int(np.argmin([np.mean(e) for e in errors[1:]]))
    starts = [(fits[k], recipes[k][0])]
    if n_steps is not None and not np.mean(errors[k]) < np.mean(errors[0]):
        starts.append(((fits[0][0], blank_warp(z, n_steps)), "blank"))
    for (best, warp), slope in starts:
        for rounds in range(1, AUTO_JOINT_ROUNDS + 1):
            made = joint_warp(best.params, warp, z, u)
            if made is None:
                break
            joint, params = made
            refit = runs.run(z, u, a, joint, settings, FromParams(params), warn=False)
            fits = fits + [(replace(best, params=params), joint), refit]
            errors = errors + [rollout_errors(params, joint, z, u, bounds),
                               rollout_errors(refit[0].params, joint, z, u, bounds)]
            recipes = recipes + [(slope, rounds)] * 2
            best, warp = refit
    return fits, errors, recipes


def joint_warp(params, warp, z, u):
    """:func:`~.warp_joint.optimize_warp` of ``warp`` under ``params``; None: no gain.

    Returns the jointly fitted warp and ``params`` with ``z*`` moved so that
    ``x* = Phi^{-1}(z*)`` stays exactly where it was (the fit's pin term holds
    it only nearly).
    """
    if warp.n_steps == 0:
        return None
    x_star = warp.inverse(params.attractor[None])
    joint = optimize_warp(params, warp, z, u, x_star[0])
    if joint is None:
        return None
    return joint, replace(params, attractor=joint.transform(x_star)[0])


def held_out_errors(recipes, data, runs, goal, n_steps=None, no_warp=None, fold_fits=None):
    """Mean rollout error on held-out demonstrations of each way of making a warp.

    A recipe with joint rounds must follow the one without them of the same
    slope (its start, fitted once per fold for both). ``n_steps``: the greedy
    warps' size (None: ``AUTO_WARP_STEPS``); ``no_warp``: no warp's error,
    known from an earlier check on the same folds (not fitted again);
    ``fold_fits``: a dict that keeps no warp's LPV-EM fit of each fold where
    one is made, by fold; the blank recipe reads it (its warp moves nothing,
    so LPV-EM under it is no warp's fit) instead of fitting again.

    The demonstrations are dealt round-robin to ``AUTO_HELDOUT_FOLDS``
    folds. For every fold and recipe ``(slope, joint_rounds)`` the warp is
    made again from the other folds alone: none (slope None), or the
    greedy warp of that slope (or ``"straight"``) around ``goal`` or the blank warp
    (:func:`start_warp`), and LPV-EM is fitted under it (one start,
    :meth:`~.runs.LPVEMRuns.one_start`); where the recipe had joint rounds,
    one joint round follows (the warp refitted under that system, then LPV-EM under
    the result). The rollouts are compared with each held-out
    demonstration (:func:`~lpv_estimators.lpv.warp_fit.rollout_errors`).
    None when there are fewer than two demonstrations, or a fold leaves
    too few samples to fit (quasi-LPV data, dimensionless units).
    """
    z, u, settings, bounds = data.z, data.u, data.settings, data.bounds
    if len(bounds) < 2:
        return None
    fold = np.arange(len(bounds)) % min(len(bounds), AUTO_HELDOUT_FOLDS)
    labels, serial, folds = np.unique(fold), runs.serial(), []
    for k in labels:
        z_train, u_train, train_bounds = _gather(z, u, [b for b, f in zip(bounds, fold)
                                                        if f != k])
        if len(z_train) < max(2 * runs.n_components, 10):
            return None
        ends = np.array([b for _, b in train_bounds[:-1]], dtype=int)
        sub = replace(settings, demo_ends=ends - 1 if len(ends) else None)
        test = _gather(z, u, [b for b, f in zip(bounds, fold) if f == k])
        cached = None if fold_fits is None else fold_fits.get(k)
        folds.append((recipes, (z_train, u_train, train_bounds, sub), test, serial, goal,
                      n_steps, no_warp is not None, cached))
    # the folds are independent: in parallel where the estimator's n_jobs asks
    totals = runs.call_all(_fold_errors, folds)
    for k, (_, no_warp_fit) in zip(labels, totals):
        if fold_fits is not None and no_warp_fit is not None:
            fold_fits[k] = no_warp_fit
    means = np.sum([t for t, _ in totals], axis=0) / len(bounds)
    if no_warp is not None:
        means[[slope is None for slope, _ in recipes]] = no_warp
    return means


def _fold_errors(recipes, train, test, runs, goal, n_steps, known, cached):
    """One fold of :func:`held_out_errors`: ``(summed rollout errors on the held-out
    demonstrations per recipe, no warp's fit on the fold or None)``.

    ``train`` is ``(z, u, bounds, settings)`` of the other folds' demonstrations,
    ``test`` ``(z, u, bounds)`` of the fold's; ``known``: no warp's error is
    known (its recipe is skipped); ``cached``: no warp's fit on this fold, made
    by an earlier check (the blank recipe starts from it), or None.
    """
    z_train, u_train, train_bounds, sub = train
    z_test, u_test, test_bounds = test
    totals = np.zeros(len(recipes))
    made, no_warp_fit = {}, None
    for j, (slope, joint_rounds) in enumerate(recipes):
        if slope is None and known:
            continue
        if joint_rounds:  # from the greedy fit of this fold, as in the joint rounds
            best, warp = made[slope]
            fitted = joint_warp(best.params, warp, z_train, u_train)
            if fitted is not None:  # and LPV-EM under it
                params = best.params
                best, warp = runs.run(z_train, u_train, z_train, fitted[0], sub,
                                      FromParams(params), warn=False)
        elif slope == "blank" and cached is not None:
            best, warp = made[slope] = cached, start_warp(z_train, train_bounds, goal, slope,
                                                          n_steps)
        else:
            warp = (TranslationWarp.identity(z_train.shape[1]) if slope is None
                    else start_warp(z_train, train_bounds, goal, slope, n_steps))
            # quasi-LPV: the scheduling parameters are the state itself
            best, warp = made[slope] = runs.run(z_train, u_train, z_train, warp, sub,
                                                runs.one_start, warn=False)
            if slope is None:
                no_warp_fit = best
        totals[j] = np.sum(rollout_errors(best.params, warp, z_test, u_test, test_bounds))
    return totals, no_warp_fit


def _gather(z, u, bounds):
    """The rows of the demonstrations ``bounds``, and their bounds in the gathered rows."""
    edges = np.concatenate([[0], np.cumsum([b - a for a, b in bounds])])
    rows = np.concatenate([np.arange(a, b) for a, b in bounds])
    return z[rows], u[rows], list(zip(edges[:-1], edges[1:]))


def search_skipped(warp, quasi, bounds, state, velocity):
    """Why ``warp="auto"`` searches no warp on these data (None: it searches).

    Its choice compares rollouts with the demonstrations, which says nothing
    on recordings of a few samples each, and which external scheduling
    parameters do not allow (their future values are not the model's).
    Above ``AUTO_MAX_STATE_DIM`` dimensions it is not searched: its cost
    grows with the dimension, and there it kept no warp that fitted better
    (the measurements are in the results, ``docs/results/warp_default``).
    Samples whose velocities do not point along their path
    (:func:`~.warp_fit.path_agreement` below ``AUTO_MIN_PATH_AGREEMENT``) are
    no trajectories for rollouts to follow.
    """
    if warp != "auto":
        return None
    if not quasi:
        return ("no warp searched: with external scheduling parameters there are no "
                "rollouts to choose a warp by (an int warp fits one)")
    n_state = state.shape[1]
    if n_state > AUTO_MAX_STATE_DIM:
        return (f"no warp searched: the state has {n_state} dimensions, more than "
                f"AUTO_MAX_STATE_DIM={AUTO_MAX_STATE_DIM} (an int warp fits one)")
    longest = max((b - a for a, b in bounds), default=0)
    if longest < AUTO_MIN_DEMO_SAMPLES:
        return (f"no warp searched: the longest demonstration has {longest} samples, "
                f"fewer than AUTO_MIN_DEMO_SAMPLES={AUTO_MIN_DEMO_SAMPLES}")
    agreement = path_agreement(state, velocity, bounds)
    if not agreement >= AUTO_MIN_PATH_AGREEMENT:
        return (f"no warp searched: the velocities point along the demonstrations' paths "
                f"by a mean cosine of {agreement:.2f}, below AUTO_MIN_PATH_AGREEMENT="
                f"{AUTO_MIN_PATH_AGREEMENT} (samples in time order per sequence_ids?)")
    return None
