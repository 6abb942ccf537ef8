"""Figure 2: configuration-space trajectories with the start S, via point V and goal G marked -
(a) the single goal PD without obstacles at 0 kg, (b) the imitation trial at 0 kg, (c) a learned
standard solution at 4.5 kg, (d) a reversal solution, if a reversal run found one.

(c) is the best program of the first run (seeds SEED, SEED + 1, ...) whose schedule, capped at
the panel's payload, reaches the cap: exactly the program a full run has learned when it finishes
that payload."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

import numpy as np

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.experiments import plots
from weightlift_ros.experiments.common import Output, classify, load_solution, trajectory
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.run.batch import specs
from weightlift_ros.run.parallel import run_many
from weightlift_ros.search.schedule import ShapingSchedule


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--learned-payload", type=t["float"]("--learned-payload", 0.25, 20.0),
                   default=4.5, help="payload of panel (c), kg (default 4.5, the paper's)")
    p.add_argument("--reversal", default="results/reversal/reversal_solution.json",
                   help="reversal solution file for panel (d) (from `experiment reversal`)")


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    out = Output(args.out, "fig2")
    deg = np.degrees
    s_mark = deg(np.array(world.task.start))
    g_mark = deg(np.array(world.task.goal))
    v_mark = deg(np.array(world.program.via_point))
    panels: list[tuple[str, np.ndarray]] = []
    extra: list[dict[str, Any]] = []
    rows: list[tuple[str, float, str, float, float]] = []

    free = World.load(args.arm, args.arena, obstacles=False)
    single = MotorProgram.single_pd(free)
    tr = run_trial(free, single, 0.0, record=True)
    assert tr.trajectory is not None
    panels.append((f"(a) single PD, no obstacles, 0 kg: {tr.result.outcome}, "
                   f"{tr.result.cost:.1f} Nm*s", deg(tr.trajectory.q)))
    extra.append({})
    rows.append(("a_single_pd_no_obstacles", 0.0, tr.result.outcome, tr.result.cost,
                 tr.result.duration))
    _table(out, "a", tr.trajectory.t, tr.trajectory.q)

    program = imitation_program(world)
    r, rec = trajectory(world, program, 0.0)
    panels.append((f"(b) imitation trial, 0 kg: {r.outcome}, {r.cost:.1f} Nm*s", deg(rec[:, 1:4])))
    extra.append({})
    rows.append(("b_imitation", 0.0, r.outcome, r.cost, r.duration))
    _table(out, "b", rec[:, 0], rec[:, 1:4])

    pay = args.learned_payload
    capped = replace(schedule, max_payload=pay)
    learned = None
    seed_used = None
    for start in range(args.seed, args.seed + 40, max(1, args.workers)):
        batch = run_many(specs(world, capped, max(1, args.workers), start, program, None),
                         args.workers, progress=not args.no_progress, desc="fig2 (c)")
        for res in batch:
            if res.max_payload is not None and abs(res.max_payload - pay) < 1e-9:
                learned, seed_used = res.best_program, res.seed
                break
        if learned is not None:
            break
    if learned is not None:
        r, rec = trajectory(world, learned, pay)
        shape = classify(rec[:, 1:4], r.outcome)
        panels.append((f"(c) learned ({shape.kind}), {pay:g} kg, seed {seed_used}: {r.outcome}, "
                       f"{r.cost:.1f} Nm*s", deg(rec[:, 1:4])))
        extra.append({})
        rows.append((f"c_learned_seed_{seed_used}", pay, r.outcome, r.cost, r.duration))
        _table(out, "c", rec[:, 0], rec[:, 1:4])
        out.json("fig2_c_program.json", learned.to_json())
        idx = np.linspace(0, len(rec) - 1, plots.FILMSTRIP_FRAMES).round().astype(int)
        plots.filmstrip(world, [(float(rec[i, 0]), rec[i, 1:4]) for i in idx],
                        out.file("fig2_c_filmstrip.png"),
                        f"the learned standard lift at {pay:g} kg (seed {seed_used}): {r.outcome} "
                        f"after {r.duration:.2f} s, {r.cost:.1f} Nm*s")

    sol = load_solution(args.reversal)
    if sol is not None:
        prog = MotorProgram.from_json(sol["program"])
        r, rec = trajectory(world, prog, float(sol["payload"]))
        panels.append((f"(d) reversal, {sol['payload']:g} kg: {r.outcome}, {r.cost:.1f} Nm*s",
                       deg(rec[:, 1:4])))
        extra.append({f"V{i + 1}": v for i, v in enumerate(sol["via_points_deg"])})
        rows.append(("d_reversal", float(sol["payload"]), r.outcome, r.cost, r.duration))
        _table(out, "d", rec[:, 0], rec[:, 1:4])

    plots.config_space(panels, {"S": s_mark, "V": v_mark, "G": g_mark}, out.file("fig2.png"),
                       extra)
    out.csv("fig2_summary.csv", ["panel", "payload_kg", "outcome", "cost_Nms", "duration_s"], rows)
    lines = [f"{p}: {o} at {m:g} kg, cost {c:.2f} Nm*s, {d:.3f} s" for p, m, o, c, d in rows]
    if learned is None:
        lines.append(f"(c): no run among 40 seeds reached {pay:g} kg")
    if sol is None:
        lines.append(f"(d): no reversal solution file at {args.reversal}; panel omitted")
    m = out.manifest(args, {"learned_payload": pay, "reversal_file": args.reversal,
                            "schedule": schedule.as_dict()},
                     {"panels": [dict(zip(("panel", "payload", "outcome", "cost", "duration"), r,
                                          strict=True)) for r in rows]})
    m["lines"] = lines
    return m


def _table(out: Output, panel: str, t: np.ndarray, q: np.ndarray) -> None:
    qd = np.degrees(q)
    out.csv(f"fig2_{panel}_trajectory.csv", ["t_s", "q1_deg", "q2_deg", "q3_deg"],
            ([float(t[i]), float(qd[i, 0]), float(qd[i, 1]), float(qd[i, 2])]
             for i in range(0, len(t), 10)))
