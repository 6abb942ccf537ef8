"""Independent shaping runs in parallel: a process pool over runs, each run the core's
:func:`weightlift_ros.run.learn.learn_run` with the compiled kernel evaluating its trials.

Run ``r`` of a batch is seeded with ``base_seed + r`` (its SRS/CMA random stream) and, with sensor
noise, ``noise.seed + NOISE_SEED_STRIDE * r`` (its noise streams; trial t then uses that plus t,
as learn.kernel_evaluator does). A run's result therefore depends only on its index, never on the
worker count or on which worker ran it; results come back in run order. Progress is one tqdm bar
over runs and one over trials (workers report after each payload).

The backend is this process pool ("pool", the default) or Ray ("ray", run/ray_backend.py: a
local Ray or a cluster at ``address``): ``run_many(..., backend="ray")``, or for every run_many
inside a block, ``with using_backend("ray", address): ...`` (how ``weightlift experiment
--backend ray`` reaches the experiments' sweeps).
"""

from __future__ import annotations

import contextvars
import multiprocessing as mp
import os
import queue
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from weightlift_ros.run import batch
from weightlift_ros.run.batch import RunResult, RunSpec, bars, run_one

MAX_WORKERS = 64
BACKENDS = ("pool", "ray")
# (backend, Ray address) for run_many calls that name no backend
_BACKEND: contextvars.ContextVar[tuple[str, str | None]] = contextvars.ContextVar(
    "backend", default=("pool", None))


def check_backend(backend: str, address: str | None = None) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    if address and backend != "ray":
        raise ValueError(f"address: {address!r} names a Ray cluster; it needs backend ray")
    return backend


@contextmanager
def using_backend(backend: str, address: str | None = None, workers: int = 1) -> Iterator[None]:
    """Every run_many in this block without a backend of its own runs on ``backend``. For Ray,
    the block connects once (a local Ray with ``workers`` CPUs, or the cluster at ``address``),
    so that an experiment's many batches do not each pay Ray's start-up."""
    token = _BACKEND.set((check_backend(backend, address), address))
    started = False
    try:
        if backend == "ray":
            from weightlift_ros.run import ray_backend

            started = ray_backend.init(workers, address)
        yield
    finally:
        _BACKEND.reset(token)
        if started:
            ray_backend.shutdown()


def backend_info() -> dict[str, Any]:
    """Where this block's runs run, for an experiment's manifest: the backend, the Ray address
    asked for, and the nodes and CPUs it has (the pool: this machine, one node). Inside
    :func:`using_backend` a Ray backend is connected, so its cluster is the one the runs used."""
    backend, address = _BACKEND.get()
    if backend != "ray":
        return {"backend": backend, "address": None, "nodes": 1, "cluster_cpus": os.cpu_count()}
    from weightlift_ros.run import ray_backend

    nodes, cpus = ray_backend.cluster()
    return {"backend": backend, "address": address, "nodes": nodes, "cluster_cpus": cpus}


def _init_worker(q: Any) -> None:
    batch.QUEUE = q             # a pool worker's runs report their trials to the parent


def run_many(run_specs: Sequence[RunSpec], workers: int = 1, progress: bool = True,
             desc: str = "", start_method: str = "spawn",
             on_result: Callable[[RunResult], None] | None = None, backend: str | None = None,
             address: str | None = None) -> list[RunResult]:
    """Every run of ``run_specs``, on ``workers`` processes (1: in this process) or, with
    backend "ray", as Ray tasks (``workers`` = the CPUs of a local Ray; a cluster at ``address``
    has its own); results in the order of ``run_specs``."""
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers: {workers} is outside the allowed range [1, {MAX_WORKERS}]")
    if backend is None:
        backend, address = _BACKEND.get()
    if check_backend(backend, address) == "ray":
        from weightlift_ros.run.ray_backend import run_many_ray

        return run_many_ray(run_specs, workers, progress, desc, on_result, address)
    bar_runs, bar_trials = bars(len(run_specs), desc, progress)
    results: list[RunResult | None] = [None] * len(run_specs)
    try:
        if workers == 1 or len(run_specs) <= 1:
            local: queue.SimpleQueue[tuple[str, int]] = queue.SimpleQueue()
            for i, spec in enumerate(run_specs):
                results[i] = run_one(spec, local)
                while not local.empty():
                    bar_trials.update(local.get()[1])
                bar_runs.update(1)
                if on_result is not None:
                    on_result(results[i])       # type: ignore[arg-type]
        else:
            ctx = mp.get_context(start_method)
            q = ctx.Queue()
            with ProcessPoolExecutor(max_workers=min(workers, len(run_specs)), mp_context=ctx,
                                     initializer=_init_worker, initargs=(q,)) as pool:
                pending: dict[Future[RunResult], int] = {
                    pool.submit(run_one, spec): i for i, spec in enumerate(run_specs)}
                while pending:
                    finished, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                    _drain(q, bar_trials)
                    for f in finished:
                        i = pending.pop(f)
                        results[i] = f.result()
                        bar_runs.update(1)
                        if on_result is not None:
                            on_result(results[i])   # type: ignore[arg-type]
                _drain(q, bar_trials)
    finally:
        bar_trials.close()
        bar_runs.close()
    return [r for r in results if r is not None]


def _drain(q: Any, bar: Any) -> None:
    while True:
        try:
            _, n = q.get_nowait()
        except queue.Empty:
            return
        bar.update(n)


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, MAX_WORKERS))
