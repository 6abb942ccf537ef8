"""What the adapter's homing changes, measured (docs/interfaces.md, "A bare arm and its adapter").

    .venv/bin/python bench/bare_arm_homing.py --run bags/run_000      # a run over bare + adapter
    .venv/bin/python bench/bare_arm_homing.py --delays                # PD homing vs command delay

``--run``: for every trial bag of a learner run over the bare simulator and the adapter, the homed
start (largest |q - start|, |qd|), the recorded cost, the in-process trial of the same program
from that homed start (equal: the graph adds nothing else) and from the exact start (the full
driver's reset), and their difference: what homing changes.

``--delays``: steps the in-process Plant needs to home, with the adapter's gains and tolerances
(config/nodes.yaml), from a few postures a trial ends in, when each command is applied d steps
after the sample it answers (d = 0: lockstep; d >= 1: a realtime arm and a reader that lags).
"""

from __future__ import annotations

import argparse
import json
from collections import deque
from pathlib import Path

import numpy as np

from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import World
from weightlift_ros.nodes.defaults import Defaults
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio.bag_reader import Bag
from weightlift_ros.rosio.contract import JUDGED, BagInfo
from weightlift_ros.rosio.stream import TrialStream
from weightlift_ros.sim.plant import Plant, saturate

POSTURES = {"goal, at rest": ((-np.pi, 0.0, 0.0), (0.0, 0.0, 0.0)),
            "folded, moving": ((-2.5, 2.6, -2.6), (3.0, -4.0, 5.0)),
            "(1, 1, 1) rad, at rest": ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0))}


def homed_starts(run: Path, world: World) -> list[dict[str, float | str | int]]:
    records = {int(r["trial"]): r for r in map(json.loads, (run / "trials.jsonl").read_text()
                                                   .splitlines())}
    start = np.array(world.task.start)
    rows: list[dict[str, float | str | int]] = []
    for path in sorted((run / "bags").iterdir()):
        bag = Bag.open(path)
        info = BagInfo.from_custom_data(bag.custom_data)
        if not isinstance(info.trial, int) or info.trial not in records:
            continue        # the imitation trial
        stream = TrialStream.from_messages(bag.messages(JUDGED), info.not_before_ns or 0)
        stamps, q, qd, _ = stream.arrays()
        if stream.t0_ns is None:
            raise SystemExit(f"{path}: no trial_start")
        i = int(np.searchsorted(stamps, stream.t0_ns))
        rec = records[info.trial]
        program = MotorProgram.from_json(rec["program"])
        homed = run_trial(world, program, float(rec["payload"]), start=(q[i], qd[i])).result
        exact = run_trial(world, program, float(rec["payload"])).result
        rows.append({"trial": info.trial, "payload": float(rec["payload"]),
                     "q_offset": float(np.max(np.abs(q[i] - start))),
                     "qd_offset": float(np.max(np.abs(qd[i]))),
                     "outcome": str(rec["outcome"]), "cost": float(rec["cost"]),
                     "cost_from_homed": homed.cost, "outcome_exact": exact.outcome,
                     "cost_exact": exact.cost, "homing_changes": float(rec["cost"]) - exact.cost})
    return rows


def steps_to_home(world: World, q: tuple[float, ...], qd: tuple[float, ...], payload: float,
                  delay: int, limit: int = 30000) -> int | None:
    d = Defaults("driver_adapter")
    kp, kv = float(d["homing_kp"]), float(d["homing_kv"])
    tp, tv = float(d["homing_position_tolerance"]), float(d["homing_velocity_tolerance"])
    start = np.array(world.task.start)
    plant = Plant(world, payload, events=False)
    plant.q[:], plant.qd[:] = q, qd
    pending: deque[np.ndarray] = deque(np.zeros(3) for _ in range(delay))
    tau = np.zeros(3)
    for k in range(limit):
        if np.max(np.abs(plant.q - start)) <= tp and np.max(np.abs(plant.qd)) <= tv:
            return k
        saturate(kp * (start - plant.q) - kv * plant.qd, world.arm.torque_limit, tau)
        pending.append(tau.copy())
        plant.apply(pending.popleft())
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", type=Path, help="run folder of a learner run over bare + adapter")
    ap.add_argument("--delays", action="store_true", help="homing steps vs command delay")
    args = ap.parse_args()
    world = World.load()
    if args.run:
        for row in homed_starts(args.run, world):
            print(json.dumps(row))
    if args.delays:
        for name, (q, qd) in POSTURES.items():
            for payload in (0.0, 1.5):
                steps = [steps_to_home(world, q, qd, payload, d) for d in (0, 1, 3, 10)]
                print(f"{name:24s} {payload:4.1f} kg  steps to home at delay 0/1/3/10: "
                      + " / ".join("none" if s is None else str(s) for s in steps))


if __name__ == "__main__":
    main()
