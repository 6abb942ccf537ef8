"""What the adapter's homing changes, measured (docs/interfaces.md, "A bare arm and its adapter").

    .venv/bin/python bench/bare_arm_homing.py --run bags/run_000      # a run over bare + adapter
    .venv/bin/python bench/bare_arm_homing.py --run RUN --driver mujoco   # ... over MuJoCo's arm
    .venv/bin/python bench/bare_arm_homing.py --delays                # homing vs command delay
    .venv/bin/python bench/bare_arm_homing.py --tolerances RUN        # what tighter homing buys
    .venv/bin/python bench/bare_arm_homing.py --retrace RUN           # the retrace, both arms

``--run``: for every trial bag of a learner run over the bare simulator and the adapter, the homed
start (largest |q - start|, |qd|), the recorded cost, the in-process trial of the same program
from that homed start (equal: the graph adds nothing else) and from the exact start (the full
driver's reset), and their difference: what homing changes.

``--delays``: steps the in-process Plant needs to home, with the adapter's gains and tolerances
(config/nodes.yaml), from a few postures a trial ends in, when each command is applied d steps
after the sample it answers (d = 0: lockstep; d >= 1: a realtime arm and a reader that lags).

``--tolerances RUN``: for every ``--every``-th trial of an in-process run (``weightlift learn
--out RUN``: programs and payloads in trials.jsonl), the previous trial run from the exact start,
then the in-process homing move from where it ended (the Plant as the bare arm, lockstep) at
position tolerances of 1 mrad, 0.1 mrad and 10 urad (speed tolerance 10x, per s), then the trial
from the homed state against the same trial from the exact start: steps to home, outcomes
changed, cost difference.

``--retrace RUN``: the homing move with the trial's path (the adapter's way) from the trial ends
of ``--tolerances`` (the core's trial) and from 50 trial ends of the run's programs (every
``--every``-th, run on the MuJoCo arm in-process) that ended in a contact, each homed on both
arms - the core's Plant (obstacles are events only) and MuJoCo's (solid) - as bare arms in
lockstep: homed or why not, the smallest clearance on the way (negative: the deepest
penetration), arm time and wall time. One JSON line per end and arm, then a summary.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from weightlift_ros.engine.trial import PlantFactory, Trajectory, run_trial
from weightlift_ros.mjsim.plant import AdaptedMujocoPlant, MujocoPlant
from weightlift_ros.model.world import World
from weightlift_ros.nodes.defaults import Defaults
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio.bag_reader import Bag
from weightlift_ros.rosio.contract import JUDGED, BagInfo
from weightlift_ros.rosio.stream import TrialStream
from weightlift_ros.sim.homing import HomingMove, HomingSpec
from weightlift_ros.sim.plant import Plant
from weightlift_ros.sim.retrace import JointPath

POSTURES = {"goal, at rest": ((-np.pi, 0.0, 0.0), (0.0, 0.0, 0.0)),
            "folded, moving": ((-2.5, 2.6, -2.6), (3.0, -4.0, 5.0)),
            "(1, 1, 1) rad, at rest": ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0))}


def homed_starts(run: Path, world: World,
                 plant: PlantFactory = Plant) -> list[dict[str, float | str | int | bool]]:
    records = {int(r["trial"]): r for r in map(json.loads, (run / "trials.jsonl").read_text()
                                                   .splitlines())}
    start = np.array(world.task.start)
    rows: list[dict[str, float | str | int | bool]] = []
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
        homed = run_trial(world, program, float(rec["payload"]), start=(q[i], qd[i]),
                          plant_factory=plant).result
        exact = run_trial(world, program, float(rec["payload"]), plant_factory=plant).result
        rows.append({"trial": info.trial, "payload": float(rec["payload"]),
                     "q_offset": float(np.max(np.abs(q[i] - start))),
                     "qd_offset": float(np.max(np.abs(qd[i]))),
                     "outcome": str(rec["outcome"]), "cost": float(rec["cost"]),
                     "cost_from_homed": homed.cost,
                     "equal": (str(rec["outcome"]), int(rec["steps"]), float(rec["cost"]))
                     == (homed.outcome, homed.steps, homed.cost),
                     "outcome_exact": exact.outcome,
                     "cost_exact": exact.cost, "homing_changes": float(rec["cost"]) - exact.cost})
    return rows


def homing_spec() -> HomingSpec:
    """The adapter's homing move as config/nodes.yaml sets it."""
    d = Defaults("driver_adapter")
    return HomingSpec.from_parameters(lambda name: float(d[name]))


def steps_to_home(world: World, q: tuple[float, ...], qd: tuple[float, ...], payload: float,
                  delay: int) -> int | None:
    """Steps of the adapter's homing move (the in-process Plant as the bare arm) until it ends on
    a sample, each command applied ``delay`` steps after the sample it answers; None: it failed."""
    plant = Plant(world, payload, events=False)
    plant.set_state(np.asarray(q, dtype=float), np.asarray(qd, dtype=float))
    move = HomingMove(world.arm, world.task.start, payload, homing_spec())
    pending: deque[np.ndarray] = deque(np.zeros(3) for _ in range(delay))
    while True:
        tau = move.answer(plant.k * plant.step_ns, plant.q, plant.qd)
        if tau is None:
            return plant.k if move.homed_at is not None else None
        pending.append(tau.copy())
        plant.apply(pending.popleft())


def home_from(world: World, q: np.ndarray, qd: np.ndarray, payload: float,
              spec: HomingSpec) -> tuple[int, np.ndarray, np.ndarray]:
    """The homing move in lockstep from (q, qd): its steps and the homed state."""
    plant = Plant(world, payload, events=False)
    plant.set_state(np.asarray(q, dtype=float), np.asarray(qd, dtype=float))
    move = HomingMove(world.arm, world.task.start, payload, spec)
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        plant.apply(tau)
    return plant.k if move.homed_at is not None else -1, plant.q.copy(), plant.qd.copy()


def tolerances(run: Path, world: World, every: int) -> None:
    records = [json.loads(line) for line in (run / "trials.jsonl").read_text().splitlines()]
    picked = [i for i in range(1, len(records), every)]
    base = homing_spec()
    print(f"{len(picked)} trials of {run} (every {every}th), payloads "
          f"{min(float(records[i]['payload']) for i in picked):g}-"
          f"{max(float(records[i]['payload']) for i in picked):g} kg")
    for tol in (1e-3, 1e-4, 1e-5):
        spec = replace(base, position_tolerance=tol, velocity_tolerance=10 * tol)
        steps, changed, diffs, failed = [], 0, [], []
        for i in picked:
            prev, rec = records[i - 1], records[i]
            end = run_trial(world, MotorProgram.from_json(prev["program"]),
                            float(prev["payload"]), record=True).trajectory
            assert end is not None
            payload = float(rec["payload"])
            k, q, qd = home_from(world, end.q[-1], end.qd[-1], payload, spec)
            if k < 0:
                failed.append(f"trial {i} ({payload:g} kg, from q {np.round(end.q[-1], 2)})")
                continue
            program = MotorProgram.from_json(rec["program"])
            homed = run_trial(world, program, payload, start=(q, qd)).result
            exact = run_trial(world, program, payload).result
            steps.append(k)
            changed += homed.outcome != exact.outcome
            if homed.outcome == exact.outcome == "goal":
                diffs.append(abs(homed.cost - exact.cost))
        print(f"tolerance {tol:g} rad, {10 * tol:g} rad/s: steps to home median "
              f"{int(np.median(steps))}, max {max(steps)}; outcome changed {changed}/{len(picked)}; "
              f"|cost difference| where both lift ({len(diffs)}): median {np.median(diffs):.3g}, "
              f"max {max(diffs):.3g} Nm*s; homing failed {len(failed)}"
              + (f": {', '.join(failed)}" if failed else ""), flush=True)


def retrace_one(world: World, end: Trajectory, payload: float, plant_type: type[Plant],
                spec: HomingSpec) -> dict[str, float | str | int | bool | None]:
    """Home the bare ``plant_type`` arm from the end of the trial ``end`` along that trial's
    path, as the adapter does (it kept the path from the samples)."""
    path = JointPath(world.arm.packed(), world.arena.packed(), spec.clearance)
    path.restart(end.q[0], end.qd[0])
    for q, qd in zip(end.q[1:], end.qd[1:], strict=True):
        path.add(q, qd)
    plant = plant_type(world, payload, events=False)
    plant.set_state(end.q[-1], end.qd[-1])
    move = HomingMove(world.arm, world.task.start, payload, spec, world.arena, path)
    wall = time.perf_counter()
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        plant.apply(tau)
    wall = time.perf_counter() - wall
    retrace = move.phases.get("retrace") or (move.phases.get("settle") if move.plan else None)
    return {"arm": plant.physics, "homed": move.homed_at is not None,
            "min_clearance_mm": round(move.min_clearance * 1e3, 1),
            "min_clearance_retrace_mm": round(move.min_clearance_retrace * 1e3, 1)
            if retrace is not None else None,
            "min_clearance_clear_mm": round(move.min_clearance_clear * 1e3, 1)
            if math.isfinite(move.min_clearance_clear) else None,
            "arm_s": round(plant.k * plant.step_ns * 1e-9, 3), "wall_s": round(wall, 3),
            "way": "replay" if move.replay else move.plan.kind if move.plan else "",
            "why": move.why}


def retrace(run: Path, world: World, every: int, arms: list[str]) -> None:
    spec = homing_spec()
    records = [json.loads(line) for line in (run / "trials.jsonl").read_text().splitlines()]
    ends: list[tuple[str, int, float, Trajectory]] = []
    for i in range(1, len(records), 50):
        prev = records[i - 1]
        t = run_trial(world, MotorProgram.from_json(prev["program"]), float(prev["payload"]),
                      record=True)
        assert t.trajectory is not None
        ends.append((f"core:{t.result.outcome}", i, float(records[i]["payload"]), t.trajectory))
    found = 0
    # every k-th program first, then the others, until 50 have ended in a contact
    order = [*range(0, len(records), every), *(i for i in range(len(records)) if i % every)]
    for i in order:
        if found == 50:
            break
        rec = records[i]
        t = run_trial(world, MotorProgram.from_json(rec["program"]), float(rec["payload"]),
                      record=True, plant_factory=MujocoPlant)
        if t.result.outcome.startswith("contact") and t.trajectory is not None:
            found += 1
            ends.append((f"mujoco:{t.result.outcome}", i, float(rec["payload"]), t.trajectory))
    rows = []
    for kind, i, payload, end in ends:
        for plant_type in (Plant, MujocoPlant):
            if plant_type.physics not in arms:
                continue
            row = {"end": kind, "trial": i, "payload": payload,
                   **retrace_one(world, end, payload, plant_type, spec)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    for kind in ("core", "mujoco"):
        for arm in ("core", "mujoco"):
            sel = [r for r in rows if str(r["end"]).startswith(kind) and r["arm"] == arm]
            homed = [r for r in sel if r["homed"]]
            clr = [float(r["min_clearance_clear_mm"]) for r in sel
                   if r["min_clearance_clear_mm"] is not None]
            whys = sorted({str(r["why"]).split(":")[1].strip()[:60] for r in sel if r["why"]})
            print(f"{kind} trial ends ({len(sel)}) on the {arm} arm: homed {len(homed)}; smallest "
                  f"clearance once clear of the end's contact "
                  f"{min(clr) if clr else float('nan'):g} mm; arm time "
                  f"median {np.median([r['arm_s'] for r in homed]) if homed else 0:.2f} s, wall "
                  f"median {np.median([r['wall_s'] for r in homed]) if homed else 0:.2f} s; "
                  f"failed: {whys}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", type=Path, help="run folder of a learner run over bare + adapter")
    ap.add_argument("--driver", choices=["core", "mujoco"], default="core",
                    help="--run: the physics the run's bare arm had (mujoco: judged as the "
                         "adapter judges it, mjsim AdaptedMujocoPlant)")
    ap.add_argument("--delays", action="store_true", help="homing steps vs command delay")
    ap.add_argument("--tolerances", type=Path, metavar="RUN",
                    help="run folder of `weightlift learn`: what a tighter homing tolerance buys")
    ap.add_argument("--retrace", type=Path, metavar="RUN",
                    help="run folder of `weightlift learn`: the retrace on both arms")
    ap.add_argument("--arm", choices=["core", "mujoco"], action="append",
                    help="--retrace: home on this arm only (default both)")
    ap.add_argument("--every", type=int, default=50,
                    help="--tolerances: every k-th trial; --retrace: every k-th MuJoCo program")
    args = ap.parse_args()
    world = World.load()
    if args.run:
        rows = homed_starts(args.run, world,
                            AdaptedMujocoPlant if args.driver == "mujoco" else Plant)
        for row in rows:
            print(json.dumps(row))
        print(f"{sum(bool(r['equal']) for r in rows)} of {len(rows)} records equal the "
              f"in-process {args.driver} trial from the homed start the bag recorded")
    if args.tolerances:
        tolerances(args.tolerances, world, args.every)
    if args.retrace:
        retrace(args.retrace, world, args.every, args.arm or ["core", "mujoco"])
    if args.delays:
        for name, (q, qd) in POSTURES.items():
            for payload in (0.0, 1.5, 4.5):
                steps = [steps_to_home(world, q, qd, payload, d) for d in (0, 1, 3, 10, 30)]
                print(f"{name:24s} {payload:4.1f} kg  steps to home at delay 0/1/3/10/30: "
                      + " / ".join("none" if s is None else str(s) for s in steps))


if __name__ == "__main__":
    main()
