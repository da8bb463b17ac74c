"""HMM-LPV on chained LASA task sequences: fit time, subtask accuracy, attractors, rollouts.

The paper's section 3: LASA shapes chained into task sequences with known
subtask labels and attractors (``make_lasa_sequence``), left-to-right or
periodic, 7 demonstrations, fitted by ``HMMLPVSequencer`` with one subtask per
shape. Each sequence is fitted with both Lyapunov forms of the subtasks
(``lyapunov="identity"``, the paper, and ``"learned"``) unless ``--lyapunov``
picks one.

    python benchmarks/sequence_benchmark.py            # quick (3 sequences), ~1 min
    python benchmarks/sequence_benchmark.py --full     # 7 sequences x 3 seeds
    python benchmarks/sequence_benchmark.py --lyapunov learned   # one form only
"""

import argparse
import time
import warnings

import numpy as np

from lpv_estimators import HMMLPVSequencer
from lpv_estimators.datasets import make_lasa_sequence

QUICK = [
    (["Line", "Worm", "GShape"], False),
    (["Worm", "GShape", "Line", "DoubleBendedLine"], False),
    (["GShape", "Line", "Sine"], True),
]
FULL = QUICK + [
    (["Angle", "CShape", "Sshape"], False),
    (["BendedLine", "Sine", "heee", "Leaf_2"], False),
    (["Line", "LShape", "Spoon", "JShape_2"], False),
    (["Worm", "Line", "DoubleBendedLine"], True),
]


def _accuracy(labels, truth, periodic, S):
    if not periodic:
        return float(np.mean(labels == truth))
    return max(float(np.mean((labels + k) % S == truth)) for k in range(S))


def _rollout_success(model, seq, perturb):
    ids = seq.sequence_ids
    x0 = seq.data[np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])]
    S = model.n_subtasks
    n_steps = 5000 if seq.periodic else (6000 if perturb else 3000)
    kicks = None
    if perturb:  # a 5 mm kick every second during the first 25 s
        rng = np.random.default_rng(0)
        kicks = np.zeros((len(x0), n_steps, 2))
        kicks[:, :2500:100] = rng.normal(scale=5.0, size=kicks[:, :2500:100].shape)
    traj, sub, corr = model.simulate(x0, dt=0.01, n_steps=n_steps, perturbation=kicks)
    if not seq.periodic:
        ok = (sub[:, -1] == S - 1) & (
            np.linalg.norm(traj[:, -1] - model.attractors_[-1], axis=1) < 0.5)
    else:
        ok = []
        for s in sub:
            ch = s[1:][s[1:] != s[:-1]]
            prev = np.r_[s[0], ch[:-1]]
            ok.append(len(ch) >= 2 * S and np.all(ch == (prev + 1) % S))
        ok = np.array(ok)
    return float(ok.mean()), float(corr.mean())


LEGEND = """\
columns:
  shapes        the LASA shapes chained into the sequence, in subtask order 1..S
  topology      ltr: left-to-right (ends at the last attractor); per: periodic
  lyapunov      the subtasks' Lyapunov form: identity (A + A^T >= eps I) or learned P
  seed          random_state of the sequence and of the estimator
  N             training samples
  fit (s)       wall time of fit
  iter          Baum-Welch iterations
  label acc.    share of samples whose Viterbi subtask (predict_subtasks) is the true
                one (periodic: best cyclic relabelling)
  attr. err     distance of the learned attractors from the true ones, median and (max)
                over the subtasks (mm)
  arrive        share of the rollouts from the demo starts (Euler, dt 0.01 s) that succeed:
                left-to-right: in the last subtask within 0.5 mm of its attractor after
                30 s; periodic: at least 2 full cycles in order within 50 s
  arrive kicked the same with a random kick (normal, 5 mm per coordinate) every
                second for the first 25 s (left-to-right rollouts then run 60 s)
  stab. input   share of the unkicked rollouts' steps on which the stabilizing input
                (eq. 19) was active"""


def build_parser():
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], epilog=LEGEND,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--full", action="store_true",
                        help="7 sequences (4 more than quick) and seeds 0, 1, 2")
    parser.add_argument("--n-init-periodic", type=int, default=3, metavar="N",
                        help="restarts (n_init) for periodic tasks, whose initialization is "
                             "fragile (default: 3; left-to-right: 1)")
    parser.add_argument("--subsample", type=int, default=10,
                        help="keep every k-th sample of each demonstration (default: 10)")
    parser.add_argument("--n-components", type=int, default=5, metavar="C",
                        help="components per subtask (default: 5)")
    parser.add_argument("--lyapunov", choices=["identity", "learned", "both"], default="both",
                        help="Lyapunov form of the subtasks (default: both, side by side)")
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    forms = ["identity", "learned"] if args.lyapunov == "both" else [args.lyapunov]
    warnings.simplefilter("ignore")
    cases = FULL if args.full else QUICK
    seeds = [0, 1, 2] if args.full else [0]
    print(LEGEND)
    print()
    print(f"{'shapes':<40} {'topology':<8} {'lyapunov':<8} {'seed':>4} {'N':>5} {'fit (s)':>7} "
          f"{'iter':>4} {'label acc.':>10} {'attr. err (mm)':>15} {'arrive':>6} "
          f"{'arrive kicked':>13} {'stab. input':>11}")
    for shapes, periodic in cases:
        for seed, form in [(seed, form) for seed in seeds for form in forms]:
            seq = make_lasa_sequence(shapes, periodic=periodic, subsample=args.subsample,
                                     random_state=seed)
            model = HMMLPVSequencer(
                n_subtasks=len(shapes), n_components=args.n_components,
                topology="periodic" if periodic else "left-to-right", lyapunov=form,
                n_init=args.n_init_periodic if periodic else 1, random_state=seed)
            t0 = time.perf_counter()
            model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
            fit_time = time.perf_counter() - t0
            labels = model.predict_subtasks(seq.data, seq.sequence_ids)
            acc = _accuracy(labels, seq.subtasks, periodic, len(shapes))
            err = np.linalg.norm(model.attractors_ - seq.attractors, axis=1)
            if periodic:  # compare up to the best cyclic relabelling
                err = min((np.linalg.norm(np.roll(model.attractors_, k, axis=0)
                                          - seq.attractors, axis=1) for k in
                           range(len(shapes))), key=lambda e: e.max())
            roll, corr = _rollout_success(model, seq, False)
            roll_p, _ = _rollout_success(model, seq, True)
            print(f"{','.join(shapes):<40} {'per' if periodic else 'ltr':<8} {form:<8} "
                  f"{seed:>4} {len(seq.data):>5} {fit_time:>7.2f} {model.n_iter_:>4} "
                  f"{acc:>10.3f} {np.median(err):>7.1f} ({err.max():>5.1f}) {roll:>6.2f} "
                  f"{roll_p:>13.2f} {corr:>11.2f}", flush=True)


if __name__ == "__main__":
    main()
