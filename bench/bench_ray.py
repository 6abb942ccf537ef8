"""Sweeps on Ray against the process pool, in one process: wall time of the same batch of
shaping runs on 1 and 2 workers, the speed-up, and Ray's overhead per task.

    .venv/bin/python bench/bench_ray.py [--runs 8] [--schedule learning.yaml] [--max-payload 2.0]
        [--json]

- pool, 1 worker: run_many in this process (the reference);
- pool, 2 workers: the spawned process pool;
- ray, 1 and 2 CPUs: a local Ray (dashboard off, loopback) started with that many CPUs; its
  start-up is timed apart and not in the run's wall time.

Every backend runs the same runs (seed 1 + r, ``--schedule`` capped at ``--max-payload``) and
the bench checks that their results are equal. A worker's first run also pays its start: the
imports and loading the compiled kernel from numba's cache. Overhead per task: the round trip of an
empty Ray task, and (ray 1 CPU - pool 1 worker) / runs, what a run pays on Ray in practice.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from typing import Any

import ray

from weightlift_ros.model.world import World
from weightlift_ros.run import batch, parallel, ray_backend
from weightlift_ros.search.schedule import ShapingSchedule


def comparable(results: list[batch.RunResult]) -> list[dict[str, Any]]:
    out = []
    for r in results:
        d = r.as_dict()
        d["summary"] = {k: v for k, v in d["summary"].items() if k != "wall_time"}
        out.append(d)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--schedule", default="learning.yaml")
    ap.add_argument("--max-payload", type=float, default=2.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    sch = replace(ShapingSchedule.load(a.schedule), max_payload=a.max_payload)
    sp = batch.specs(World.load(), sch, a.runs, 1)
    parallel.run_many(sp[:1], workers=1, progress=False)        # compile the kernel
    wall: dict[str, float] = {}
    start: dict[str, float] = {}
    ref: list[dict[str, Any]] = []
    overhead = 0.0
    warmup = (0.0, 0.0)
    for name, backend, workers in [("pool 1", "pool", 1), ("pool 2", "pool", 2),
                                   ("ray 1", "ray", 1), ("ray 2", "ray", 2)]:
        if backend == "ray":
            t0 = time.perf_counter()
            ray_backend.init(workers, None)
            start[name] = time.perf_counter() - t0
            if workers == 1:
                overhead = ray_backend.task_overhead()
                warmup = ray_backend.worker_start(1)
        t0 = time.perf_counter()
        res = parallel.run_many(sp, workers=workers, progress=False, backend=backend)
        wall[name] = time.perf_counter() - t0
        if backend == "ray":
            ray.shutdown()
        got = comparable(res)
        ref = ref or got
        assert got == ref, f"{name}: results differ from pool 1"
    trials = sum(r.trials for r in res)
    out = {"runs": a.runs, "trials": trials, "wall_s": wall, "ray_start_s": start,
           "speedup_pool": wall["pool 1"] / wall["pool 2"],
           "speedup_ray": wall["ray 1"] / wall["ray 2"],
           "empty_task_round_trip_s": overhead, "worker_first_trial_s": warmup[0],
           "worker_warm_trial_s": warmup[1],
           "ray_overhead_per_run_s": (wall["ray 1"] - wall["pool 1"]) / a.runs}
    if a.json:
        print(json.dumps(out))
        return
    for k, v in wall.items():
        extra = f" (+ {start[k]:.1f} s start-up)" if k in start else ""
        print(f"{k:7s} {v:7.2f} s  {trials / v:7.0f} trials/s{extra}")
    print(f"speed-up 1 -> 2 workers: pool {out['speedup_pool']:.2f}x, ray {out['speedup_ray']:.2f}x")
    print(f"ray overhead: empty task round trip {overhead * 1e3:.1f} ms; "
          f"per run in practice {out['ray_overhead_per_run_s'] * 1e3:.0f} ms; a fresh worker's "
          f"first trial {warmup[0]:.2f} s (warm: {warmup[1] * 1e3:.1f} ms)")
    print("results: equal on every backend")


if __name__ == "__main__":
    main()
