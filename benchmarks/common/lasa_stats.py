"""Statistics of the LASA benchmark's rows: medians, paired tests and the paper's claims.

Rows are dicts as :func:`lasa_tasks.run_task` returns them, or as read back
from the cache or the CSV (then every value is a string; :func:`truthy` and
``float`` read them). :func:`evaluate_claims` checks the paper's four claims
(§2.4) and one further statement with explicit thresholds;
:func:`learned_vs_identity` compares the learned-P LPV-EM conditions with
their identity-form counterparts, paired on shape, C and protocol.
"""

import datetime

import numpy as np

from .lasa_tasks import CONDITIONS, LEARNED_VS_IDENTITY, PAPER_CONDITIONS, PROTOCOLS


def truthy(v):
    # Rows come as Python values (fits, cache) or as CSV strings.
    return v is True or (isinstance(v, str) and v == "True")


def fmt_time(s):
    """Seconds as H:MM:SS."""
    return str(datetime.timedelta(seconds=int(round(s))))


def values_of(rows, key, **match):
    """The values of ``key`` (floats) in the rows that match, failed fits left out."""
    out = []
    for r in rows:
        if all(r.get(k) == v for k, v in match.items()) and not r.get("error"):
            v = r.get(key)
            if v is not None and v != "":
                out.append(float(v))
    return np.array(out)


def paired(rows, key, cond_a, cond_b, **match):
    """Paired values of ``key`` for two conditions, matched on shape, C and protocol."""
    index = {}
    for r in rows:
        if r.get("error") or not all(r.get(k) == v for k, v in match.items()):
            continue
        index[(r["shape"], r["C"], r["protocol"], r["condition"])] = float(r[key])
    a, b = [], []
    for (s, C, p, c), v in index.items():
        if c == cond_a and (s, C, p, cond_b) in index:
            a.append(v)
            b.append(index[(s, C, p, cond_b)])
    return np.array(a), np.array(b)


def med_iqr(v, fmt="{:.2f}", keep_inf=False):
    """Median [interquartile range]; non-finite values are dropped unless ``keep_inf``.

    With ``keep_inf`` (the arrival ratio, where inf means "never arrived"),
    +inf counts as the largest value and a quantile that reaches it prints inf.
    """
    if keep_inf:
        v = np.where(np.isposinf(v), 1e300, v) if len(v) else v
    v = v[np.isfinite(v)] if len(v) else v
    if len(v) == 0:
        return "n/a"
    q = np.percentile(v, [25, 50, 75])
    q1, q2, q3 = (fmt.format(x) if x < 1e299 else "inf" for x in q)
    return f"{q2} [{q1}, {q3}]"


def wilcoxon_p(a, b):
    """Paired Wilcoxon signed-rank p-value; nan with fewer than 6 pairs or no difference."""
    try:
        from scipy.stats import wilcoxon
        d = a - b
        if len(d) < 6 or np.all(d == 0):
            return float("nan")
        return float(wilcoxon(a, b).pvalue)
    except Exception:
        return float("nan")


def fmt_p(p):
    return "n/a (too few pairs)" if not np.isfinite(p) else f"{p:.1g}"


# The conditions (protocol all7) each claim compares; without them it is "not tested".
CLAIM_NEEDS = [("SEDS-known", "LPV-EM-known"), ("LPV-EM-unknown", "LPV-EM-known"),
               ("SEDS-unknown", "LPV-EM-unknown"), ("LPV-EM-unknown", "SEDS-unknown"),
               ("LPV-EM-unknown", "SEDS-unknown-mse")]


def evaluate_claims(rows):
    """The paper's four claims and one further statement, each with the evidence and a verdict.

    A claim whose conditions were not run (protocol all7) is "not tested".
    """
    claims = _evaluate_claims(rows)
    run = {r["condition"] for r in rows if r["protocol"] == "all7" and not r.get("error")}
    for claim, needs in zip(claims, CLAIM_NEEDS):
        missing = [c for c in needs if c not in run]
        if missing:
            claim.update(verdict="not tested",
                         evidence=f"{', '.join(missing)} not run (protocol all7).")
    return claims


def _evaluate_claims(rows):
    claims = []
    p1 = [r for r in rows if r["protocol"] == "all7" and not r.get("error")]
    cs = sorted({r["C"] for r in p1})

    # (1) attractor known: SEDS has the lowest velocity error.
    wins, details = 0, []
    for C in cs:
        med = {c: np.median(values_of(p1, "velocity_error", condition=c, C=C))
               for c in PAPER_CONDITIONS
               if len(values_of(p1, "velocity_error", condition=c, C=C))}
        if "SEDS-known" not in med:
            continue
        best = min(med, key=med.get)
        wins += best == "SEDS-known"
        details.append(f"C={C}: {best} ({med[best]:.2f})" + (
            "" if best == "SEDS-known" else
            f", SEDS-known {med.get('SEDS-known', float('nan')):.2f}"))
    a, b = paired(p1, "velocity_error", "SEDS-known", "LPV-EM-known")
    frac = float(np.mean(a < b)) if len(a) else float("nan")
    share = wins / max(len(details), 1)
    verdict = ("supported" if share >= 0.75 and frac >= 0.6 else
               "partly supported" if share >= 0.5 or frac >= 0.5 else "not supported")
    claims.append(dict(
        claim="(1) With the attractor known, SEDS has the lowest velocity error.",
        verdict=verdict,
        evidence=(f"SEDS-known has the lowest median velocity error at {wins} of {len(details)} "
                  f"C values ({'; '.join(details)}); per (shape, C) it beats LPV-EM-known in "
                  f"{100 * frac:.0f}% of {len(a)} pairs (Wilcoxon p={fmt_p(wilcoxon_p(a, b))})."),
    ))

    # (2) LPV-EM unknown almost as accurate as known.
    a, b = paired(p1, "velocity_error", "LPV-EM-unknown", "LPV-EM-known")
    ratio = a / b if len(a) else np.array([np.nan])
    med_r = float(np.median(ratio))
    q1, q3 = np.percentile(ratio, [25, 75])
    verdict = ("supported" if abs(med_r - 1) <= 0.05 and q3 <= 1.15 else
               "partly supported" if abs(med_r - 1) <= 0.15 else "not supported")
    claims.append(dict(
        claim="(2) LPV-EM with unknown attractor is almost as accurate as with it known.",
        verdict=verdict,
        evidence=(f"velocity error ratio unknown/known, paired over {len(a)} (shape, C): median "
                  f"{med_r:.3f} (IQR {q1:.3f}-{q3:.3f}, max {np.max(ratio):.2f}); "
                  f"threshold for 'almost as accurate': median within 5%."),
    ))

    # (3) LPV-EM trains significantly faster than SEDS.
    parts, ratios, pvals = [], [], []
    for att in ("known", "unknown"):
        a, b = paired(p1, "fit_time", f"SEDS-{att}", f"LPV-EM-{att}")
        if not len(a):
            continue
        r = a / b
        ratios.append(r)
        pvals.append(wilcoxon_p(a, b))
        parts.append(f"attractor {att}: SEDS/LPV-EM time ratio median {np.median(r):.1f}x "
                     f"(IQR {np.percentile(r, 25):.1f}-{np.percentile(r, 75):.1f}), LPV-EM "
                     f"faster in {100 * np.mean(r > 1):.0f}% of {len(r)} pairs, "
                     f"Wilcoxon p={fmt_p(pvals[-1])}")
    allr = np.concatenate(ratios) if ratios else np.array([np.nan])
    sig = all(np.isfinite(p) and p < 0.01 for p in pvals) if pvals else False
    verdict = ("supported" if np.median(allr) >= 2 and np.mean(allr > 1) >= 0.8 and sig else
               "partly supported" if np.median(allr) > 1 else "not supported")
    by_c = []
    for C in cs:
        s = values_of(p1, "fit_time", condition="SEDS-unknown", C=C)
        lp = values_of(p1, "fit_time", condition="LPV-EM-unknown", C=C)
        if len(s) and len(lp):
            by_c.append(f"C={C}: {np.median(s) / np.median(lp):.1f}x")
    claims.append(dict(
        claim="(3) LPV-EM trains significantly faster than SEDS.",
        verdict=verdict,
        evidence="; ".join(parts) + ". Median-time ratio (unknown attractor) by C: "
                 + ", ".join(by_c) + ".",
    ))

    # (4) attractor unknown: LPV-EM's attractor error clearly lower than SEDS's.
    a, b = paired(p1, "attractor_error", "LPV-EM-unknown", "SEDS-unknown")
    am, bm = paired(p1, "attractor_error", "LPV-EM-unknown", "SEDS-unknown-mse")
    p = wilcoxon_p(a, b)
    verdict = ("supported" if len(a) and np.median(a) <= 0.5 * np.median(b)
               and np.mean(a < b) >= 0.8 and np.isfinite(p) and p < 0.01 else
               "partly supported" if len(a) and np.median(a) < np.median(b) else
               "not supported")
    ev = (f"median attractor error LPV-EM-unknown {np.median(a):.2f} mm vs SEDS-unknown "
          f"(likelihood) {np.median(b):.2f} mm over {len(a)} (shape, C) pairs; LPV-EM lower in "
          f"{100 * np.mean(a < b):.0f}% (Wilcoxon p={fmt_p(p)})") if len(a) else "no data"
    if len(am):
        ev += (f"; vs SEDS-unknown-mse {np.median(bm):.2f} mm at the same (shape, C) "
               f"(LPV-EM {np.median(am):.2f} mm; lower in {100 * np.mean(am < bm):.0f}% "
               f"of {len(am)})")
    claims.append(dict(
        claim="(4) With the attractor unknown, LPV-EM's attractor error is clearly lower "
              "than SEDS's.",
        verdict=verdict, evidence=ev + ".",
    ))

    # A further statement of §2.4 (not one of the four): attractor unknown, LPV-EM's
    # velocity error is clearly lower than SEDS's (the paper's SEDS minimized the MSE).
    parts = []
    for other in ("SEDS-unknown", "SEDS-unknown-mse"):
        a, b = paired(p1, "velocity_error", "LPV-EM-unknown", other)
        if len(a):
            parts.append(f"vs {other}: LPV-EM-unknown median {np.median(a):.2f} vs "
                         f"{np.median(b):.2f} mm/s, lower in {100 * np.mean(a < b):.0f}% of "
                         f"{len(a)} pairs")
    am, bm = paired(p1, "velocity_error", "LPV-EM-unknown", "SEDS-unknown-mse")
    if len(am):
        verdict = ("supported" if np.mean(am < bm) >= 0.8 else
                   "partly supported" if np.mean(am < bm) >= 0.5 else "not supported")
    else:
        verdict = "not tested"
    claims.append(dict(
        claim="(extra, §2.4) With the attractor unknown, LPV-EM's velocity error is clearly "
              "lower than SEDS-mse's.",
        verdict=verdict, evidence="; ".join(parts) + "." if parts else "no data.",
    ))
    return claims


LVI_METRICS = [("dtw_mean", "DTW (mm)", "{:.0f}"), ("sea_mean", "swept area (mm²)", "{:.0f}"),
               ("velocity_error", "velocity error (mm/s)", "{:.2f}"),
               ("attractor_error", "attractor error (mm)", "{:.2f}"),
               ("fit_time", "fit time (s)", "{:.3g}"),
               ("arrival_ratio_max", "arrival ratio", "{:.2f}")]


def learned_vs_identity(rows):
    """Paired comparison of the learned-P conditions with their identity-form counterparts.

    One dict per (protocol, pair, metric): medians of both forms over the
    (shape, C) pairs, the share of pairs where the learned form is lower, and
    the paired Wilcoxon p-value.
    """
    out = []
    for protocol in PROTOCOLS:
        for learned, identity in LEARNED_VS_IDENTITY.items():
            for key, label, fmt in LVI_METRICS:
                if key == "attractor_error" and CONDITIONS[learned][1]:
                    continue  # 0 by construction
                a, b = paired(rows, key, learned, identity, protocol=protocol)
                fin = np.isfinite(a) & np.isfinite(b)  # pairs with a diverged/never-arrived value
                # are left out (and counted out of "pairs")
                a, b = a[fin], b[fin]
                if not len(a):
                    continue
                out.append(dict(protocol=protocol, learned=learned, identity=identity,
                                key=key, label=label, fmt=fmt, n=len(a),
                                median_identity=float(np.median(b)),
                                median_learned=float(np.median(a)),
                                learned_lower=float(np.mean(a < b)),
                                p=wilcoxon_p(a, b)))
    return out
