"""A CPU hog for the test suite's load target (issue 17: one green ``make test`` beside a
two-process hog): ``--processes`` busy loops (default 2, one per core of the 2-core CI machine)
that each stop by themselves after ``--seconds``, so a forgotten hog cannot outlive its run.

    .venv/bin/python bench/cpu_hog.py --seconds 900 &  make test

Each loop is plain Python arithmetic (no sleep, no I/O): it keeps its core at 100 % and competes
with the suite's processes for the scheduler as an unrelated job would. It prints how many loop
rounds each process made, so a run's load can be compared with another's.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import sys
import time


def spin(seconds: float, rounds: mp.Queue) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)          # the parent decides when to stop early
    end = time.monotonic() + seconds
    n = 0
    x = 1
    while time.monotonic() < end:
        for _ in range(10_000):
            x = (x * 1_103_515_245 + 12_345) & 0x7FFF_FFFF
        n += 1
    rounds.put((os.getpid(), n))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, required=True,
                    help="how long each busy loop runs before it stops by itself (> 0)")
    ap.add_argument("--processes", type=int, default=2, help="busy loops, one process each (>= 1)")
    a = ap.parse_args(argv)
    if not a.seconds > 0:
        ap.error(f"--seconds must be > 0, got {a.seconds}")
    if a.processes < 1:
        ap.error(f"--processes must be >= 1, got {a.processes}")
    rounds: mp.Queue = mp.Queue()
    procs = [mp.Process(target=spin, args=(a.seconds, rounds), daemon=True) for _ in range(a.processes)]
    for p in procs:
        p.start()
    print(f"cpu_hog: {a.processes} busy loops for {a.seconds:g} s (pids "
          f"{', '.join(str(p.pid) for p in procs)})", flush=True)
    try:
        for p in procs:
            p.join(a.seconds + 30)
    except KeyboardInterrupt:
        for p in procs:
            p.terminate()
        for p in procs:
            p.join()
        print("cpu_hog: stopped early", flush=True)
        return 130
    done = [rounds.get(timeout=5) for p in procs if p.exitcode == 0]
    for p in procs:
        if p.is_alive():                                    # a stalled child: not left behind
            p.kill()
            p.join()
    print("cpu_hog: done, rounds per process: " + ", ".join(f"{pid}: {n}" for pid, n in done), flush=True)
    return 0 if len(done) == len(procs) else 1


if __name__ == "__main__":
    sys.exit(main())
