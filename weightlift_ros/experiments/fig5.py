"""Figure 5: the maximum payload after learning, 50 runs per coaching condition -

- standard: the via point (-150, -120, -90) deg, then the goal (the paper's program);
- extra via point: one more via point before the standard one, to encourage the initial
  counterclockwise swing (N = 2 via points, 3 learned controllers);
- reversal via points: two via points taken from a discovered reversal solution's configuration
  at t = 0.40 s and 0.80 s, then the goal (in place of the standard via point).

Each condition's initial program is the imitation trial through its via points (W = I,
switching at convergence). A run's maximum payload is the heaviest payload it lifted under the
schedule (cap --max-payload, default the schedule's 20 kg). Bars: mean +- sd with every run as a
dot; p-values between conditions by Welch's two-sided t-test (Mann-Whitney U in the table).
"""

from __future__ import annotations

import argparse
import itertools
from typing import Any

import numpy as np

from weightlift_ros.app.args import choices_from, fail
from weightlift_ros.experiments import plots
from weightlift_ros.experiments.common import (
    Output,
    classify,
    coached_program,
    extra_via_point_deg,
    initial_ccw_shoulder_s,
    load_solution,
    mann_whitney,
    mean_sd,
    reversal_via_points_deg,
    trajectory,
    welch,
)
from weightlift_ros.model.world import World
from weightlift_ros.policy.coupling import coupling
from weightlift_ros.run.batch import RunResult, run_noise, specs, summarize
from weightlift_ros.run.parallel import run_many
from weightlift_ros.search.schedule import ShapingSchedule

CONDITIONS = ("standard", "extra", "reversal")
LABELS = {"standard": "standard", "extra": "extra via point", "reversal": "reversal via points"}


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--conditions", default=",".join(CONDITIONS),
                   help=f"comma-separated subset of {', '.join(CONDITIONS)}")
    p.add_argument("--extra-via", type=t["floats"]("--extra-via", 3, -360.0, 360.0), default=None,
                   help="the extra via point, deg (default: coaching.py's)")
    p.add_argument("--reversal-via", type=t["floats"]("--reversal-via", 6, -360.0, 360.0),
                   default=None, help="the two reversal via points, 6 numbers in deg (default: "
                   "from --reversal, else coaching.py's)")
    p.add_argument("--reversal", default=None,
                   help="reversal solution file to take the reversal via points from")


def via_points(args: argparse.Namespace, world: World) -> dict[str, list[list[float]]]:
    std = np.degrees(world.program.via_point).tolist()
    extra = args.extra_via if args.extra_via is not None else extra_via_point_deg()
    if args.reversal_via is not None:
        rev = [args.reversal_via[:3], args.reversal_via[3:]]
    else:
        sol = load_solution(args.reversal)
        if args.reversal is not None and sol is None:
            fail(f"--reversal: no reversal solution file at {args.reversal}")
        rev = reversal_via_points_deg(sol)
    return {"standard": [std], "extra": [list(extra), std], "reversal": rev}


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    conds = choices_from("--conditions", args.conditions, CONDITIONS)
    out = Output(args.out, "fig5")
    vias = via_points(args, world)
    noise = None
    if args.noise is not None:
        from weightlift_ros.sim.noise import SensorNoise

        noise = SensorNoise(args.noise[0], args.noise[1], args.noise_seed)
    results: dict[str, list[RunResult]] = {}
    stats: dict[str, dict[str, Any]] = {}
    ccw: dict[tuple[str, int], tuple[str, float, float]] = {}
    for c in conds:
        try:
            program = coached_program(world, vias[c])
        except RuntimeError as e:
            fail(f"{c} via points {vias[c]}: {e}")
        sp = specs(world, schedule, args.runs, args.seed, program, noise, label=c)
        res, st = _timed(sp, args)
        results[c] = res
        pays = [r.max_payload or 0.0 for r in res]
        kinds: dict[str, int] = {}
        for r in res:
            tr, rec = trajectory(world, r.best_program, r.max_payload or 0.0)
            k = classify(rec[:, 1:4], tr.outcome).kind
            kinds[k] = kinds.get(k, 0) + 1
            ccw[(c, r.run)] = (k, initial_ccw_shoulder_s(rec), coupling(r.best_program.gains))
        ccw_s = [ccw[(c, r.run)][1] for r in res]
        cpl = [ccw[(c, r.run)][2] for r in res]
        m, sd = mean_sd(pays)
        stats[c] = {"via_points_deg": vias[c], "switch_times": program.switch_times.tolist(),
                    "max_payload_mean": m, "max_payload_sd": sd,
                    "max_payload_median": float(np.median(pays)), "min": min(pays), "max": max(pays),
                    "trials_mean": float(np.mean([r.trials for r in res])), "shapes": kinds,
                    "initial_ccw_shoulder_ms_median": 1e3 * float(np.median(ccw_s)),
                    "runs_with_initial_ccw_shoulder_50ms": int(sum(x >= 0.05 for x in ccw_s)),
                    "coupling_final_mean": float(np.mean(cpl)),
                    **st}
    out.csv("fig5_runs.csv", ["condition", "run", "seed", "max_payload_kg", "trials", "end_reason",
                              "solution_kind", "initial_ccw_shoulder_torque_s", "coupling_final"],
            ([c, r.run, r.seed, r.max_payload, r.trials, r.summary["end_reason"], *ccw[(c, r.run)]]
             for c in conds for r in results[c]))
    pv = []
    pairs = []
    for i, j in itertools.combinations(range(len(conds)), 2):
        a = [r.max_payload or 0.0 for r in results[conds[i]]]
        b = [r.max_payload or 0.0 for r in results[conds[j]]]
        pw, pm = welch(a, b), mann_whitney(a, b)
        pv.append((i, j, pw))
        pairs.append({"a": conds[i], "b": conds[j], "p_welch": pw, "p_mwu": pm,
                      "diff_mean": float(np.mean(b) - np.mean(a))})
    out.csv("fig5_pvalues.csv", ["a", "b", "mean_b_minus_a_kg", "p_welch", "p_mwu"],
            ([p["a"], p["b"], p["diff_mean"], p["p_welch"], p["p_mwu"]] for p in pairs))
    out.csv("fig5_summary.csv", ["condition", "runs", "max_payload_mean_kg", "sd", "median", "min",
                                 "max", "trials_mean", "wall_s", "trials_per_s"],
            ([c, args.runs, s["max_payload_mean"], s["max_payload_sd"], s["max_payload_median"],
              s["min"], s["max"], s["trials_mean"], s["wall_time"], s["trials_per_second"]]
             for c, s in stats.items()))
    plots.bars([LABELS[c] for c in conds], [[r.max_payload or 0.0 for r in results[c]] for c in conds],
               out.file("fig5.png"), "maximum payload after learning (kg)",
               f"coaching ({args.runs} runs each; Welch p-values)", pv)
    lines = [f"{LABELS[c]}: {s['max_payload_mean']:.2f} +- {s['max_payload_sd']:.2f} kg "
             f"(median {s['max_payload_median']:g}, range {s['min']:g}-{s['max']:g}), "
             f"{s['trials_mean']:.0f} trials/run, {s['wall_time']:.0f} s; shapes {s['shapes']}; "
             f"initial ccw shoulder torque >= 50 ms in {s['runs_with_initial_ccw_shoulder_50ms']} "
             f"runs (median {s['initial_ccw_shoulder_ms_median']:.0f} ms); final C "
             f"{s['coupling_final_mean']:.2f}" for c, s in stats.items()]
    lines += [f"{p['a']} vs {p['b']}: Welch p = {p['p_welch']:.2e}, MWU p = {p['p_mwu']:.2e}"
              for p in pairs]
    man = out.manifest(args, {"conditions": conds, "via_points_deg": {c: vias[c] for c in conds},
                              "noise": None if noise is None else noise.__dict__,
                              "noise_per_run": "seed + 1e6 * run" if run_noise(noise, 1) else None,
                              "schedule": schedule.as_dict(), "test": "Welch two-sided t-test; "
                              "Mann-Whitney U two-sided alongside"},
                       {"conditions": stats, "pairs": pairs})
    man["lines"] = lines
    return man


def _timed(sp: list[Any], args: argparse.Namespace) -> tuple[list[RunResult], dict[str, Any]]:
    import time

    t0 = time.monotonic()
    res = run_many(sp, args.workers, progress=not args.no_progress, desc=f"fig5 {sp[0].label}")
    st = summarize(res, time.monotonic() - t0)
    return res, {k: st[k] for k in ("wall_time", "trials_per_second", "trials")}
