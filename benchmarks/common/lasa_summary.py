"""Written outputs of the LASA benchmark: ``lasa_results.csv`` and ``summary.md``."""

import csv
import datetime
from pathlib import Path

import numpy as np

from .lasa_rollouts import ARRIVAL_HORIZON, CONVERGENCE_TOL, FAR_DISTANCE, ROLLOUT_HORIZON
from .lasa_stats import (
    evaluate_claims, fmt_p, fmt_time, learned_vs_identity, med_iqr, truthy, values_of,
)
from .lasa_tasks import COLUMNS, CONDITIONS, FIELDS

#: the heading of the summary's glossary of the CSV's columns
COLUMNS_HEADING = "## Columns of lasa_results.csv"


def _fits(n):
    return f"{n} fit" if n == 1 else f"{n} fits"


def write_csv(rows, path):
    """One line per fit, sorted by protocol, shape, condition and C; columns ``FIELDS``."""
    order = {c: i for i, c in enumerate(CONDITIONS)}
    rows = sorted(rows, key=lambda r: (r["protocol"] != "all7", r["shape"],
                                       order[r["condition"]], r["C"]))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})


def _table(rows, protocol, C, conditions):
    lines = ["| condition | velocity error (mm/s) | attractor error (mm) | fit time (s) | "
             "DTW (mm) | swept area (mm²) | arrival ratio | certified | "
             "all rollouts converged | far starts converged | failed |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in conditions:
        sel = [r for r in rows if r["protocol"] == protocol and r["C"] == C
               and r["condition"] == c]
        ok = [r for r in sel if not r.get("error")]
        if not sel:
            continue

        def v(key):
            return np.array([float(r[key]) for r in ok])
        cert = sum(truthy(r["certified"]) for r in ok)
        conv = sum(truthy(r["rollouts_converged"]) for r in ok)
        far = sum(truthy(r.get("far_starts_converged")) for r in ok)
        lines.append(
            f"| {c} | {med_iqr(v('velocity_error'))} | "
            f"{med_iqr(v('attractor_error')) if not CONDITIONS[c][1] else '0 (given)'} | "
            f"{med_iqr(v('fit_time'), '{:.3g}')} | {med_iqr(v('dtw_mean'), '{:.0f}')} | "
            f"{med_iqr(v('sea_mean'), '{:.0f}')} | "
            f"{med_iqr(v('arrival_ratio_max'), keep_inf=True)} | "
            f"{cert}/{len(ok)} | {conv}/{len(ok)} | {far}/{len(ok)} | {len(sel) - len(ok)} |")
    return lines


def _lvi_table(rows):
    lines = ["| protocol | learned vs identity | metric | identity median | learned median | "
             "learned lower in | pairs | Wilcoxon p |", "|---|---|---|---|---|---|---|---|"]
    for d in learned_vs_identity(rows):
        lines.append(
            f"| {d['protocol']} | {d['learned']} vs {d['identity']} | {d['label']} | "
            f"{d['fmt'].format(d['median_identity'])} | {d['fmt'].format(d['median_learned'])} | "
            f"{100 * d['learned_lower']:.0f}% | {d['n']} | {fmt_p(d['p'])} |")
    return lines


def _by_c_table(rows, key, conditions, fmt):
    cs = sorted({r["C"] for r in rows if r["protocol"] == "all7"})
    lines = ["| condition | " + " | ".join(f"C={C}" for C in cs) + " |",
             "|---|" + "---|" * len(cs)]
    for c in conditions:
        cells = []
        for C in cs:
            v = values_of(rows, key, condition=c, C=C, protocol="all7")
            cells.append(fmt.format(np.median(v)) if len(v) else "")
        if any(cells):
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return lines


def write_summary(rows, path, *, command, args, wall_time, machine, executor="",
                  n_reused=0):
    """``summary.md``: the run, the tables, the paper's claims, failures, the column legend."""
    shapes = sorted({r["shape"] for r in rows})
    cs = sorted({r["C"] for r in rows if r["protocol"] == "all7"})
    seds_cs = sorted({r["C"] for r in rows if r["protocol"] == "all7"
                      and r["condition"] == "SEDS-known"})
    split_cs = sorted({r["C"] for r in rows if r["protocol"] == "split"})
    run = [c for c in CONDITIONS if any(r["condition"] == c for r in rows)]
    n_fail = sum(bool(r.get("error")) for r in rows)
    out = [
        "# LASA benchmark: LPV-EM vs SEDS (Medina & Billard 2017, §2.4)", "",
        f"- command: `{command}`",
        f"- date: {datetime.datetime.now().isoformat(timespec='minutes')}; machine: {machine}",
        f"- wall time of this invocation: {fmt_time(wall_time)}; {n_reused} of {len(rows)} "
        f"fits reused from the cache, the others run on {executor}; sum of all fit times "
        f"{fmt_time(sum(float(r.get('fit_time') or 0) for r in rows))}",
        f"- {len(shapes)} shape{'s' if len(shapes) != 1 else ''}, subsample={args.subsample} "
        f"(samples kept: one in {args.subsample}), seed {args.seed}; "
        f"C in {cs} (protocol all7; SEDS at C in {seds_cs}), C in {split_cs} (protocol split); "
        f"{len(rows)} fits, {n_fail} failed",
        "- conditions: SEDS-known (objective mse, as in the paper), SEDS-unknown (objective "
        "likelihood: SEDS-mse is poorly posed with the attractor unknown), LPV-EM-known, "
        "LPV-EM-unknown (lyapunov='identity', the paper's A + A^T >= eps I), LPV-EM-P-known, "
        "LPV-EM-P-unknown (lyapunov='learned': A^T P + P A >= eps P with P learned); "
        + (f"SEDS-unknown-mse at C in {sorted(set(args.mse_unknown_c))} for comparison"
           if args.mse_unknown_c else "SEDS-unknown-mse not run")
        + (f"; run: {', '.join(run)}" if len(run) < len(CONDITIONS) else ""),
        f"- rollouts: RK4 from each test demo's start at its own time step for its duration "
        f"(DTW, swept area); convergence = within {CONVERGENCE_TOL} mm of the model's "
        f"attractor after {ROLLOUT_HORIZON:g} demo durations",
        f"- arrival ratio: Euler rollout from each test demo's start at its own median time "
        f"step, first time within {CONVERGENCE_TOL} mm of the model's attractor / the demo's "
        f"duration, max over demos (inf: not within {ARRIVAL_HORIZON:g} durations)",
        f"- far starts: 3 starts {FAR_DISTANCE:g} mm from the training states' bounding box "
        f"(right of it, above it, beyond its lower-left corner), LSODA for "
        f"{ROLLOUT_HORIZON:g} demo durations; converged = all within {CONVERGENCE_TOL} mm of "
        f"the model's attractor",
        "- cells: median [interquartile range] over shapes", "",
    ]
    if cs:
        table_c = 7 if 7 in cs else cs[len(cs) // 2]
        out += [f"## Protocol all7 (train and test on all 7 demos), C={table_c}", "",
                *_table(rows, "all7", table_c, CONDITIONS), ""]
    if split_cs:
        sc = 7 if 7 in split_cs else split_cs[0]
        out += [f"## Protocol split (train on demos 1-4, test on demos 5-7), C={sc}", "",
                *_table(rows, "split", sc, CONDITIONS), ""]
    if cs:
        out += ["## Median velocity error (mm/s) against C, protocol all7", "",
                *_by_c_table(rows, "velocity_error", CONDITIONS, "{:.2f}"), "",
                "## Median fit time (s) against C, protocol all7", "",
                *_by_c_table(rows, "fit_time", CONDITIONS, "{:.3g}"), "",
                "## Median attractor error (mm) against C, protocol all7", "",
                *_by_c_table(rows, "attractor_error",
                             [c for c in CONDITIONS if not CONDITIONS[c][1]], "{:.2f}"), ""]
    out += ["## Learned vs identity Lyapunov function (paired over shape and C)", "",
            "LPV-EM with lyapunov='learned' against the same condition with "
            "lyapunov='identity', matched on shape, C and protocol; median over the pairs, the "
            "share of pairs where the learned form is lower, and the paired Wilcoxon "
            "signed-rank p-value.", "",
            *_lvi_table(rows), "",
            "## The paper's four claims (identity-form LPV-EM)", ""]
    for cl in evaluate_claims(rows):
        out += [f"**{cl['claim']}** — *{cl['verdict']}*. {cl['evidence']}", ""]
    fails = [r for r in rows if r.get("error")]
    if fails:
        out += ["## Failed fits", ""] + [
            f"- {r['shape']} {r['condition']} C={r['C']} {r['protocol']}: {r['error']}"
            for r in fails] + [""]
    not_conv = [r for r in rows if not r.get("error") and not truthy(r["rollouts_converged"])]
    out += ["## Rollouts that did not converge", "",
            f"{len(not_conv)} fits have at least one rollout that does not end within "
            f"{CONVERGENCE_TOL} mm of the model's attractor."]
    by_cond = {}
    for r in not_conv:
        by_cond.setdefault(r["condition"], []).append(r)
    for c, rs in by_cond.items():
        worst = max(rs, key=lambda r: r["final_distance_max"])
        out.append(f"- {c}: {_fits(len(rs))}; worst {worst['shape']} C={worst['C']} "
                   f"{worst['protocol']}, {worst['final_distance_max']:.3g} mm")
    not_far = [r for r in rows if not r.get("error")
               and not truthy(r.get("far_starts_converged"))]
    out += ["", "## Far starts that did not converge", "",
            f"{len(not_far)} fits have at least one of the 3 far starts not within "
            f"{CONVERGENCE_TOL} mm of the model's attractor after {ROLLOUT_HORIZON:g} demo "
            "durations."]
    by_cond = {}
    for r in not_far:
        by_cond.setdefault(r["condition"], []).append(r)
    for c, rs in by_cond.items():
        worst = max(rs, key=lambda r: float(r["far_final_distance_max"]))
        out.append(f"- {c}: {_fits(len(rs))}; worst {worst['shape']} C={worst['C']} "
                   f"{worst['protocol']}, {float(worst['far_final_distance_max']):.3g} mm")
    out += ["", COLUMNS_HEADING, "",
            "| column | meaning (unit) |", "|---|---|"]
    out += [f"| {k} | {v} |" for k, v in COLUMNS.items()]
    out.append("")
    Path(path).write_text("\n".join(out))
