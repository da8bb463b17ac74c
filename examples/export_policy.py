"""Export learned policies to JSON and run them without scikit-learn.

Fits a stable LPV system to a LASA shape and an HMM-LPV task sequence, writes
both to JSON files (``lpv_estimators.export``), reads them back, and runs the
exported policies with the numpy-only reference evaluator
(``lpv_estimators/policy/evaluator.py``, the executable definition of the schema a
C++ / ROS controller implements): a 100 Hz control loop that integrates the
commanded velocity, next to the estimator's own ``simulate``.

    python examples/export_policy.py                    # writes ./policies/*.json
    python examples/export_policy.py --output /tmp/policies
"""

import argparse
import json
from pathlib import Path

import numpy as np

from lpv_estimators import HMMLPVSequencer, StableLPVRegressor
from lpv_estimators.datasets import load_lasa, make_lasa_sequence
from lpv_estimators.export import (
    SequenceController, load_json, policy_velocity, save_json,
)


def export_single(out):
    lasa = load_lasa("Sshape", subsample=5)
    model = StableLPVRegressor(n_components=6, random_state=0).fit(lasa.data, lasa.target)
    path = save_json(model, out / "sshape_policy.json", indent=1)
    d = load_json(path, as_dict=True)
    print(f"{path.resolve()}: schema v{d['schema_version']}, {d['estimator']}, "
          f"{len(d['policy']['A'])} components, {path.stat().st_size / 1024:.1f} kB")
    rebuilt = load_json(path)
    same = np.array_equal(rebuilt.predict(lasa.data), model.predict(lasa.data))
    print(f"  rebuilt estimator predicts identically: {same}")
    # numpy-only control loop at 100 Hz from the first demonstration's start
    dt, x = 0.01, lasa.data[0].copy()
    for _ in range(1000):
        x = x + dt * policy_velocity(d, x)
    reference = model.simulate(lasa.data[0], dt=dt, n_steps=1000)[0, -1]
    print(f"  numpy-only loop after 10 s: {np.round(x, 4)} mm (simulate: "
          f"{np.round(reference, 4)} mm; attractor {np.round(model.attractor_, 4)} mm)")


def export_sequence(out):
    seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], subsample=20, random_state=0)
    model = HMMLPVSequencer(n_subtasks=3, n_components=3, random_state=0)
    model.fit(seq.data, seq.target, sequence_ids=seq.sequence_ids)
    path = save_json(model, out / "sequence_policy.json")
    d = json.loads(path.read_text())
    print(f"{path.resolve()}: {d['estimator']}, {d['policy']['topology']}, "
          f"{len(d['policy']['subtasks'])} subtasks, {path.stat().st_size / 1024:.1f} kB")
    rebuilt = load_json(path)
    ids = seq.sequence_ids
    same = np.array_equal(rebuilt.predict_subtasks(seq.data, ids),
                          model.predict_subtasks(seq.data, ids))
    print(f"  rebuilt estimator segments identically: {same}")
    # the controller a robot would run: one state in, one velocity out, per period
    dt, n_steps = 0.01, 3000
    x0 = seq.data[0]
    controller = SequenceController(d)
    controller.reset(x0)
    x, path_xy, subtasks = x0.copy(), [x0], []
    for _ in range(n_steps):
        subtasks.append(controller.subtask)
        x = x + dt * controller.velocity(x, dt)
        path_xy.append(x)
    traj, sim_subtasks, _ = model.simulate(x0, dt=dt, n_steps=n_steps)
    gap = np.abs(np.array(path_xy) - traj[0]).max()
    print(f"  numpy-only controller vs simulate: max difference {gap:.1e} mm, same "
          f"subtasks: {np.array_equal(subtasks, sim_subtasks[0, :-1])}, ends in subtask "
          f"{controller.subtask + 1} of {model.n_subtasks} at {np.round(x, 3)} mm")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=Path("policies"),
                        help="directory for the JSON files (default: ./policies)")
    args = parser.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    export_single(args.output)
    export_sequence(args.output)


if __name__ == "__main__":
    main()
