"""HMM-LPV on chained LASA task sequences: segmentation, attractors, rollouts, a plain HMM.

The paper's section 3: real LASA shapes chained into task sequences with known
subtask labels and attractors (``make_lasa_sequence``), left-to-right or
periodic, 7 demonstrations, fitted by ``HMMLPVSequencer`` with one subtask per
shape and otherwise default parameters. Each sequence is fitted with both
Lyapunov forms of the subtasks (``lyapunov="identity"``, the paper, and
``"learned"``) unless ``--lyapunov`` picks one, and segmented by the baseline
users would reach for: hmmlearn's ``GaussianHMM`` on ``[x, x_dot]`` with the
same number of states and the topology's transition mask (needs the ``bench``
extra; skipped without hmmlearn).

Robustness to data as recorded (``--variants``): the same chains sampled the
way a sensor records them (``make_lasa_sequence`` options: no exact sample
at rest, a random sampling phase, velocity noise, position noise with
velocities by Savitzky-Golay, pauses, gaps at the hand-overs), and chains
built independently of ``make_lasa_sequence`` (``recorded_chains.py``).

    python benchmarks/sequence_benchmark.py            # quick: 2 sequences, ~30 s
    python benchmarks/sequence_benchmark.py --full     # 10 sequences x 5 seeds, ~15 min
    python benchmarks/sequence_benchmark.py --full --csv seq.csv --figure rollouts.png
    python benchmarks/sequence_benchmark.py --variants all --lyapunov identity   # quick
    python benchmarks/sequence_benchmark.py --full --variants all --lyapunov identity \
        --csv docs/results/sequences/robustness.csv --baseline-cache baselines.json \
        --markdown docs/results/sequences/robustness.md  # 1 process: ~33 min a seed
    python benchmarks/sequence_benchmark.py --summarize robustness.csv   # tables so far

Rows go to the CSV as they are done (seed by seed), so a stopped run leaves its
finished fits; ``--summarize`` prints the tables of any such CSV. Most of a fit's
time is its rollouts (2 x 7 starts for up to 3 demonstration durations), run as
one ``simulate`` call; the GaussianHMM baseline is cached per chain, variant,
seed and data with ``--baseline-cache``.
"""

import argparse
import csv
import hashlib
import json
import time
import warnings
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from lpv_estimators import HMMLPVSequencer, estimate_n_subtasks
from lpv_estimators.datasets import make_lasa_sequence
from lpv_estimators.metrics import dtw_distance

from common.recorded_chains import chain_lasa_demos

try:
    from common.sequence_baselines import fit_gaussian_hmm
except ImportError:  # hmmlearn missing, or run from another directory
    try:
        from benchmarks.common.sequence_baselines import fit_gaussian_hmm
    except ImportError:
        fit_gaussian_hmm = None

LEFT_TO_RIGHT = [
    ["Line", "Worm", "GShape"],
    ["Worm", "GShape", "Line", "DoubleBendedLine"],
    ["Angle", "CShape", "Sshape"],
    ["BendedLine", "Sine", "heee", "Leaf_2"],
    ["Line", "LShape", "Spoon", "JShape_2"],
]
PERIODIC = [
    ["GShape", "Line", "Sine"],
    ["Worm", "Line", "DoubleBendedLine"],
    ["Angle", "CShape", "Sshape"],
    ["Line", "LShape", "Spoon", "JShape_2"],
    ["Sine", "Worm", "Line", "CShape"],
]
QUICK = [(["Line", "Worm", "GShape"], False), (["Worm", "Line", "DoubleBendedLine"], True)]
# the data: as make_lasa_sequence always gave it ("exact": every segment keeps its
# exact end sample, at rest), or as recorded (no exact rest sample, random phase)
RECORDED = dict(keep_end=False, phase="random")
VARIANTS = {
    "exact": {},
    "phase": RECORDED,
    "vnoise2": dict(RECORDED, velocity_noise=0.02),
    "vnoise5": dict(RECORDED, velocity_noise=0.05),
    "pos0.5": dict(RECORDED, position_noise=0.5, velocities="savgol"),
    "pause": dict(RECORDED, pause=(0.0, 0.5)),
    "gap5": dict(RECORDED, gap=5.0),
    "independent": None,  # chain_lasa_demos: every 4th sample, irregular waypoints
}


def make_chain(shapes, periodic, seed, variant, subsample):
    """The demonstrations of one chain in one variant (see VARIANTS)."""
    if VARIANTS[variant] is None:
        return chain_lasa_demos(shapes, periodic=periodic, every=4, seed=seed)
    return make_lasa_sequence(shapes, periodic=periodic, subsample=subsample,
                              random_state=seed, **VARIANTS[variant])
FULL = [(s, False) for s in LEFT_TO_RIGHT] + [(s, True) for s in PERIODIC]


def best_relabelling(labels, truth, periodic, S):
    """Shift ``k`` of the subtask indices that matches the truth best (0 for left-to-right)."""
    if not periodic:
        return 0
    return max(range(S), key=lambda k: np.mean((labels + k) % S == truth))


def _task_done(traj, sub, model, periodic):
    """Whether each rollout completed the task (see LEGEND: arrive)."""
    S = model.n_subtasks
    if not periodic:
        return (sub[:, -1] == S - 1) & (
            np.linalg.norm(traj[:, -1] - model.attractors_[-1], axis=1) < 0.5)
    ok = []
    for s in sub:
        ch = s[1:][s[1:] != s[:-1]]
        prev = np.r_[s[0], ch[:-1]]
        ok.append(len(ch) >= 2 * S and np.all(ch == (prev + 1) % S))
    return np.array(ok)


def rollout_success(model, seq):
    """Rollouts from the demo starts that complete the task, unkicked and kicked.

    Returns the shares that complete it within the fixed horizons (30 s
    left-to-right, 50 s periodic; kicked left-to-right 60 s) and within the
    demonstrations' own time scale (3 times the longest demonstration, kicked
    25 s more; never shorter than the fixed horizons), and the share of the
    unkicked steps (fixed horizon) with the stabilizing input; see LEGEND.
    Every set is one ``simulate`` call to the longest horizon, judged on its
    prefixes (the rows are independent: the unkicked ones get a zero
    perturbation), which halves the per-step overhead.
    """
    ids = seq.sequence_ids
    x0 = seq.data[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])]
    m = len(x0)
    n_plain = 5000 if seq.periodic else 3000
    n_kicked = 5000 if seq.periodic else 6000
    durations = [np.ptp(seq.time[ids == d]) for d in np.unique(ids)]
    n_scaled = max(n_plain, int(np.ceil(3 * max(durations) / 0.01)))
    n_scaled_kicked = max(n_kicked, n_scaled + 2500)
    n_steps = max(n_kicked, n_scaled_kicked)
    # a 5 mm kick every second during the first 25 s of the kicked rollouts
    rng = np.random.default_rng(0)
    kicks = np.zeros((2 * m, n_steps, 2))
    kicks[m:, :2500:100] = rng.normal(scale=5.0, size=kicks[m:, :2500:100].shape)
    traj, sub, corr = model.simulate(np.vstack([x0, x0]), dt=0.01, n_steps=n_steps,
                                     perturbation=kicks)

    def done(rows, n):
        return float(_task_done(traj[rows, :n + 1], sub[rows, :n + 1], model,
                                seq.periodic).mean())
    plain, kicked = slice(0, m), slice(m, 2 * m)
    return dict(arrive=done(plain, n_plain), arrive_kicked=done(kicked, n_kicked),
                arrive_scaled=done(plain, n_scaled),
                arrive_kicked_scaled=done(kicked, n_scaled_kicked),
                stab_input=float(corr[plain, :n_plain].mean()))


def _runs(labels):
    """(label, start, stop) of each run of equal consecutive labels."""
    edges = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1], True])
    return [(int(labels[a]), a, b) for a, b in zip(edges[:-1], edges[1:])]


def _trim(traj, sub, model, n_visits):
    """The rollout up to the end of its ``n_visits``-th subtask visit.

    The last visit ends where the rollout first comes within 0.5 mm of that
    subtask's attractor (a left-to-right rollout then stays there).
    """
    runs = _runs(sub)[:n_visits]
    s, a, b = runs[-1]
    near = np.flatnonzero(np.linalg.norm(traj[a:b] - model.attractors_[s], axis=1) < 0.5)
    stop = a + near[0] + 1 if len(near) else b
    return traj[:stop], sub[:stop], runs[:-1] + [(s, a, stop)]


def rollout_fidelity(model, seq, shift):
    """DTW of rollouts from the demo starts against the demos, whole and per subtask.

    Each demonstration is replayed from its first state at its median sample
    spacing for up to 3 times its duration, up to the end of as many subtask
    visits as the demonstration makes (see :func:`_trim`). ``whole``: DTW /
    (n + m) of the two paths (mm). ``per_subtask[s]``: the same between the
    k-th visit of subtask ``s`` in the demo (true labels) and in the rollout
    (its current subtask, relabelled by ``shift``), averaged over the visits;
    a visit the rollout does not make is left out (``missed`` counts them).
    """
    S = model.n_subtasks
    whole, per = [], [[] for _ in range(S)]
    missed = 0
    for d in np.unique(seq.sequence_ids):
        rows = np.flatnonzero(seq.sequence_ids == d)
        demo, truth = seq.data[rows], seq.subtasks[rows]
        steps = np.diff(seq.time[rows])
        dt = float(np.median(steps[steps > 0]))
        traj, sub, _ = model.simulate(demo[:1], dt=dt, n_steps=3 * (len(rows) - 1))
        demo_runs = _runs(truth)
        traj, sub, roll_runs = _trim(traj[0], (sub[0] + shift) % S, model, len(demo_runs))
        whole.append(dtw_distance(demo, traj, normalize=True))
        done = {}
        for s, a, b in demo_runs:
            visit = done.get(s, 0)
            done[s] = visit + 1
            matches = [(x, y) for t, x, y in roll_runs if t == s]
            if visit >= len(matches):
                missed += 1
                continue
            x, y = matches[visit]
            per[s].append(dtw_distance(demo[a:b], traj[x:y], normalize=True))
    per_subtask = np.array([np.mean(p) if p else np.nan for p in per])
    return float(np.mean(whole)), per_subtask, missed


LEGEND = """\
columns:
  shapes        the LASA shapes chained into the sequence, in subtask order 1..S
  top           topology: ltr left-to-right (ends at the last attractor); per periodic
                (2 cycles)
  lyapunov      the subtasks' Lyapunov form: identity (A + A^T >= eps I) or learned P
  seed          random_state of the sequence (which LASA demo goes where) and of the fit
  N             training samples
  fit (s)       wall time of HMMLPVSequencer.fit with defaults (n_init=1)
  label acc.    share of samples whose Viterbi subtask (predict_subtasks) is the true one
                (periodic: best cyclic relabelling)
  attr. err     distance of the learned attractors from the true ones (mm): median (max)
  arrive        share of the rollouts from the demo starts (Euler, dt 0.01 s) that succeed:
                left-to-right: in the last subtask within 0.5 mm of its attractor after
                30 s; periodic: at least 2 full cycles in order within 50 s
  kicked        the same with a random kick (normal, 5 mm per coordinate) every second for
                the first 25 s (left-to-right rollouts then run 60 s)
  3T, 3T kicked the same two within the demonstrations' time scale: 3 times the longest
                demonstration (kicked: 25 s more), never shorter than the fixed horizons
                (CSV: arrive_scaled, arrive_kicked_scaled)
  stab.         share of the unkicked rollouts' steps with the stabilizing input (eq. 19)
  DTW (mm)      rollout from each demo start (its sample spacing, up to 3 demo durations,
                cut when it has made the demo's subtask visits) against the demo: DTW /
                (n + m), mean over demos; worst s.: the same between the subtask's
                visits in demo and rollout, worst subtask
  est. S        estimate_n_subtasks(X, y, sequence_ids)
  variant       the data (--variants): exact (make_lasa_sequence's defaults), phase (no
                exact sample at rest, random sampling phase), vnoise2 / vnoise5 (and 2% /
                5% of the median speed of velocity noise), pos0.5 (and 0.5 mm position
                noise, velocities by Savitzky-Golay), pause (and 0-0.5 s pauses at the
                hand-overs), gap5 (and 5 mm gaps there), independent (chains built without
                make_lasa_sequence: recorded_chains.py, every 4th sample)
  HMM acc.      label accuracy of hmmlearn's GaussianHMM on [x, x_dot] (full covariances,
                the topology's transition mask, best of 5 restarts); HMM fit (s) its time
  warn.         warnings raised by the fit and rollouts (e.g. ConvergenceWarning)
summary table (per sequence and form, over the seeds):
  ok            fits with label acc. >= 0.95 and every attractor within 2.5 mm
  max err (mm)  median over seeds of the worst attractor error; the other columns are
                medians of the columns above"""

COLUMNS = ["shapes", "topology", "variant", "lyapunov", "seed", "N", "est_n_subtasks", "fit_s", "n_iter", "label_acc",
           "attractor_err_median_mm", "attractor_err_max_mm", "arrive", "arrive_kicked",
           "arrive_scaled", "arrive_kicked_scaled", "stab_input", "dtw_mm", "dtw_worst_subtask_mm", "dtw_per_subtask_mm",
           "visits_missed", "hmm_label_acc", "hmm_fit_s", "n_warnings"]


def run_case(seq, seed, form, baseline, variant, dtw=True):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        row, model = _run_case(seq, seed, form, baseline, dtw)
    row["n_warnings"] = len(caught)
    row["variant"] = variant
    return row, model


def _run_case(seq, seed, form, baseline, dtw):
    shapes, periodic = seq.shapes, seq.periodic
    S = len(shapes)
    topology = "periodic" if periodic else "left-to-right"
    model = HMMLPVSequencer(n_subtasks=S, topology=topology, lyapunov=form,
                            random_state=seed)
    t0 = time.perf_counter()
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    fit_time = time.perf_counter() - t0
    labels = model.predict_subtasks(seq.data, seq.sequence_ids)
    shift = best_relabelling(labels, seq.subtasks, periodic, S)
    acc = float(np.mean((labels + shift) % S == seq.subtasks))
    err = np.linalg.norm(np.roll(model.attractors_, shift, axis=0) - seq.attractors, axis=1)
    rollouts = rollout_success(model, seq)
    dtw_mm, per, missed = rollout_fidelity(model, seq, shift) if dtw else (
        np.nan, np.full(S, np.nan), 0)
    row = dict(shapes="-".join(shapes), topology="per" if periodic else "ltr", lyapunov=form,
               seed=seed, N=len(seq.data),
               est_n_subtasks=estimate_n_subtasks(seq.data, seq.target, seq.sequence_ids),
               fit_s=fit_time, n_iter=model.n_iter_,
               label_acc=acc, attractor_err_median_mm=float(np.median(err)),
               attractor_err_max_mm=float(err.max()), **rollouts, dtw_mm=dtw_mm,
               dtw_worst_subtask_mm=float(np.max(per)) if dtw else np.nan,
               dtw_per_subtask_mm=" ".join(f"{p:.2f}" for p in per), visits_missed=missed,
               hmm_label_acc=np.nan, hmm_fit_s=np.nan)
    if baseline is not None:
        row["hmm_label_acc"], row["hmm_fit_s"] = baseline
    return row, model


def baseline_for(seq, seed):
    if fit_gaussian_hmm is None:
        return None
    S = len(seq.shapes)
    labels, fit_time, _ = fit_gaussian_hmm(
        seq.data, seq.target, seq.sequence_ids, S,
        "periodic" if seq.periodic else "left-to-right", random_state=seed)
    shift = best_relabelling(labels, seq.subtasks, seq.periodic, S)
    return float(np.mean((labels + shift) % S == seq.subtasks)), fit_time


def cached_baseline(seq, seed, variant, subsample, cache):
    """``baseline_for``, looked up in / added to the JSON file ``cache`` (None: no cache).

    The key is the chain, topology, variant, seed and subsample, and a digest of
    the data, so a changed generator is never served an old result.
    """
    if cache is None:
        return baseline_for(seq, seed)
    digest = hashlib.sha1(np.ascontiguousarray(
        np.column_stack([seq.data, seq.target, seq.subtasks])).tobytes()).hexdigest()[:16]
    key = f"{'-'.join(seq.shapes)}|{int(seq.periodic)}|{variant}|{seed}|{subsample}|{digest}"
    table = json.loads(cache.read_text()) if cache.exists() else {}
    if key not in table:
        table[key] = baseline_for(seq, seed)
        if cache.exists():  # another process may have added entries meanwhile
            table = {**json.loads(cache.read_text()), key: table[key]}
        partial = cache.with_name(cache.name + ".part")  # a reader never sees half a file
        partial.write_text(json.dumps(table, indent=0, sort_keys=True))
        partial.replace(cache)
    return None if table[key] is None else tuple(table[key])


def run_chain(shapes, periodic, seed, variant, forms, subsample, with_baseline, keep_models,
              cache=None):
    """Every form on one (chain, seed, variant): rows (and models when asked)."""
    seq = make_chain(shapes, periodic, seed, variant, subsample)
    baseline = cached_baseline(seq, seed, variant, subsample, cache) if with_baseline \
        else None
    out = []
    for form in forms:
        row, model = run_case(seq, seed, form, baseline, variant, dtw=variant == "exact")
        out.append((row, model if keep_models else None, seq if keep_models else None))
    return out


def print_row(r):
    print(f"{r['shapes']:<36} {r['topology']:<4} {r['variant']:<11} {r['lyapunov']:<8} "
          f"{r['seed']:>4} {r['N']:>5} {r['est_n_subtasks']:>3} {r['fit_s']:>7.2f} "
          f"{r['label_acc']:>10.3f} "
          f"{r['attractor_err_median_mm']:>6.1f} ({r['attractor_err_max_mm']:>5.1f}) "
          f"{r['arrive']:>6.2f} {r['arrive_kicked']:>6.2f} {r['stab_input']:>5.2f} "
          f"{r['dtw_mm']:>8.2f} {r['dtw_worst_subtask_mm']:>8.2f} "
          f"{r['hmm_label_acc']:>8.3f} {r['hmm_fit_s']:>11.2f} {r['n_warnings']:>5}", flush=True)


def is_right(r):
    return r["label_acc"] >= 0.95 and r["attractor_err_max_mm"] <= 2.5


def robustness_table(rows):
    """Per variant and form: the targets' shares over every chain and seed (markdown)."""
    lines = ["| variant | lyapunov | fits | right (acc >= 0.95, max err <= 2.5 mm) | "
             "median acc. | median max err (mm) | est. S right | rollouts complete "
             "(fixed / 3T) | kicked complete (fixed / 3T) | GaussianHMM median acc. | "
             "chains HMM-LPV ahead |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for variant in VARIANTS:
        for form in ("identity", "learned"):
            sel = [r for r in rows if r["variant"] == variant and r["lyapunov"] == form]
            if not sel:
                continue
            chains = sorted({(r["shapes"], r["topology"]) for r in sel})
            ahead = sum(
                np.median([r["label_acc"] for r in sel if (r["shapes"], r["topology"]) == c])
                > np.median([r["hmm_label_acc"] for r in sel
                             if (r["shapes"], r["topology"]) == c]) for c in chains)
            S = {r["shapes"]: len(r["shapes"].split("-")) for r in sel}
            lines.append(
                f"| {variant} | {form} | {len(sel)} | "
                f"{np.mean([is_right(r) for r in sel]):.0%} | "
                f"{np.median([r['label_acc'] for r in sel]):.3f} | "
                f"{np.median([r['attractor_err_max_mm'] for r in sel]):.1f} | "
                f"{np.mean([r['est_n_subtasks'] == S[r['shapes']] for r in sel]):.0%} | "
                f"{_all_done(sel, 'arrive')} | {_all_done(sel, 'arrive_kicked')} | "
                f"{np.nanmedian([r['hmm_label_acc'] for r in sel]):.3f} | "
                f"{ahead}/{len(chains)} |")
    return "\n".join(lines)


def _all_done(rows, name):
    """Share of the fits whose every rollout completes, at the fixed horizon / at 3T."""
    return (f"{np.mean([r[name] == 1.0 for r in rows]):.0%} / "
            f"{np.mean([r[name + '_scaled'] == 1.0 for r in rows]):.0%}")


def chain_table(rows):
    """Per chain and form, over every variant and seed: the targets' shares (markdown)."""
    lines = ["| chain | top | lyapunov | fits | right | median acc. | GaussianHMM median "
             "acc. | HMM-LPV ahead | est. S right | rollouts complete (fixed / 3T) | "
             "kicked complete (fixed / 3T) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for shapes, periodic in FULL + [c for c in QUICK if c not in FULL]:
        for form in ("identity", "learned"):
            key = ("-".join(shapes), "per" if periodic else "ltr", form)
            sel = [r for r in rows if (r["shapes"], r["topology"], r["lyapunov"]) == key]
            if not sel:
                continue
            acc = np.median([r["label_acc"] for r in sel])
            hmm = np.nanmedian([r["hmm_label_acc"] for r in sel])
            lines.append(
                f"| {key[0]} | {key[1]} | {form} | {len(sel)} | "
                f"{np.mean([is_right(r) for r in sel]):.0%} | {acc:.3f} | {hmm:.3f} | "
                f"{'yes' if acc > hmm else 'no'} | "
                f"{np.mean([r['est_n_subtasks'] == len(shapes) for r in sel]):.0%} | "
                f"{_all_done(sel, 'arrive')} | {_all_done(sel, 'arrive_kicked')} |")
    return "\n".join(lines)


def totals_line(rows):
    """The targets over every fit of the run (how many fits, which variants and seeds)."""
    S = {r["shapes"]: len(r["shapes"].split("-")) for r in rows}
    return (f"{len(rows)} fits ({len({r['variant'] for r in rows})} variants, seeds "
            f"{sorted({int(r['seed']) for r in rows})}): right "
            f"{np.mean([is_right(r) for r in rows]):.1%}, est. S right "
            f"{np.mean([r['est_n_subtasks'] == S[r['shapes']] for r in rows]):.1%}, rollouts "
            f"complete {_all_done(rows, 'arrive')}, kicked {_all_done(rows, 'arrive_kicked')}")


def print_summary(rows):
    print("\nsummary per sequence (over seeds): fits with label acc. >= 0.95 and every "
          "attractor within 2.5 mm; medians")
    print(f"{'shapes':<36} {'top':<4} {'variant':<11} {'lyapunov':<8} {'ok':>6} "
          f"{'label acc.':>10} "
          f"{'max err (mm)':>12} {'DTW (mm)':>8} {'HMM acc.':>8} {'fit (s)':>7} "
          f"{'HMM fit (s)':>11}")
    keys = sorted({(r["shapes"], r["topology"], r["variant"], r["lyapunov"]) for r in rows},
                  key=lambda k: (k[1], [r["shapes"] for r in rows].index(k[0]),
                                 list(VARIANTS).index(k[2]), k[3]))
    for key in keys:
        sel = [r for r in rows
               if (r["shapes"], r["topology"], r["variant"], r["lyapunov"]) == key]
        ok = sum(is_right(r) for r in sel)

        def med(name, rows=sel):
            return float(np.median([r[name] for r in rows]))
        print(f"{key[0]:<36} {key[1]:<4} {key[2]:<11} {key[3]:<8} {ok:>3}/{len(sel):<2} "
              f"{med('label_acc'):>10.3f} {med('attractor_err_max_mm'):>12.1f} "
              f"{med('dtw_mm'):>8.2f} {med('hmm_label_acc'):>8.3f} {med('fit_s'):>7.2f} "
              f"{med('hmm_fit_s'):>11.2f}")


def read_rows(path):
    """The rows of a CSV written by this script, with numbers as numbers."""
    text = ("shapes", "topology", "variant", "lyapunov", "dtw_per_subtask_mm")
    with open(path, newline="") as f:
        return [{k: (v if k in text else float(v) if v != "" else np.nan)
                 for k, v in r.items()} for r in csv.DictReader(f)]


def write_rows(path, rows):
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def recount_subtasks(rows, subsample):
    """The rows with ``est_n_subtasks`` recomputed on the data each one was fitted on."""
    cases = {"-".join(shapes): shapes for shapes, _ in FULL + QUICK}
    out = []
    for r in rows:
        seq = make_chain(cases[r["shapes"]], r["topology"] == "per", int(r["seed"]),
                         r["variant"], subsample)
        out.append(dict(r, est_n_subtasks=estimate_n_subtasks(seq.data, seq.target,
                                                                seq.sequence_ids)))
    return out


def report(rows, markdown):
    """The summary per sequence, the tables per variant and per chain, the totals."""
    print_summary(rows)
    tables = ("per variant (every chain and seed):\n\n" + robustness_table(rows)
              + "\n\nper chain (every variant and seed):\n\n" + chain_table(rows)
              + "\n\nall: " + totals_line(rows))
    print("\n" + tables)
    if markdown is not None:
        markdown.write_text(tables + "\n")
        print(f"tables written: {markdown.resolve()}")
    n_warned = sum(r["n_warnings"] > 0 for r in rows)
    print(f"\nwarnings: {int(sum(r['n_warnings'] for r in rows))} from {n_warned} of {len(rows)} rows "
          "(column warn.; the CSV's n_warnings)")


def plot_figure(path, fitted):
    """Rollouts from the demo starts over the demos, one panel per (sequence, form)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lpv_estimators.plotting import plot_rollouts
    ncols = 2
    nrows = -(-len(fitted) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(10, 4.8 * nrows), squeeze=False)
    for ax in axes.flat[len(fitted):]:
        ax.set_visible(False)
    for ax, (title, model, seq) in zip(axes.flat, fitted):
        ids = seq.sequence_ids
        x0 = seq.data[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])]
        n_steps = int(np.max(np.bincount(ids))) * 6  # 3 demo durations at dt 0.01 s
        traj, sub, corr = model.simulate(x0, dt=0.01, n_steps=n_steps)
        plot_rollouts(traj, sub, model=model, corrected=corr, ax=ax, linewidth=1.5,
                      X=seq.data, sequence_ids=ids)
        if ax.get_legend() is not None:  # keep plot_rollouts' legend (subtasks 1..S), larger
            for text in ax.get_legend().get_texts():
                text.set_fontsize(9)
        ax.set_title(title, fontsize=11)
        ax.set_xlabel("x (mm)", fontsize=11)
        ax.set_ylabel("y (mm)", fontsize=11)
        ax.tick_params(labelsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"figure saved: {Path(path).resolve()}")


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=LEGEND,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--full", action="store_true",
                        help="10 sequences (5 left-to-right, 5 periodic) x seeds 0-4")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, metavar="SEED",
                        help="seeds to run (default: 0 quick, 0-4 full)")
    parser.add_argument("--subsample", type=int, default=10,
                        help="keep every k-th sample of each demonstration (default: 10)")
    parser.add_argument("--lyapunov", choices=["identity", "learned", "both"], default="both",
                        help="Lyapunov form of the subtasks (default: both, side by side)")
    parser.add_argument("--variants", nargs="+", default=["exact"], metavar="VARIANT",
                        choices=list(VARIANTS) + ["all"],
                        help=f"data variants (default: exact; 'all': {' '.join(VARIANTS)})")
    parser.add_argument("--n-jobs", type=int, default=1,
                        help="parallel (chain, seed, variant) cases (default: 1)")
    parser.add_argument("--markdown", type=Path, default=None, metavar="PATH",
                        help="write the robustness table (markdown) to this file")
    parser.add_argument("--no-baseline", action="store_true",
                        help="skip hmmlearn's GaussianHMM")
    parser.add_argument("--csv", type=Path, default=None, metavar="PATH",
                        help="write every row to this CSV file")
    parser.add_argument("--baseline-cache", type=Path, default=None, metavar="PATH",
                        help="JSON file caching GaussianHMM's results per (chain, "
                             "topology, variant, seed, subsample, data digest)")
    parser.add_argument("--summarize", type=Path, default=None, metavar="CSV",
                        help="only print the tables of the rows in this CSV (e.g. of a "
                             "run still going: rows are written as they are done)")
    parser.add_argument("--recount-subtasks", action="store_true",
                        help="with --summarize: recompute est. S (estimate_n_subtasks, "
                             "cheap) on each row's data with the installed package, e.g. "
                             "after a change to it, and rewrite the CSV")
    parser.add_argument("--figure", type=Path, default=None, metavar="PATH",
                        help="save a figure of the rollouts of the first left-to-right and "
                             "the first periodic sequence (seed 0, both forms)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.summarize is not None:
        rows = read_rows(args.summarize)
        if args.recount_subtasks:
            rows = recount_subtasks(rows, args.subsample)
            write_rows(args.summarize, rows)
        report(rows, args.markdown)
        return
    forms = ["identity", "learned"] if args.lyapunov == "both" else [args.lyapunov]
    cases = FULL if args.full else QUICK
    seeds = args.seeds if args.seeds is not None else ([0, 1, 2, 3, 4] if args.full else [0])
    if fit_gaussian_hmm is None and not args.no_baseline:
        print("hmmlearn is not installed (pip install '.[bench]'): no GaussianHMM baseline")
    print(LEGEND)
    print()
    mode = "full" if args.full else "quick (--full: 10 sequences x seeds 0-4)"
    print(f"{mode} mode: {len(cases)} sequences x seeds {seeds}; forms {forms}")
    print(f"{'shapes':<36} {'top':<4} {'variant':<11} {'lyapunov':<8} {'seed':>4} {'N':>5} "
          f"{'S':>3} {'fit (s)':>7} "
          f"{'label acc.':>10} {'attr. err (mm)':>14} {'arrive':>6} {'kicked':>6} "
          f"{'stab.':>5} {'DTW (mm)':>8} {'worst s.':>8} {'HMM acc.':>8} {'HMM fit (s)':>11} "
          f"{'warn.':>5}")
    variants = list(VARIANTS) if "all" in args.variants else args.variants
    # seed by seed: a run stopped early has whole seeds
    work = [(shapes, periodic, seed, variant) for seed in seeds
            for shapes, periodic in cases for variant in variants]
    keep = args.figure is not None
    results = Parallel(n_jobs=args.n_jobs, return_as="generator")(
        delayed(run_chain)(shapes, periodic, seed, variant, forms, args.subsample,
                           not args.no_baseline, keep and seed == seeds[0],
                           args.baseline_cache)
        for shapes, periodic, seed, variant in work)
    rows, fitted = [], []
    csv_file = open(args.csv, "w", newline="") if args.csv is not None else None
    writer = csv.DictWriter(csv_file, fieldnames=COLUMNS) if csv_file else None
    if writer:
        writer.writeheader()
        csv_file.flush()
    for (shapes, periodic, seed, variant), out in zip(work, results):  # in order, as done
        for row, model, seq in out:
            rows.append(row)
            print_row(row)
            if writer:  # row by row: a run stopped early leaves every finished fit
                writer.writerow(row)
                csv_file.flush()
            if model is not None and variant == variants[0] \
                    and (shapes, periodic) in (cases[0], QUICK[1]):
                fitted.append((f"{row['shapes']} ({row['topology']})\n{row['lyapunov']}: "
                               f"DTW {row['dtw_mm']:.1f} mm", model, seq))
    if csv_file:
        csv_file.close()
        print(f"rows written: {args.csv.resolve()}")
    report(rows, args.markdown)
    if args.figure is not None and fitted:
        plot_figure(args.figure, fitted)


if __name__ == "__main__":
    main()
