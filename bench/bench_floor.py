"""The floor of a lockstep step (issue 18): the round trip of one JointState-sized sample and one
effort command (Float64MultiArray of 3) between two processes on this machine, with the
contract's QoS, on each path a process can take from DDS to its Python code
(``bench/floor_roles.py``: ``socket`` - no ROS, the kernel's floor; ``public`` - rclpy executor
callbacks; ``hot`` - the project's rcl wait-set thread; ``callback`` - served from the DDS receive
thread). A lockstep step is at least one such round trip (sample out, command back).

    /work/shared/tools/heavy .venv/bin/python bench/bench_floor.py --seconds 4 --repeat 2
    /work/shared/tools/heavy .venv/bin/python bench/bench_floor.py --with-lockstep

Every configuration in the cross product of ``--paths``, ``--variants`` (Fast DDS settings:
:data:`VARIANTS`), ``--writes`` (1: the sample; 2: the sample and ``/clock``, as the simulator)
and ``--readers`` (0, or 1: a third process reading every sample, as bench_ros's listener) runs
``--repeat`` times, interleaved, so that an A/B shares one load. ``--with-lockstep`` runs
``bench/bench_ros.py --seconds 8 --modes lockstep`` after the first round (under each variant)
and prints its step time as a ratio of the floor's median round trips.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROLES = HERE / "floor_roles.py"
XML = HERE / "fastdds"
PATHS = ("socket", "zenoh", "public", "hot", "callback", "callback-ts")

# Fast DDS settings under test, as environment variables of every process of a configuration.
VARIANTS: dict[str, dict[str, str]] = {
    "default": {},
    # shared memory only (the default is UDPv4 + shared memory; data between local processes
    # already goes through shared memory, so this changes discovery, not the data path)
    "shm": {"FASTDDS_BUILTIN_TRANSPORTS": "SHM"},
    "async": {"RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS"},   # default here: SYNCHRONOUS
    # XML profiles (bench/fastdds/NAME.xml, the default profiles of every writer and reader)
    "nopiggyback": {"FASTRTPS_DEFAULT_PROFILES_FILE": str(XML / "nopiggyback.xml")},
    "noacks": {"FASTRTPS_DEFAULT_PROFILES_FILE": str(XML / "noacks.xml")},
    "best": {"FASTRTPS_DEFAULT_PROFILES_FILE": str(XML / "best.xml"), "FASTDDS_BUILTIN_TRANSPORTS": "SHM"},
}


def _loadavg() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _kill(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def run_one(path: str, variant: str, writes: int, readers: int, seconds: float,
            domain: int, logdir: Path) -> dict[str, float]:
    """One ping-pong (pong and listener first, then ping); the ping process's result."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               PYTHONUNBUFFERED="1", **VARIANTS[variant])
    common = ["--seconds", str(seconds), "--writes", str(writes), "--readers", str(readers)]
    sock_dir = Path(tempfile.mkdtemp(prefix="floor_sock_", dir=logdir))
    if path in ("socket", "zenoh"):
        common += ["--sock-dir", str(sock_dir)]
    name = f"{path}_{variant}_w{writes}_r{readers}"

    def start(role: str) -> subprocess.Popen[bytes]:
        log = open(logdir / f"{name}_{role}.log", "ab")
        return subprocess.Popen([sys.executable, str(ROLES), role, path, *common], env=env,
                                stdout=subprocess.PIPE if role == "ping" else log, stderr=log,
                                start_new_session=True)

    ros = path not in ("socket", "zenoh")
    others = [start("pong")] + [start("listen") for _ in range(readers if ros else 0)]
    try:
        ping = start("ping")
        try:
            out, _ = ping.communicate(timeout=seconds + 90)
        except subprocess.TimeoutExpired:
            _kill([ping])
            raise RuntimeError(f"{name}: no result (logs in {logdir})") from None
        if ping.returncode != 0 or not out.strip():
            raise RuntimeError(f"{name}: ping exited {ping.returncode} (logs in {logdir})")
        return dict(json.loads(out.decode().strip().splitlines()[-1]))
    finally:
        _kill(others)


def lockstep(seconds: float, variant: str, domain: int) -> float:
    """µs per step of ``bench_ros.py --modes lockstep`` with the Fast DDS settings of ``variant``
    in its node processes."""
    env = dict(os.environ, PYTHONPATH=str(HERE.parent), **VARIANTS[variant])
    argv = [sys.executable, str(HERE / "bench_ros.py"), "--seconds", f"{seconds:g}", "--modes",
            "lockstep", "--domain", str(domain)]
    out = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=seconds + 180)
    print(f"  bench_ros ({variant}): " + " | ".join(
        line for line in out.stdout.splitlines() if line.startswith(("lockstep", "load"))))
    m = re.search(r"([0-9.]+) us/step", out.stdout)
    if out.returncode != 0 or m is None:
        raise RuntimeError(f"bench_ros.py failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    return float(m.group(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=4.0, help="measuring window per run (s)")
    ap.add_argument("--paths", default="socket,public,hot,callback",
                    help=f"comma list of {', '.join(PATHS)} (zenoh needs eclipse-zenoh installed)")
    ap.add_argument("--variants", default="default", help=f"comma list of {', '.join(VARIANTS)}")
    ap.add_argument("--writes", default="1", help="comma list of 1, 2")
    ap.add_argument("--readers", default="0", help="comma list of 0, 1")
    ap.add_argument("--repeat", type=int, default=1, help="rounds, interleaved")
    ap.add_argument("--with-lockstep", action="store_true",
                    help="also bench_ros.py --seconds LOCKSTEP_SECONDS --modes lockstep, after round 1")
    ap.add_argument("--lockstep-seconds", type=float, default=8.0)
    ap.add_argument("--domain", type=int, default=random.randint(150, 230))
    args = ap.parse_args()
    paths, variants = args.paths.split(","), args.variants.split(",")
    writes, readers = [int(w) for w in args.writes.split(",")], [int(r) for r in args.readers.split(",")]
    for what, got, allowed in (("--paths", paths, PATHS), ("--variants", variants, tuple(VARIANTS)),
                               ("--writes", writes, (1, 2)), ("--readers", readers, (0, 1))):
        if bad := [g for g in got if g not in allowed]:
            sys.exit(f"error: {what}: {bad} not in {list(allowed)}")
    if not 0 < args.seconds <= 120 or not 1 <= args.repeat <= 20:
        sys.exit("error: --seconds must be in (0, 120] and --repeat in [1, 20]")
    configs = [c for c in itertools.product(paths, variants, writes, readers)
               if c[0] not in ("socket", "zenoh") or (c[1], c[2], c[3]) == (variants[0], 1, 0)]
    logdir = Path(tempfile.mkdtemp(prefix="bench_floor_"))
    print(f"cores {os.cpu_count()}, load average {_loadavg()}, domain {args.domain}, logs {logdir}")
    results: dict[tuple[str, str, int, int], list[dict[str, float]]] = {c: [] for c in configs}
    steps: dict[str, list[float]] = {v: [] for v in variants}
    for rnd in range(args.repeat):
        for c in configs:
            try:
                r = run_one(*c, args.seconds, args.domain, logdir)
            except RuntimeError as e:          # say so and go on: the other configurations stand
                print(f"round {rnd + 1} {c}: FAILED: {e}", flush=True)
                continue
            results[c].append(r)
            print(f"round {rnd + 1} {c[0]:8s} {c[1]:11s} writes {c[2]} readers {c[3]}: "
                  f"median {r['median_us']:7.1f} us, p90 {r['p90_us']:7.1f} us, "
                  f"{int(r['n'])} round trips, load {_loadavg()}", flush=True)
        if args.with_lockstep and rnd == 0:
            for v in variants:
                try:
                    steps[v].append(lockstep(args.lockstep_seconds, v, args.domain))
                except (RuntimeError, subprocess.TimeoutExpired) as e:
                    print(f"  bench_ros ({v}): FAILED: {e}", flush=True)
            time.sleep(1.0)
    print(f"summary (median of the rounds' medians / p90s), load average {_loadavg()}:")
    for c, rs in results.items():
        if not rs:
            print(f"  {c}: no result")
            continue
        med = float(np.median([r["median_us"] for r in rs]))
        p90 = float(np.median([r["p90_us"] for r in rs]))
        line = (f"  {c[0]:8s} {c[1]:11s} writes {c[2]} readers {c[3]}: round trip median "
                f"{med:7.1f} us, p90 {p90:7.1f} us")
        if steps.get(c[1]):
            step = float(np.median(steps[c[1]]))
            line += f"; lockstep step {step:.1f} us = {step / med:.2f} of these round trips"
        print(line)


if __name__ == "__main__":
    main()
