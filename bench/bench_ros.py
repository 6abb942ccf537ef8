"""ROS graph timing (SPEC §7): realtime rate and period jitter as an independent subscriber sees
them, and lockstep steps per second and the ratio to real time.

Starts ``simulator`` and ``controller`` as separate processes (and, with ``--learner``, the learner
node recording every trial to bags), arms a trial and listens to ``/joint_states`` from this
process, which takes every sample through its own rcl wait set (so its own overhead is small).

    nice -n 10 .venv/bin/python bench/bench_ros.py --seconds 20

``--paths private,dds,public`` runs each mode once per path: with the nodes' hot path on the
private-rclpy wait set (the default), in the DDS receive thread where a node offers it
(lockstep's simulator and the controller; ``WEIGHTLIFT_DDS_THREAD=1``) and on its public-rclpy
fallback (``WEIGHTLIFT_RCLPY_PUBLIC=1`` in the node processes, :mod:`weightlift_ros.nodes.hot`);
``--rounds N`` repeats that list N times, interleaved, and prints each path's median.

``--load-graphs N`` (issue 10, "Lockstep loses nothing") runs N whole lockstep sessions at once,
``weightlift graph --config graph_lockstep.yaml`` each in a ROS domain of its own, beside a CPU hog
of ``--hog`` busy processes, and reports per graph the trials, the messages lost in transport, the
retries, the us per step over whole trials (resets and service calls included) and whether every
record equals the in-process run of the same schedule and seed (which a solo lockstep graph
equals, test/test_learner_graph.py):

    nice -n 10 .venv/bin/python bench/bench_ros.py --load-graphs 2 --hog 2

Targets (SPEC §7, with issue 18's tighter p99): realtime mean rate within 0.5 % of 1 kHz and p99
period <= 1.5 ms; lockstep >= 8x real time; under load 0 lost messages and records equal to the
in-process run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from weightlift_ros.model.world import World
from weightlift_ros.nodes import hot, qos
from weightlift_ros.nodes.clients import Caller, ControllerClient, DriverClient
from weightlift_ros.rosio import cdr, contract
from weightlift_ros.run import processes

# the arm's joints, as config/arm.yaml names them
JOINT_NAMES = World.load().arm.joint_names

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def _loadavg() -> str:
    a, b, c = os.getloadavg()
    return f"{a:.2f} {b:.2f} {c:.2f}"


class Listener:
    """This process's node: services to drive the graph, and /joint_states taken from a wait set."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node("bench_ros_listener")
        # Service answers (and, should this process's hot path be the public fallback, the
        # samples) come through an executor spun in a thread of its own.
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.group = hot.HotCallbackGroup()
        self.sub = self.node.create_subscription(JointState, contract.JOINT_STATES, lambda _m: None,
                                                 qos.JOINT_STATES_QOS, callback_group=self.group,
                                                 raw=True)
        self.hot = hot.HotSubscriptions(self.node, [self.sub], self.group)
        self.reader = cdr.JointStateReader(JOINT_NAMES)
        self.spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self.spinner.start()

    def start_trial(self, timeout: float = 30.0) -> None:
        """Reset the driver and arm the controller, through the package's own clients."""
        caller = Caller(self.node, timeout)
        driver, controller = DriverClient(self.node, caller), ControllerClient(self.node, caller)
        caller.wait_for_services([*driver.services, *controller.services], timeout)
        driver.reset()
        controller.start()

    def stop_trial(self, timeout: float = 30.0) -> None:
        caller = Caller(self.node, timeout)
        ControllerClient(self.node, caller).stop()

    def wait_publisher(self, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while self.sub.get_publisher_count() == 0:
            if time.monotonic() > end:
                raise RuntimeError("no /joint_states publisher")
            time.sleep(0.1)

    def listen(self, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        """(receive times ns, stamps ns) of every sample taken within ``seconds``."""
        t_recv: list[int] = []
        stamps: list[int] = []
        end = time.monotonic_ns() + int(seconds * 1e9)
        while (now := time.monotonic_ns()) < end:
            self.hot.wait(end - now)
            while (b := self.hot.take(0)) is not None:
                t_recv.append(time.monotonic_ns())
                stamps.append(self.reader.read(b))
        return np.array(t_recv, dtype=np.int64), np.array(stamps, dtype=np.int64)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.spinner.join(timeout=2.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def platform_floor(seconds: float, priority: int) -> dict[str, float]:
    """What the machine allows at all: a bare 1 kHz loop sleeping toward absolute deadlines at
    SCHED_FIFO, no ROS, no GIL contention, in a process of its own."""
    code = f"""
import os, time, json
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({priority}))
except OSError:
    pass
t = []
dl = time.monotonic_ns() + 1_000_000
end = dl + int({seconds} * 1e9)
while dl < end:
    now = time.monotonic_ns()
    if now < dl:
        time.sleep((dl - now) / 1e9)
    t.append(time.monotonic_ns())
    dl += 1_000_000
print(json.dumps(t))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    import json

    return _period_stats(np.array(json.loads(out.stdout), dtype=np.int64))


def _period_stats(t: np.ndarray) -> dict[str, float]:
    p = np.diff(t) * 1e-6
    return {"samples": float(t.size), "rate_hz": (t.size - 1) / ((t[-1] - t[0]) * 1e-9),
            "period_mean_ms": float(p.mean()), "period_p50_ms": float(np.percentile(p, 50)),
            "period_p99_ms": float(np.percentile(p, 99)), "period_max_ms": float(p.max())}


def _all_threads_fifo(priority: int) -> None:
    """SCHED_FIFO for every thread of this process, the DDS receive threads included: the
    measurement should show the driver's timing, not this listener's wake-up latency."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
        except OSError as e:
            print(f"listener priority: {e}")
            return


def node_paths(logdir: Path, names: tuple[str, ...] = ("simulator", "controller")) -> str:
    """The hot path each node process logged (weightlift_ros.nodes.hot says it once)."""
    said = []
    for name in names:
        text = (logdir / f"{name}.log").read_text(errors="replace")
        path = ("public" if hot.EXECUTOR in text else "dds" if hot.DDS_THREAD in text
                else "private" if hot.WAIT_SET in text else "unknown")
        said.append(f"{name} {path}")
    return ", ".join(said)


def run_mode(mode: str, seconds: float, learner: bool, env: dict[str, str], logdir: Path,
             priority: int) -> dict[str, Any]:
    procs = processes.Supervisor()
    for name, argv in (("simulator", [str(BIN / "simulator"), "--ros-args", "-p", f"mode:={mode}"]),
                       ("controller", [str(BIN / "controller")])):
        procs.start(name, argv, env=env, cwd=REPO, log=logdir / f"{name}.log")
    out: dict[str, Any] = {"mode": mode}
    listener = Listener()
    try:
        listener.wait_publisher()
        if learner:
            bags = logdir / f"learner_{mode}"
            params = REPO / "config" / f"graph_{mode}.yaml"
            procs.start("learner", [str(BIN / "learner"), "--ros-args", "--params-file",
                                    str(params), "-p", f"output_dir:={bags}"],
                        env=env, cwd=REPO, log=logdir / "learner.log")
            time.sleep(15.0)       # the learner runs its imitation trial, then drives trials
        else:
            listener.start_trial()
        listener.listen(1.0)                                  # settle
        if mode == "realtime" and priority:
            _all_threads_fifo(priority)
        t, stamps = listener.listen(seconds)
        if mode == "realtime":
            out.update(_period_stats(t))
            out["stamp_gaps"] = int(np.sum(np.diff(stamps) != 1_000_000))
        else:
            wall = (t[-1] - t[0]) * 1e-9
            sim = (stamps[-1] - stamps[0]) * 1e-9
            steps = int(np.sum(np.diff(stamps) > 0))
            out.update({"samples": int(t.size), "steps_per_s": steps / wall,
                        "real_time_factor": sim / wall,
                        "us_per_step": wall / max(steps, 1) * 1e6})
        if not learner:
            listener.stop_trial()
    finally:
        listener.close()
        procs.stop()
    out["nodes"] = node_paths(logdir)
    return out


# the node processes' environment for each --paths entry (nodes/hot.py)
PATHS = {"dds": {hot.PUBLIC_ENV: "0", hot.DDS_THREAD_ENV: "1"},
         "private": {hot.PUBLIC_ENV: "0", hot.DDS_THREAD_ENV: "0"},
         "public": {hot.PUBLIC_ENV: "1", hot.DDS_THREAD_ENV: "0"}}

# SPEC §7's targets; the p99 is issue 18's (SPEC §7: under 2 ms)
REALTIME_RATE_TOLERANCE_HZ = 5.0    # mean rate within 0.5 % of 1 kHz
REALTIME_P99_MS = 1.5
LOCKSTEP_FACTOR = 8.0               # lockstep at least 8x real time

def report(mode: str, path: str, r: dict[str, Any], seconds: float, learner: bool) -> None:
    where = f"{seconds:g} s, learner {'on' if learner else 'off'}, hot path {path} ({r['nodes']})"
    if mode == "realtime":
        ok = (abs(r["rate_hz"] - 1000.0) <= REALTIME_RATE_TOLERANCE_HZ
              and r["period_p99_ms"] <= REALTIME_P99_MS)
        print(f"realtime (independent subscriber, {where}): rate {r['rate_hz']:.2f} Hz, period mean "
              f"{r['period_mean_ms']:.4f} ms, p50 {r['period_p50_ms']:.4f} ms, p99 "
              f"{r['period_p99_ms']:.3f} ms, max {r['period_max_ms']:.3f} ms, "
              f"stamp gaps {r['stamp_gaps']} -> target {'met' if ok else 'NOT met'}")
    else:
        ok = r["real_time_factor"] >= LOCKSTEP_FACTOR
        print(f"lockstep ({where}): {r['steps_per_s']:.0f} steps/s, {r['us_per_step']:.1f} us/step, "
              f"{r['real_time_factor']:.2f}x real time -> target {'met' if ok else 'NOT met'}")


def _hog(n: int) -> list[subprocess.Popen[bytes]]:
    """``n`` busy processes at the graphs' niceness: the machine's cores taken by something else."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
            for _ in range(n)]


def _same_records(graph_folder: Path, ref_folder: Path) -> tuple[int, int]:
    """(records compared, records differing) between a graph run and the in-process run: outcome,
    cost, steps and search point, exactly."""
    from weightlift_ros.run.records import RunFolder

    a, b = RunFolder(graph_folder, 0).records(), RunFolder(ref_folder, 0).records()
    differ = sum(1 for x, y in zip(a, b, strict=False)
                 if (x.outcome, x.cost, x.steps, list(x.x)) != (y.outcome, y.cost, y.steps, list(y.x)))
    return min(len(a), len(b)), differ + abs(len(a) - len(b))


def load_graphs(n: int, hogs: int, domain: int, schedule: str, logdir: Path,
                code: list[Path]) -> None:
    """``n`` lockstep sessions in parallel beside ``hogs`` busy processes (module docstring);
    graph i runs the checkout ``code[i % len(code)]`` (an A/B of two versions under one load)."""
    import json

    from weightlift_ros.model.world import World
    from weightlift_ros.run.learn import learn_run
    from weightlift_ros.search.schedule import ShapingSchedule

    print(f"load: {n} lockstep graphs + {hogs} busy processes; uptime before: "
          f"{subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
    hog = _hog(hogs)
    procs = processes.Supervisor()
    t0 = time.monotonic()
    try:
        for i in range(n):
            tree = code[i % len(code)]
            env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                       ROS_DOMAIN_ID=str(domain + i), PYTHONUNBUFFERED="1", PYTHONPATH=str(tree))
            procs.start(f"graph{i}", [
                sys.executable, "-m", "weightlift_ros.app.cli", "graph", "--config",
                "graph_lockstep.yaml", "--schedule", schedule, "--out", str(logdir / f"g{i}"),
                "--progress", "60"], env=env, cwd=tree, log=logdir / f"graph{i}.log")
        codes = [c.wait() for c in procs]
    finally:
        procs.stop()
        for h in hog:
            h.kill()
            h.wait()
    wall = time.monotonic() - t0
    print(f"load: done in {wall:.0f} s; uptime after: "
          f"{subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
    seed = json.loads((logdir / "g0" / "run_000" / "config.json").read_text())["seed"]
    learn_run(World.load(), ShapingSchedule.load(schedule), seed=seed, out=logdir / "in_process")
    for i, rc in enumerate(codes):
        log = (logdir / f"graph{i}.log").read_text(errors="replace")
        recs = [json.loads(line) for line in
                (logdir / f"g{i}" / "run_000" / "trials.jsonl").read_text().splitlines()]
        lost = sum(r.get("lost_messages") or 0 for r in recs)
        steps = sum(r["samples"] for r in recs)
        trial_wall = sum(r["wall_time"] for r in recs)
        sim = sum(r["samples"] for r in recs) * World.load().arm.dt_ns * 1e-9
        compared, differ = _same_records(logdir / f"g{i}", logdir / "in_process")
        summary = logdir / f"g{i}" / "run_000" / "summary.json"
        best = json.loads(summary.read_text())["best_cost"] if summary.exists() else float("nan")
        print(f"graph {i} (domain {domain + i}, {code[i % len(code)]}): exit {rc}, {len(recs)} "
              f"trials, lost messages "
              f"{lost}, retries {log.count('retrying')}, lossy trials recorded "
              f"{sum(1 for r in recs if r.get('lost_messages'))}, {trial_wall / steps * 1e6:.0f} "
              f"us per step over whole trials ({sim / trial_wall:.2f}x real time), heaviest "
              f"{max(r['payload'] for r in recs):g} kg best {best:.3f}, records equal to "
              f"in-process {compared - differ}/{compared}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measuring window per mode (s)")
    ap.add_argument("--modes", default="realtime,lockstep", help="comma list: realtime,lockstep")
    ap.add_argument("--learner", action="store_true",
                    help="also run the learner node (recording bags) instead of one armed trial")
    ap.add_argument("--listener-priority", type=int, default=40,
                    help="SCHED_FIFO priority of this listener's threads in realtime (0: none)")
    ap.add_argument("--paths", default="private",
                    help="comma list: private (the rcl wait set, the default), dds (the DDS receive "
                         "thread where a node offers it: WEIGHTLIFT_DDS_THREAD=1), public "
                         "(WEIGHTLIFT_RCLPY_PUBLIC=1)")
    ap.add_argument("--rounds", type=int, default=1,
                    help="run the --paths list this many times, interleaved (an A/B under one load)")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "40")))
    ap.add_argument("--load-graphs", type=int, default=0,
                    help="run this many whole lockstep sessions at once instead (domains --domain, "
                         "--domain + 1, ...)")
    ap.add_argument("--hog", type=int, default=2, help="busy processes beside --load-graphs")
    ap.add_argument("--schedule", default="learning_short.yaml", help="schedule of --load-graphs")
    ap.add_argument("--code", default=str(REPO),
                    help="comma list of checkouts the --load-graphs graphs run in turn (an A/B of "
                         "two versions under the same load; default this one)")
    args = ap.parse_args()
    if args.load_graphs:
        if not 1 <= args.load_graphs <= 8 or not 0 <= args.hog <= 8:
            sys.exit("error: --load-graphs must be in [1, 8] and --hog in [0, 8]")
        logdir = Path(tempfile.mkdtemp(prefix="bench_ros_load_"))
        print(f"logs and runs in {logdir}")
        code = [Path(c).resolve() for c in args.code.split(",")]
        if missing := [str(c) for c in code if not (c / "weightlift_ros").is_dir()]:
            sys.exit(f"error: --code: no weightlift_ros package in {', '.join(missing)}")
        load_graphs(args.load_graphs, args.hog, args.domain, args.schedule, logdir, code)
        return
    if not 0 < args.seconds <= 600:
        sys.exit("error: --seconds must be in (0, 600]")
    paths = args.paths.split(",")
    if not paths or any(p not in PATHS for p in paths):
        sys.exit(f"error: --paths: {args.paths!r}: expected a comma list of {', '.join(PATHS)}")
    if not 1 <= args.rounds <= 10:
        sys.exit("error: --rounds must be in [1, 10]")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain),
               PYTHONUNBUFFERED="1")
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain))
    logdir = Path(tempfile.mkdtemp(prefix="bench_ros_"))
    print(f"cores {os.cpu_count()}, load average before: {_loadavg()}, logs {logdir}")
    try:
        if "realtime" in args.modes:
            f = platform_floor(min(args.seconds, 10.0), max(args.listener_priority, 1))
            print(f"platform floor (bare SCHED_FIFO 1 kHz sleeper, no ROS): rate {f['rate_hz']:.2f} Hz, "
                  f"period p99 {f['period_p99_ms']:.3f} ms, max {f['period_max_ms']:.3f} ms")
        for mode in args.modes.split(","):
            results: dict[str, list[float]] = {p: [] for p in paths}
            for _ in range(args.rounds):
                for path in paths:
                    r = run_mode(mode, args.seconds, args.learner, dict(env, **PATHS[path]), logdir,
                                 args.listener_priority)
                    print(f"load average after {mode} ({path}): {_loadavg()}")
                    report(mode, path, r, args.seconds, args.learner)
                    if mode == "lockstep":
                        results[path].append(r["us_per_step"])
            if mode == "lockstep" and len(results) > 1:
                print("lockstep us/step by path (median of rounds; rounds): " + "; ".join(
                    f"{p} {np.median(v):.1f} ({', '.join(f'{x:.0f}' for x in v)})"
                    for p, v in results.items()))
    finally:
        if not os.environ.get("BENCH_KEEP_LOGS"):
            shutil.rmtree(logdir, ignore_errors=True)


if __name__ == "__main__":
    main()
