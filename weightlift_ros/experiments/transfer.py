"""The transfer gap between the core's arm and MuJoCo's (mjsim/plant.py): motor programs learned
on one arm, run unchanged on the other.

- core → MuJoCo: the Fig. 5 "standard" solutions (``--runs`` SRS runs on the core with the
  paper's schedule, seeds ``--seed`` + r, as ``weightlift experiment fig5`` learns them). Each
  program is run at the payload it was learned for (its maximum payload M) on both arms: does it
  still lift, and at what cost; and each arm's heaviest payload for it - the heaviest on the
  0.25 kg grid from 0 to M + ``--scan-above`` kg at which it reaches the goal.
- MuJoCo → core: ``--reverse-runs`` runs learned in-process on the MuJoCo plant with
  ``--reverse-schedule`` (the short one by default, its cap raised to 20 kg - or
  ``--max-payload`` - so a run ends at its own limit), and as many on the core with the same
  schedule and seeds; both sets scanned on both.
- attribution: the core solutions at M on the core with semi-implicit Euler (MuJoCo's
  integrator, ``arm.integrator: semi_implicit``) and on MuJoCo with its collision detection off
  (no contact events; the joint limits stay) - which part of the gap is the integrator, which
  MuJoCo's contacts.
"""

from __future__ import annotations

import argparse
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from functools import lru_cache
from typing import Any

import numpy as np

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.experiments.common import Output, coached_program, mean_sd
from weightlift_ros.mjsim.plant import MujocoPlant
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.run.batch import specs
from weightlift_ros.run.learn import learn_run, python_evaluator
from weightlift_ros.run.parallel import run_many
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise

GRID = 0.25                    # kg: the schedule's payload step
ARMS = ("core", "core_semi_implicit", "mujoco", "mujoco_no_contacts")
LABELS = {"core": "core (explicit Euler)", "core_semi_implicit": "core, semi-implicit Euler",
          "mujoco": "MuJoCo", "mujoco_no_contacts": "MuJoCo, contacts off"}


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--reverse-runs", type=t["int"]("--reverse-runs", 0, 100), default=4,
                   help="runs learned on MuJoCo in-process (default 4)")
    p.add_argument("--reverse-schedule", default="learning_short.yaml",
                   help="their schedule (default learning_short.yaml, cap raised to 20 kg)")
    p.add_argument("--scan-above", type=t["float"]("--scan-above", 0.0, 20.0), default=2.0,
                   help="scan payloads up to M + this many kg (default 2)")


def semi_implicit(world: World) -> World:
    return replace(world, arm=replace(world.arm, integrator="semi_implicit"))


@lru_cache(maxsize=4)
def _kernel(world: World) -> Kernel:
    return Kernel(world)


def evaluate(world: World, arm: str, program: MotorProgram, payload: float) -> TrialResult:
    """One trial of ``program`` with ``payload`` on ``arm`` (one of ARMS)."""
    if arm == "core":
        return _kernel(world).evaluate(program, payload)[0]
    if arm == "core_semi_implicit":
        return _kernel(semi_implicit(world)).evaluate(program, payload)[0]

    def plant(w: World, m: float, n: SensorNoise | None) -> MujocoPlant:
        return MujocoPlant(w, m, n, contacts=arm == "mujoco")

    return run_trial(world, program, payload, plant_factory=plant).result


def heaviest(world: World, arm: str, program: MotorProgram, top: float) -> float | None:
    """The heaviest payload on the grid 0..top at which ``program`` reaches the goal on ``arm``
    (searched from the top down: the first success is the answer)."""
    for m in np.arange(0.0, top + 1e-9, GRID)[::-1]:
        if evaluate(world, arm, program, float(m)).success:
            return float(m)
    return None


def _solution(job: tuple[World, str, dict[str, Any], float, float]) -> dict[str, Any]:
    """Everything measured about one solution (a worker's unit)."""
    world, learned_on, program_json, m, above = job
    program = MotorProgram.from_json(program_json)
    row: dict[str, Any] = {"learned_on": learned_on, "payload": m}
    for arm in ARMS:
        r = evaluate(world, arm, program, m)
        row[f"{arm}_outcome"], row[f"{arm}_cost"] = r.outcome, r.cost
    for arm in ("core", "mujoco"):
        row[f"{arm}_heaviest"] = heaviest(world, arm, program, m + above)
    return row


def _learn_mujoco(job: tuple[World, ShapingSchedule, int, int]) -> dict[str, Any]:
    world, schedule, seed, run = job
    program = imitation_program(world, plant_factory=MujocoPlant)
    s = learn_run(world, schedule, seed, run, program=program,
                  evaluator=python_evaluator(world, plant_factory=MujocoPlant))
    return {"run": run, "seed": seed, "max_payload": s["max_payload"],
            "best_program": s["best_program"], "trials": s["trials"]}


def _stats(rows: list[dict[str, Any]], arm: str) -> dict[str, Any]:
    """Lifts at M on ``arm`` and the cost difference to the core where both lift."""
    lifts = [r for r in rows if r[f"{arm}_outcome"] == "goal"]
    both = [r for r in lifts if r["core_outcome"] == "goal"]
    d = [r[f"{arm}_cost"] - r["core_cost"] for r in both]
    m, sd = mean_sd(d)
    return {"lifts": len(lifts), "of": len(rows), "cost_diff_mean": m, "cost_diff_sd": sd,
            "cost_absdiff_max": float(np.max(np.abs(d))) if d else float("nan"),
            "failures": sorted({r[f"{arm}_outcome"] for r in rows} - {"goal"})}


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    out = Output(args.out, "transfer")
    std = np.degrees(world.program.via_point).tolist()
    program = coached_program(world, [std])
    core_runs = run_many(specs(world, schedule, args.runs, args.seed, program, None,
                               label="standard"), args.workers, not args.no_progress,
                         "core: Fig. 5 standard")
    reverse = replace(ShapingSchedule.load(args.reverse_schedule),
                      max_payload=20.0 if args.max_payload is None else args.max_payload)
    spawn = multiprocessing.get_context("spawn")    # no fork of a process holding threads
    with ProcessPoolExecutor(args.workers, mp_context=spawn) as pool:
        mj_runs = list(pool.map(_learn_mujoco, [(world, reverse, args.seed + r, r)
                                                for r in range(args.reverse_runs)]))
    core_short = run_many(specs(world, reverse, args.reverse_runs, args.seed, None, None,
                                label="core short"), 1, False, "core: short")
    jobs = [(world, "core", r.best_program.to_json(), float(r.max_payload or 0.0), args.scan_above)
            for r in core_runs]
    jobs += [(world, "mujoco_short", r["best_program"], float(r["max_payload"] or 0.0),
              args.scan_above) for r in mj_runs]
    jobs += [(world, "core_short", r.best_program.to_json(), float(r.max_payload or 0.0),
              args.scan_above) for r in core_short]
    with ProcessPoolExecutor(args.workers, mp_context=spawn) as pool:
        rows = list(pool.map(_solution, jobs))
    for i, r in enumerate(rows):
        r["index"] = i
    cols = ["index", "learned_on", "payload", *[f"{a}_{k}" for a in ARMS for k in ("outcome", "cost")],
            "core_heaviest", "mujoco_heaviest"]
    out.csv("transfer_solutions.csv", cols, ([r[c] for c in cols] for r in rows))
    sets = {name: [r for r in rows if r["learned_on"] == name]
            for name in ("core", "mujoco_short", "core_short")}
    results: dict[str, Any] = {}
    for name, rs in sets.items():
        if not rs:
            continue
        hc = [r["core_heaviest"] or 0.0 for r in rs]
        hm = [r["mujoco_heaviest"] or 0.0 for r in rs]
        results[name] = {
            "solutions": len(rs), "learned_payload_mean": float(np.mean([r["payload"] for r in rs])),
            "at_learned_payload": {a: _stats(rs, a) for a in ARMS},
            "heaviest_core_mean": float(np.mean(hc)), "heaviest_mujoco_mean": float(np.mean(hm)),
            "heaviest_diff_mean": float(np.mean(np.subtract(hm, hc))),
            "heaviest_equal": int(sum(a == b for a, b in zip(hc, hm, strict=True))),
            "heaviest_mujoco_lighter": int(sum(b < a for a, b in zip(hc, hm, strict=True))),
            "heaviest_mujoco_heavier": int(sum(b > a for a, b in zip(hc, hm, strict=True)))}
    _figure(out, sets)
    lines = []
    for name, s in results.items():
        at = s["at_learned_payload"]
        lines.append(
            f"{name}: {s['solutions']} solutions at their M (mean {s['learned_payload_mean']:.2f} "
            f"kg): lift on " + ", ".join(f"{a} {at[a]['lifts']}" for a in ARMS)
            + f"; cost MuJoCo - core {at['mujoco']['cost_diff_mean']:+.3f} "
              f"(sd {at['mujoco']['cost_diff_sd']:.3f}) Nm*s; heaviest core "
              f"{s['heaviest_core_mean']:.2f}, MuJoCo {s['heaviest_mujoco_mean']:.2f} kg "
              f"(equal {s['heaviest_equal']}, lighter {s['heaviest_mujoco_lighter']}, heavier "
              f"{s['heaviest_mujoco_heavier']})")
    man = out.manifest(args, {"core_schedule": schedule.as_dict(), "reverse_schedule":
                              reverse.as_dict(), "grid_kg": GRID, "scan_above_kg": args.scan_above,
                              "mujoco_integrator": "Euler (semi-implicit)"}, results)
    man["lines"] = lines
    return man


def _figure(out: Output, sets: dict[str, list[dict[str, Any]]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.6))
    rng = np.random.default_rng(0)
    style = {"core": ("tab:blue", "learned on the core (Fig. 5 standard)"),
             "core_short": ("tab:green", "learned on the core, short schedule"),
             "mujoco_short": ("tab:orange", "learned on MuJoCo, short schedule")}
    top = 0.0
    for name, rs in sets.items():
        if not rs:
            continue
        hc = np.array([r["core_heaviest"] or 0.0 for r in rs])
        hm = np.array([r["mujoco_heaviest"] or 0.0 for r in rs])
        j = rng.uniform(-0.04, 0.04, (2, len(rs)))      # the grid is 0.25 kg: spread the dots
        a.scatter(hc + j[0], hm + j[1], s=22, alpha=0.7, color=style[name][0], label=style[name][1])
        top = max(top, float(hc.max()), float(hm.max()))
    a.plot([0, top + 0.5], [0, top + 0.5], color="0.5", lw=0.8, ls="--")
    a.set_xlabel("heaviest payload lifted on the core (kg)")
    a.set_ylabel("heaviest payload lifted on MuJoCo (kg)")
    a.set_title("each solution on both arms (0.25 kg grid, jittered)")
    a.legend(fontsize=8, loc="upper left")
    rs = sets["core"]
    lifts = [sum(r[f"{arm}_outcome"] == "goal" for r in rs) for arm in ARMS]
    bars = b.bar(range(len(ARMS)), lifts, color=["tab:blue", "tab:cyan", "tab:orange", "tab:red"])
    for rect, n in zip(bars, lifts, strict=True):
        b.text(rect.get_x() + rect.get_width() / 2, n + 0.5, str(n), ha="center", fontsize=9)
    b.set_xticks(range(len(ARMS)), [LABELS[x].replace(", ", ",\n") for x in ARMS], fontsize=8)
    b.set_ylim(0, len(rs) * 1.12)
    b.set_ylabel(f"solutions lifting their payload M (of {len(rs)})")
    b.set_title("the Fig. 5 standard solutions at M")
    fig.tight_layout()
    fig.savefig(out.file("transfer.png"), dpi=120)
    plt.close(fig)
