"""The fault table's long cases (issue 10; docs/faults.md), each run for real through
``weightlift graph`` and reported with a figure:

- SIGKILL of the learner at random moments, then the same command again (resume), until the
  schedule is done: every trial equal to the uninterrupted in-process run, no torn record, no
  half bag visible;
- SIGKILL of the learner while a bag is being written (a ``.partial`` folder exists);
- SIGKILL of the simulator and of the controller: how long until ``weightlift graph`` ends, its
  exit code and last line;
- with ``--tests``: the cases of test/test_faults.py (disk full, unwritable folder, bad commands,
  parameters, watchdog, bad CLI input, damaged bags), their ``FAULT`` figure lines collected.

    PYTHONPATH=. nice -n 10 python bench/faults.py --kills 3 --tests

The watchdog and realtime-under-load figures are bench/watchdog_trips.py's.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from weightlift_ros.model.world import World
from weightlift_ros.run import processes
from weightlift_ros.run.learn import learn_run
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import ShapingSchedule

REPO = Path(__file__).resolve().parent.parent
# 2 payloads, 3 timing + 5 PD trials each: 16 lockstep trials.
SCHEDULE = """\
learner:
  ros__parameters:
    seed: 3
    schedule:
      payload_start: 0.0
      payload_step: 0.25
      max_payload: 0.25
      timing_trials: 3
      pd_trials: 5
"""
TRIALS = 16


class GraphRun:
    """``weightlift graph`` in a process group of its own, its output in a file."""

    def __init__(self, out: Path, schedule: Path, domain: int, log: Path) -> None:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
        self.log = log
        self.child = processes.start("graph", [
            sys.executable, "-m", "weightlift_ros.app.cli", "graph", "--schedule", str(schedule),
            "--out", str(out), "--check", "0", "--quiet", "--progress", "3600"], env=env, log=log)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def pid(self, node: str, timeout: float = 120.0) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if m := re.search(rf"started {node} \(pid=(\d+)\)", self.text()):
                return int(m.group(1))
            time.sleep(0.05)
        raise RuntimeError(f"{node} not started:\n{self.text()[-2000:]}")

    def wait(self, timeout: float = 600.0) -> int:
        """Its exit code; past ``timeout`` s it is stopped (Ctrl-C, up to 60 s, then SIGKILL)."""
        code = self.child.wait(timeout)
        return self.child.stop(grace=60.0) if code is None else code

    def last_graph_line(self) -> str:
        lines = [ln for ln in self.text().splitlines() if ln.startswith("graph: ")
                 and " after " in ln]
        return lines[-1] if lines else ""


def wait_until(cond: Any, timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if v := cond():
            return v
        time.sleep(0.001)
    raise RuntimeError(f"timed out waiting for {what}")


def torn_lines(folder: RunFolder) -> int:
    if not folder.trials_file.exists():
        return 0
    import json

    bad = 0
    for line in folder.trials_file.read_text().splitlines():
        try:
            json.loads(line)
        except json.JSONDecodeError:
            bad += 1
    return bad


def half_bags(folder: RunFolder) -> int:
    """Bag folders a reader would see (not hidden) without their metadata.yaml."""
    bags = folder.path / "bags"
    if not bags.exists():
        return 0
    return sum(1 for d in bags.iterdir()
               if d.is_dir() and not d.name.startswith(".") and not (d / "metadata.yaml").exists())


def kill_learner_and_resume(root: Path, schedule: Path, domain: int, kills: int, rng: random.Random,
                            during_write: bool) -> dict[str, Any]:
    """Run, SIGKILL the learner ``kills`` times (at a random moment, or the moment a bag is being
    written), resume each time, then compare with the in-process run."""
    out = root / ("out_write" if during_write else "out_random")
    folder = RunFolder(out, 0)
    codes, lines, partial_seen, torn, half = [], [], 0, 0, 0
    for k in range(kills + 1):
        g = GraphRun(out, schedule, domain, root / f"graph_{during_write}_{k}.log")
        learner = g.pid("learner")
        if k < kills:
            n0 = len(folder.records())
            if during_write:
                # A trial's bag this learner is writing (not one a killed learner left behind).
                bags, t_start = folder.path / "bags", time.time()

                def writing(bags: Path = bags, t_start: float = t_start) -> bool:
                    for p in bags.glob(".trial_*.partial") if bags.exists() else ():
                        try:
                            if p.stat().st_mtime >= t_start:
                                return True
                        except FileNotFoundError:       # renamed into place meanwhile
                            pass
                    return False

                wait_until(writing, 300, "a bag being written")
                partial_seen += 1
            else:
                wait_until(lambda n0=n0: len(folder.records()) > n0, 300, "a new trial")
                time.sleep(rng.uniform(0.0, 2.0))
            try:
                os.kill(learner, signal.SIGKILL)
            except ProcessLookupError:
                pass
        codes.append(g.wait())
        lines.append(g.last_graph_line())
        torn = max(torn, torn_lines(folder))
        half = max(half, half_bags(folder))
    recs = folder.records()
    ref_out = root / f"ref_{during_write}"
    learn_run(World.load(), ShapingSchedule.load(str(schedule)), seed=3, run=0, out=ref_out)
    ref = RunFolder(ref_out, 0).records()
    equal = sum(1 for a, b in zip(recs, ref, strict=False)
                if (a.trial, a.outcome, a.cost, a.steps, a.x) == (b.trial, b.outcome, b.cost,
                                                                 b.steps, b.x))
    return {"kills": kills, "exit_codes": codes, "lines": lines, "trials": len(recs),
            "equal": equal, "reference": len(ref), "torn": torn, "half_bags": half,
            "partials_after": len(list((folder.path / "bags").glob(".*.partial"))),
            "partial_seen": partial_seen}


def kill_node(root: Path, schedule: Path, domain: int, node: str,
              rng: random.Random) -> dict[str, Any]:
    out = root / f"out_kill_{node}"
    g = GraphRun(out, schedule, domain, root / f"graph_kill_{node}.log")
    pid = g.pid(node)
    folder = RunFolder(out, 0)
    wait_until(lambda: len(folder.records()) >= 1, 300, "the first trial")
    time.sleep(rng.uniform(0.0, 2.0))           # a random moment of the trials that follow
    t_kill = time.monotonic()
    os.killpg(pid, signal.SIGKILL)
    wait_until(lambda: f"the {node} died" in g.text(), 300, "the graph to name the dead node")
    named = time.monotonic() - t_kill
    code = g.wait()
    return {"node": node, "exit_code": code, "named_s": named,
            "surfaced_s": time.monotonic() - t_kill,
            "line": g.last_graph_line(), "trials": len(folder.records()),
            "half_bags": half_bags(folder)}


def run_tests() -> list[str]:
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider",
                        "-m", "", "test/test_faults.py"], cwd=REPO, capture_output=True, text=True,
                       timeout=3600)
    figures = [ln.split("FAULT ", 1)[1] for ln in r.stdout.splitlines() if "FAULT " in ln]
    summary = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-500:]
    return [*figures, f"pytest test/test_faults.py: {summary}"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=3, help="learner SIGKILLs per case")
    ap.add_argument("--seed", type=int, default=10, help="seed of the kill moments")
    ap.add_argument("--domain", type=int, default=117,
                    help="ROS_DOMAIN_ID of the graphs (outside the tests' 120-231)")
    ap.add_argument("--tests", action="store_true", help="also run test/test_faults.py")
    ap.add_argument("--only", default="random,write,simulator,controller")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    only = set(args.only.split(","))
    rows: list[tuple[str, str]] = []
    print(f"load before: {os.getloadavg()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="faults_bench_") as tmp:
        root = Path(tmp)
        schedule = root / "schedule.yaml"
        schedule.write_text(SCHEDULE)
        for during_write, name in ((False, "random"), (True, "write")):
            if name not in only:
                continue
            r = kill_learner_and_resume(root, schedule, args.domain, args.kills, rng, during_write)
            what = ("SIGKILL of the learner while a bag is written" if during_write
                    else "SIGKILL of the learner at random moments")
            rows.append((what, f"{r['kills']} kills, `weightlift graph` exit codes {r['exit_codes']}; "
                         f"after resuming {r['equal']}/{r['reference']} trials equal to the "
                         f"uninterrupted run, {r['torn']} torn records, {r['half_bags']} half bags "
                         f"visible, {r['partials_after']} .partial left"))
            print(rows[-1], r["lines"], flush=True)
        for node in ("simulator", "controller"):
            if node not in only:
                continue
            r = kill_node(root, schedule, args.domain, node, rng)
            rows.append((f"SIGKILL of the {node}",
                         f"`weightlift graph` named it {r['named_s']:.1f} s after the kill and "
                         f"ended {r['surfaced_s']:.1f} s after it (stopping the others, plots), exit "
                         f"{r['exit_code']}, {r['trials']} trials kept, {r['half_bags']} half bags: "
                         f"{r['line'][:120]}"))
            print(rows[-1], flush=True)
    if args.tests:
        rows += [("test/test_faults.py", f) for f in run_tests()]
    print(f"load after: {os.getloadavg()}")
    print("\n| case | figure |\n|---|---|")
    for case, fig in rows:
        print(f"| {case} | {fig} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
