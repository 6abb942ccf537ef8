"""Watchdog chosen by data, and the realtime graph under load (issue 10; docs/faults.md).

For each ``watchdog_timeout`` it runs ``weightlift graph --mode realtime`` - the real simulator,
controller and learner processes - over a small schedule with a CPU hog beside it (one busy
process per core), recording only ``/diagnostics``, and reads per trial:

- false watchdog trips: the driver's ``watchdog`` events stamped inside the trial (between its
  t = 0 and its decision, while the controller was sending; the trips between trials, when the
  controller is stopped, are the watchdog doing its job and are not counted),
- late ticks: the driver's 1 Hz status counter over the trial's bag,
- lost messages: the record's ``lost_messages``,
- the outcome against the trial's lockstep twin: the same program at the same payload in-process
  (the lockstep graph equals it bit for bit, test_lockstep_equality).

    PYTHONPATH=. python bench/watchdog_trips.py --timeouts 0.01,0.02,0.05,0.1 --hog 2

The graph runs at normal priority (it is what is measured); the hog too (it is the load).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message

from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.model.config import resolve
from weightlift_ros.model.world import World
from weightlift_ros.rosio import bag_reader, contract
from weightlift_ros.run.records import RunFolder

# 1 payload, 3 timing + 9 PD trials: 12 realtime trials of a few seconds each.
SCHEDULE = """\
learner:
  ros__parameters:
    seed: 5
    schedule:
      payload_start: 0.0
      payload_step: 0.5
      max_payload: {max_payload}
      timing_trials: 3
      pd_trials: {pd_trials}
"""


@contextmanager
def cpu_hog(n: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``n`` busy processes (pure Python loops), stopped on exit."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                              stdin=subprocess.DEVNULL) for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
            p.wait()


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f}"


def graph_config(folder: Path, timeout: float, extra_learner: dict[str, Any]) -> Path:
    """``graph_realtime.yaml`` with this watchdog timeout and the learner recording only
    ``/diagnostics``, its imitation in-process (the realtime demonstration is not measured)."""
    import yaml

    doc = yaml.safe_load(Path(resolve("graph_realtime.yaml")).read_text())
    doc.setdefault("arm_simulator", {}).setdefault("ros__parameters", {})["watchdog_timeout"] = timeout
    doc.setdefault("learner", {}).setdefault("ros__parameters", {}).update(
        {"record": [contract.DIAGNOSTICS], "imitation": "in_process", **extra_learner})
    f = folder / f"graph_wd_{timeout:g}.yaml"
    f.write_text(yaml.safe_dump(doc, sort_keys=False))
    return f


def run_graph(out: Path, config: Path, schedule: Path, domain: int, mode: str = "realtime",
              timeout: float = 900.0) -> dict[str, Any]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    argv = [sys.executable, "-m", "weightlift_ros.app.cli", "graph", "--mode", mode, "--config",
            str(config), "--schedule", str(schedule), "--out", str(out), "--check", "0",
            "--quiet", "--json", "--progress", "3600"]
    r = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout)
    lines = r.stdout.strip().splitlines()
    try:
        info: dict[str, Any] = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        info = {"exit_code": r.returncode, "error": (r.stdout + r.stderr)[-2000:]}
    return info


def driver_diagnostics(bag: Path) -> tuple[list[int], list[int]]:
    """(the stamps of the watchdog events, the late_ticks counter of each status) in a bag."""
    trips, late = [], []
    for m in bag_reader.Bag.open(bag).messages([contract.DIAGNOSTICS]):
        for s in deserialize_message(m.data, DiagnosticArray).status:
            kv = {v.key: v.value for v in s.values}
            # a trip's event: the watchdog part's status sent at once, with its stamp
            if (s.name == contract.WATCHDOG_STATUS and s.message.startswith("watchdog")
                    and contract.EVENT_STAMP in kv):
                trips.append(int(kv[contract.EVENT_STAMP]))
            elif s.name == contract.DRIVER_STATUS and "late_ticks" in kv:
                late.append(int(kv["late_ticks"]))
    return trips, late


def per_trial(folder: RunFolder, world: World) -> list[dict[str, Any]]:
    kernel = Kernel(world)
    rows = []
    for r in folder.records():
        twin = kernel.evaluate(r.motor_program(), r.payload, None)[0]
        bag = folder.bag_path(r.trial)
        trips, late = driver_diagnostics(bag) if (bag / "metadata.yaml").exists() else ([], [])
        t0 = r.t0_ns or 0
        end = t0 + round(r.duration * 1e9)
        rows.append({"trial": r.trial, "outcome": r.outcome, "twin": twin.outcome,
                     "same": r.outcome == twin.outcome,
                     "false_trips": sum(1 for t in trips if t0 <= t <= end),
                     "late_ticks": (late[-1] - late[0]) if len(late) >= 2 else 0,
                     "lost": r.lost_messages or 0})
    return rows


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    return {"trials": n,
            "false_trips": sum(r["false_trips"] for r in rows),
            "trials_with_trip": sum(1 for r in rows if r["false_trips"]),
            "same_as_lockstep": sum(1 for r in rows if r["same"]),
            "late_ticks": sum(r["late_ticks"] for r in rows),
            "lost": sum(r["lost"] for r in rows)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--timeouts", default="0.01,0.02,0.05,0.1", help="watchdog timeouts, s")
    ap.add_argument("--hog", type=int, default=2, help="busy processes beside the graph (0: none)")
    ap.add_argument("--pd-trials", type=int, default=9)
    ap.add_argument("--max-payload", type=float, default=0.0)
    ap.add_argument("--domain", type=int, default=118,
                    help="ROS_DOMAIN_ID of the graphs (outside the tests' 120-231)")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    args = ap.parse_args(argv)
    world = World.load()
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="wd_bench_") as tmp:
        root = Path(tmp)
        schedule = root / "schedule.yaml"
        schedule.write_text(SCHEDULE.format(max_payload=args.max_payload, pd_trials=args.pd_trials))
        for timeout in (float(t) for t in args.timeouts.split(",")):
            out = root / f"out_{timeout:g}"
            config = graph_config(root, timeout, {})
            before = load()
            t_start = time.monotonic()
            with cpu_hog(args.hog):
                info = run_graph(out, config, schedule, args.domain)
            wall = time.monotonic() - t_start
            rows = per_trial(RunFolder(out, 0), world)
            s = summarize(rows)
            s.update(timeout_ms=timeout * 1e3, hog=args.hog, wall_s=round(wall, 1),
                     exit_code=info.get("exit_code"), load_before=before, load_after=load())
            results.append({"summary": s, "rows": rows})
            print(f"watchdog {timeout * 1e3:5.0f} ms, hog {args.hog}: {s['trials']} trials, "
                  f"{s['false_trips']} false trips ({s['trials_with_trip']} trials with one), "
                  f"{s['same_as_lockstep']}/{s['trials']} same outcome as lockstep, "
                  f"{s['late_ticks']} late ticks, {s['lost']} lost messages, {wall:.0f} s, "
                  f"exit {s['exit_code']}; {before} -> {s['load_after']}", flush=True)
            if info.get("error"):
                print(info["error"], file=sys.stderr)
    print("\n| watchdog | trials | false trips / trial | trials with a trip | same outcome as "
          "lockstep | late ticks / trial | lost messages |")
    print("|---|---|---|---|---|---|---|")
    for res in results:
        s = dict(res["summary"])
        n = max(1, s["trials"])
        print(f"| {s['timeout_ms']:.0f} ms | {s['trials']} | {s['false_trips'] / n:.2f} | "
              f"{s['trials_with_trip']} | {s['same_as_lockstep']}/{s['trials']} | "
              f"{s['late_ticks'] / n:.1f} | {s['lost']} |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
