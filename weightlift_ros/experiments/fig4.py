"""Figure 4: a strobe picture of a reversal solution - the arm every 0.1 s in the arena, noise free
at the solution's payload - with the configurations at t = 0.40 s and 0.80 s (the reversal via
points V1, V2 of Figure 5) drawn bold."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from weightlift_ros.app.args import fail
from weightlift_ros.experiments import plots
from weightlift_ros.experiments.common import (
    VIA_TIMES,
    Output,
    classify,
    configuration_at,
    load_solution,
    trajectory,
)
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.search.schedule import ShapingSchedule


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--reversal", default="results/reversal/reversal_solution.json",
                   help="reversal solution file (from `weightlift experiment reversal`)")
    p.add_argument("--period", type=t["float"]("--period", 0.001, 5.0), default=0.2,
                   help="strobe period, s (default 0.2: V1 = 0.40 s and V2 = 0.80 s are frames "
                   "three and five, as in the paper)")


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    sol = load_solution(args.reversal)
    if sol is None:
        fail(f"--reversal: no reversal solution file at {args.reversal}; run `weightlift "
             f"experiment reversal` first or name a file")
    out = Output(args.out, "fig4")
    program = MotorProgram.from_json(sol["program"])
    payload = float(sol["payload"])
    r, rec = trajectory(world, program, payload)
    shape = classify(rec[:, 1:4], r.outcome)
    step = max(1, round(args.period / world.arm.step))
    frames = [(float(rec[i, 0]), rec[i, 1:4]) for i in range(0, len(rec), step)]
    if (len(rec) - 1) % step:
        frames.append((float(rec[-1, 0]), rec[-1, 1:4]))
    vias = {f"V{i + 1}": configuration_at(rec, t) for i, t in enumerate(VIA_TIMES)}
    named = {i: f"V{j + 1}" for j, v in enumerate(VIA_TIMES) for i, (t, _) in enumerate(frames)
             if abs(t - v) < 0.5 * world.arm.step}
    title = (f"reversal solution at {payload:g} kg: {r.outcome} after {r.duration:.2f} s, "
             f"{r.cost:.1f} Nm*s (every {args.period:g} s)")
    plots.filmstrip(world, frames, out.file("fig4.png"), title, named)
    plots.strobe(world, frames, out.file("fig4_overlay.png"), title, vias, time_labels=False)
    plots.joint_angles(rec[:, 0], np.degrees(rec[:, 1:4]), out.file("fig4_angles.png"),
                       f"joint angles of the reversal solution ({shape.kind}: q2, q3 > 0 in "
                       f"{100 * shape.both_positive:.0f}% of samples)", VIA_TIMES)
    out.csv("fig4_frames.csv", ["t_s", "q1_deg", "q2_deg", "q3_deg"],
            ([t, *np.degrees(q).tolist()] for t, q in frames))
    m = out.manifest(args, {"reversal_file": args.reversal, "period_s": args.period},
                     {"payload": payload, "trial": r.as_dict(), "shape": shape.__dict__,
                      "via_points_deg": {k: np.degrees(v).tolist() for k, v in vias.items()},
                      "named_frames": {label: i + 1 for i, label in named.items()}})
    m["lines"] = [f"reversal solution at {payload:g} kg: {r.outcome}, {r.cost:.2f} Nm*s; "
                  f"{len(frames)} frames; " + ", ".join(
                      f"{k} = ({', '.join(f'{x:.1f}' for x in np.degrees(v))}) deg"
                      for k, v in vias.items())]
    return m
