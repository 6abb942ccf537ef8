"""Beyond the paper: SRS against other direct optimizers on the paper's task and schedule.

Every optimizer gets the same episode budget per payload step - a 50-trial timing phase and a
200-trial PD phase, each a fresh search from the best program so far, started with the phase's
SRS sigma - and the same ending rule (a payload whose phases bring no success ends the run).
Measured over --runs runs each: the maximum payload reached, the trials until a payload of 2, 4
and 6 kg is first lifted (runs that never lift it are counted, not averaged), the learned effort
(least successful cost) at 2 and 4 kg, and the final effort at each run's maximum payload.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from weightlift_ros.app.args import choices_from
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.experiments import plots
from weightlift_ros.experiments.common import Output, mann_whitney, mean_sd, welch
from weightlift_ros.model.world import World
from weightlift_ros.run.batch import RunResult, specs, summarize
from weightlift_ros.run.parallel import run_many
from weightlift_ros.search import evolution
from weightlift_ros.search.optimizer import OPTIMIZERS
from weightlift_ros.search.schedule import ShapingSchedule

MILESTONES = (2.0, 4.0, 6.0)


def add_args(p: argparse.ArgumentParser, t: dict[str, Any]) -> None:
    p.add_argument("--optimizers", default=",".join(("srs", *evolution.NAMES)),
                   help="comma-separated registered optimizers (first = the reference)")


def run(args: argparse.Namespace, world: World, schedule: ShapingSchedule) -> dict[str, Any]:
    names = choices_from("--optimizers", args.optimizers, tuple(OPTIMIZERS))
    out = Output(args.out, "optimizers")
    program = imitation_program(world)
    results: dict[str, list[RunResult]] = {}
    stats: dict[str, dict[str, Any]] = {}
    for n in names:
        t0 = time.monotonic()
        res = run_many(specs(world, replace(schedule, optimizer=n), args.runs, args.seed, program,
                             None, label=n), args.workers, progress=not args.no_progress,
                       desc=f"optimizers {n}")
        st = summarize(res, time.monotonic() - t0)
        results[n] = res
        pays = [r.max_payload or 0.0 for r in res]
        mean, sd = mean_sd(pays)
        s: dict[str, Any] = {"max_payload_mean": mean, "max_payload_sd": sd,
                             "max_payload_median": float(np.median(pays)),
                             "wall_time": st["wall_time"], "trials": st["trials"]}
        for p in MILESTONES:
            tr = [r.first_lift(p) for r in res]
            got = [t for t in tr if t is not None]
            s[f"reached_{p:g}kg"] = len(got)
            s[f"trials_to_{p:g}kg_mean"] = float(np.mean(got)) if got else None
            s[f"trials_to_{p:g}kg_sd"] = float(np.std(got, ddof=1)) if len(got) > 1 else None
        for p in (2.0, 4.0):
            e = [x for x in (r.effort_at(p) for r in res) if x is not None]
            s[f"effort_at_{p:g}kg_mean"] = float(np.mean(e)) if e else None
        fin = [x for x in (r.effort_at(r.max_payload) for r in res if r.max_payload is not None)
               if x is not None]
        s["final_effort_mean"] = float(np.mean(fin)) if fin else None
        stats[n] = s
    ref = names[0]
    pairs: list[dict[str, Any]] = []
    for a, b in itertools.combinations(names, 2):
        x = [r.max_payload or 0.0 for r in results[a]]
        y = [r.max_payload or 0.0 for r in results[b]]
        pairs.append({"a": a, "b": b, "p_welch": welch(x, y), "p_mwu": mann_whitney(x, y),
                      "diff_mean": float(np.mean(y) - np.mean(x))})
    cols = ["optimizer", "runs", "max_payload_mean_kg", "max_payload_sd", "median"]
    for p in MILESTONES:
        cols += [f"reached_{p:g}kg", f"trials_to_{p:g}kg_mean"]
    cols += ["effort_at_2kg_Nms", "effort_at_4kg_Nms", "final_effort_Nms", "wall_s"]
    out.csv("optimizers_summary.csv", cols, (
        [n, args.runs, s["max_payload_mean"], s["max_payload_sd"], s["max_payload_median"],
         *[v for p in MILESTONES for v in (s[f"reached_{p:g}kg"], s[f"trials_to_{p:g}kg_mean"])],
         s["effort_at_2kg_mean"], s["effort_at_4kg_mean"], s["final_effort_mean"], s["wall_time"]]
        for n, s in stats.items()))
    out.csv("optimizers_runs.csv", ["optimizer", "run", "seed", "max_payload_kg", "trials",
                                    *[f"first_lift_{p:g}kg" for p in MILESTONES],
                                    "effort_at_2kg", "effort_at_4kg"],
            ([n, r.run, r.seed, r.max_payload, r.trials, *[r.first_lift(p) for p in MILESTONES],
              r.effort_at(2.0), r.effort_at(4.0)] for n in names for r in results[n]))
    out.csv("optimizers_pvalues.csv", ["a", "b", "mean_b_minus_a_kg", "p_welch", "p_mwu"],
            ([p["a"], p["b"], p["diff_mean"], p["p_welch"], p["p_mwu"]] for p in pairs))
    plots.bars(names, [[r.max_payload or 0.0 for r in results[n]] for n in names],
               out.file("optimizers.png"), "maximum payload (kg)",
               f"optimizers, same budget per payload ({args.runs} runs each)",
               [(0, i, next(p["p_welch"] for p in pairs if p["a"] == ref and p["b"] == names[i]))
                for i in range(1, len(names))])
    # the fraction of runs still lifting against the payload: the learning curve over payloads
    grid = np.arange(0.0, max((r.max_payload or 0.0) for n in names for r in results[n]) + 0.25,
                     0.25)
    series = {n: (np.array([np.mean([(r.max_payload or -1.0) >= g - 1e-9 for r in results[n]])
                            for g in grid]), np.zeros(len(grid))) for n in names}
    plots.curves(grid, series, None, out.file("optimizers_survival.png"),
                 "fraction of runs that lifted it", "runs lifting each payload", "payload (kg)")
    lines = [f"{n}: max payload {s['max_payload_mean']:.2f} +- {s['max_payload_sd']:.2f} kg; "
             + "; ".join(f"to {p:g} kg: {_fmt(s[f'trials_to_{p:g}kg_mean'])} trials "
                         f"({s[f'reached_{p:g}kg']}/{args.runs})" for p in MILESTONES)
             + f"; effort at 4 kg {_fmt(s['effort_at_4kg_mean'])} Nm*s; final effort "
             f"{_fmt(s['final_effort_mean'])} Nm*s; {s['wall_time']:.0f} s" for n, s in stats.items()]
    lines += [f"{p['a']} vs {p['b']}: Welch p = {p['p_welch']:.2e}" for p in pairs if p["a"] == ref]
    m = out.manifest(args, {"optimizers": names, "budget": [schedule.timing.trials, schedule.pd.trials],
                            "schedule": schedule.as_dict()}, {"optimizers": stats, "pairs": pairs})
    m["lines"] = lines
    return m


def _fmt(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.0f}"
