"""Project the wall time of a LASA sweep on W workers from measured per-fit task times.

Reads ``lasa_results.csv`` files of ``lasa_benchmark.py``. A fit's task time is
its ``task_time`` column (the whole task in its worker); a CSV without it (older
runs) gets ``fit_time`` plus the median ``task_time - fit_time`` of its method
(SEDS or LPV-EM) in the ``--overhead-from`` CSVs. With ``--c-values`` the fits
of every (shape, condition, protocol) are extended to those C by log-log
interpolation of the task time between the measured C (no extrapolation).

The projected wall time is the makespan of longest-first list scheduling (what
the benchmark does: long fits are submitted first) of the task times on W
workers; it is at least the longest task and at least the sum over W.

    python benchmarks/sweep_projection.py docs/results/lasa_results.csv \\
        --overhead-from /tmp/quick/lasa_results.csv --workers 2 64
    python benchmarks/sweep_projection.py docs/results/lasa_results.csv \\
        --overhead-from /tmp/quick/lasa_results.csv --c-values $(seq 1 25) \\
        --conditions SEDS-known SEDS-unknown LPV-EM-known LPV-EM-unknown --protocols all7
"""

import argparse
import csv
import heapq
import math
import statistics
from collections import defaultdict


def read_rows(paths):
    rows = []
    for path in paths:
        with open(path) as f:
            rows += [r for r in csv.DictReader(f) if not r.get("error")]
    return rows


def overheads(rows):
    """Median ``task_time - fit_time`` per method."""
    by = defaultdict(list)
    for r in rows:
        if r.get("task_time"):
            by[r["method"]].append(float(r["task_time"]) - float(r["fit_time"]))
    return {m: statistics.median(v) for m, v in by.items()}


def task_times(rows, overhead, c_values=None):
    """One task time per fit (or per fit of the extended C grid)."""
    def one(r):
        if r.get("task_time"):
            return float(r["task_time"])
        return float(r["fit_time"]) + overhead[r["method"]]

    if not c_values:
        return [one(r) for r in rows]
    curves = defaultdict(dict)
    for r in rows:
        curves[(r["shape"], r["condition"], r["protocol"])][int(r["C"])] = one(r)
    out = []
    for curve in curves.values():
        cs = sorted(curve)
        for C in c_values:
            if C in curve:
                out.append(curve[C])
            elif cs[0] < C < cs[-1]:
                lo = max(c for c in cs if c < C)
                hi = min(c for c in cs if c > C)
                w = (math.log(C) - math.log(lo)) / (math.log(hi) - math.log(lo))
                out.append(math.exp((1 - w) * math.log(curve[lo]) + w * math.log(curve[hi])))
    return out


def makespan(times, workers):
    """Longest-first list scheduling of ``times`` on ``workers`` identical workers."""
    loads = [0.0] * workers
    for t in sorted(times, reverse=True):
        heapq.heappush(loads, heapq.heappop(loads) + t)
    return max(loads)


def build_parser():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("csv", nargs="+", help="lasa_results.csv files of the sweep to project")
    parser.add_argument("--overhead-from", nargs="*", default=[], metavar="CSV",
                        help="CSVs with task_time, for the overhead of CSVs without it")
    parser.add_argument("--workers", nargs="+", type=int, default=[2, 64], metavar="W",
                        help="worker counts to project (default: 2 64)")
    parser.add_argument("--c-values", nargs="+", type=int, default=None, metavar="C",
                        help="extend every fit curve to these C (log-log interpolation)")
    parser.add_argument("--conditions", nargs="+", default=None, metavar="COND",
                        help="keep only these conditions (default: all in the CSVs)")
    parser.add_argument("--protocols", nargs="+", default=None, metavar="P",
                        help="keep only these protocols (default: all in the CSVs)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    rows = [r for r in read_rows(args.csv)
            if (args.conditions is None or r["condition"] in args.conditions)
            and (args.protocols is None or r["protocol"] in args.protocols)]
    overhead = overheads(read_rows(args.overhead_from) + rows)
    times = task_times(rows, overhead, args.c_values)
    q = statistics.quantiles(times, n=20)
    print(f"{len(times)} tasks; task time (s): median {statistics.median(times):.2f}, p95 "
          f"{q[-1]:.1f}, longest {max(times):.1f}, sum {sum(times) / 3600:.2f} h; overhead "
          "added to fit_time (s): " + ", ".join(f"{m} {v:.2f}" for m, v in overhead.items()))
    for w in args.workers:
        print(f"  {w:4d} workers: {makespan(times, w):7.0f} s (sum / W {sum(times) / w:.0f} s, "
              f"longest task {max(times):.0f} s)")
    return times


if __name__ == "__main__":
    main()
