"""Ray as the backend of :func:`weightlift_ros.run.parallel.run_many` (the optional extra
``pip install .[ray]``): one Ray task per run, on a local Ray (started here with ``workers`` CPUs,
no dashboard, bound to 127.0.0.1) or on an existing cluster (``address``).

The task is :func:`weightlift_ros.run.batch.run_one` on the run's spec - the pool's work
exactly - so a run's result depends on its index alone and equals the pool's bit for bit
(test/test_ray.py). A task whose worker dies (a killed process, a lost node) is run again by Ray
(``max_retries``); results are keyed by run index, so a retried run is counted once, and the
progress bar takes from each run its highest trial count so far, so a retry's repeated trials
are not counted twice either.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any

from weightlift_ros.run.batch import RunResult, RunSpec, bars, run_one

MAX_RETRIES = 3             # re-runs of a task whose worker died (not of a task that raised)
POLL_S = 0.2                # how often the driver looks for progress and finished runs
LOCAL_HOST = "127.0.0.1"
LOCAL_ONLY_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"

Task = Callable[[RunSpec, Any], RunResult]


class _RunTrials:
    """Stands in, inside the task, for the pool's progress queue: turns run_one's ("trials", n)
    increments into (run, trials so far) for the driver's queue."""

    def __init__(self, run: int, queue: Any) -> None:
        self.run = run
        self.queue = queue
        self.trials = 0

    def put(self, msg: tuple[str, int]) -> None:
        self.trials += msg[1]
        self.queue.put((self.run, self.trials))


class TrialCount:
    """The progress bar's trials: each run's highest report so far, summed - so that the
    trials of an attempt whose worker died are not counted again when its retry repeats them."""

    def __init__(self) -> None:
        self.runs: dict[int, int] = {}
        self.total = 0

    def report(self, run: int, trials: int) -> int:
        """Record that ``run`` has done ``trials``; returns the trials new to the bar."""
        more = max(0, trials - self.runs.get(run, 0))
        if more:
            self.runs[run] = trials
            self.total += more
        return more


def _task(spec: RunSpec, queue: Any, work: Task) -> RunResult:
    return work(spec, _RunTrials(spec.run, queue))


def loopback_only() -> None:
    """Keep a local Ray's servers on 127.0.0.1. Ray turns a node address of 127.0.0.1 into the
    machine's outward address (so that other nodes could join) and then binds its gRPC servers
    to every interface - except in its single-machine mode, which it keys on the variable
    below (named for the platforms where it is the default). Set in the environment the Ray
    processes inherit, and in the driver's already imported constants."""
    import ray._private.ray_constants as rc

    os.environ[LOCAL_ONLY_ENV] = "0"
    rc.ENABLE_RAY_CLUSTER = False


def init(workers: int, address: str | None) -> bool:
    """Connect to Ray (or start it locally); True when this call started it."""
    import ray

    if ray.is_initialized():
        return False
    if address:
        # a cluster's nodes have the package installed (docs/running.md); this machine's paths
        # mean nothing there
        ray.init(address=address, log_to_driver=False)
    else:
        # the local workers import the package from where this process does
        path = os.environ.get("PYTHONPATH")
        env = {"env_vars": {"PYTHONPATH": path}} if path else None
        # the machine's others share its cores: the local Ray gets ``workers`` CPUs, no
        # dashboard, and listens on loopback only
        loopback_only()
        ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address=LOCAL_HOST,
                 runtime_env=env, log_to_driver=False, configure_logging=False)
    return True


def cluster() -> tuple[int | None, int | None]:
    """(alive nodes, CPUs) of the connected Ray; (None, None) when none is connected."""
    import ray

    if not ray.is_initialized():
        return None, None
    nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
    return nodes, int(ray.cluster_resources().get("CPU", 0))


def shutdown() -> None:
    import ray

    ray.shutdown()


def run_many_ray(run_specs: Sequence[RunSpec], workers: int = 1, progress: bool = True,
                 desc: str = "", on_result: Callable[[RunResult], None] | None = None,
                 address: str | None = None, work: Task = run_one,
                 max_retries: int = MAX_RETRIES) -> list[RunResult]:
    """Every run of ``run_specs`` as a Ray task; results in the order of ``run_specs``.
    ``work`` is the task's body (run_one; tests put a worker-killing wrapper around it)."""
    import ray
    from ray.util.queue import Empty, Queue

    started = init(workers, address)
    bar_runs, bar_trials = bars(len(run_specs), desc, progress)
    try:
        queue = Queue()
        remote = ray.remote(num_cpus=1, max_retries=max_retries)(_task)
        pending = {remote.remote(spec, queue, work): i for i, spec in enumerate(run_specs)}
        results: list[RunResult | None] = [None] * len(run_specs)
        count = TrialCount()
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
            try:
                for run, trials in queue.get_nowait_batch(queue.qsize()):
                    bar_trials.update(count.report(run, trials))
            except Empty:
                pass
            for ref in finished:
                i = pending.pop(ref)
                r: RunResult = ray.get(ref)
                results[i] = r
                bar_trials.update(count.report(r.run, r.trials))
                bar_runs.update(1)
                if on_result is not None:
                    on_result(r)
        queue.shutdown()
    finally:
        bar_trials.close()
        bar_runs.close()
        if started:
            shutdown()
    return [r for r in results if r is not None]


def _one_trial() -> float:
    from weightlift_ros.engine.imitation import imitation_program
    from weightlift_ros.engine.kernel import Kernel
    from weightlift_ros.model.world import World

    t0 = time.perf_counter()
    world = World.load()
    Kernel(world).evaluate(imitation_program(world), 0.0)
    return time.perf_counter() - t0


def worker_start(workers: int) -> tuple[float, float]:
    """(seconds of a fresh worker's first one-trial task, of the same task once warm): what a
    worker's first run pays for the imports and loading the compiled kernel."""
    import ray

    task = ray.remote(num_cpus=1)(_one_trial)
    first = max(ray.get([task.remote() for _ in range(workers)]))
    warm = ray.get(task.remote())
    return first, warm


def task_overhead(n: int = 50) -> float:
    """Seconds per round trip of an empty task on the connected Ray (for docs/running.md)."""
    import ray

    noop = ray.remote(num_cpus=1)(lambda: None)
    ray.get([noop.remote() for _ in range(5)])          # workers warm
    t0 = time.perf_counter()
    for _ in range(n):
        ray.get(noop.remote())
    return (time.perf_counter() - t0) / n

