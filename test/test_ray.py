"""The Ray backend of run_many: on a local Ray with 2 CPUs (dashboard off, loopback only), the
same seeds give the process pool's results bit for bit - through run_many, `weightlift learn`
and `weightlift experiment`; a run whose worker dies is retried and counted once."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from test.support.extras import optional_extra
from weightlift_ros.app.cli import main
from weightlift_ros.model.world import World
from weightlift_ros.run import batch, parallel
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.noise import SensorNoise

ray = optional_extra("ray", "ray", "ray")
from weightlift_ros.run import ray_backend  # noqa: E402

# starts Ray: not in make test-fast; one xdist worker runs the module (`--dist loadgroup`), so
# the module starts one Ray, not one per worker
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]


@pytest.fixture(scope="module")
def local_ray() -> Iterator[str]:
    """One local Ray for the module, as an experiment has it: a ``using_backend("ray")`` block
    (Ray's start-up is the slow part, 15-25 s here). Yields the Ray node's id; the block's end
    stops Ray. Inside it, a ``run_many`` naming no backend runs on Ray, so the tests' pool
    references name theirs."""
    assert not ray.is_initialized()
    with parallel.using_backend("ray", workers=2):
        assert ray.is_initialized()
        yield ray.get_runtime_context().get_node_id()
    assert not ray.is_initialized(), "the using_backend block left Ray running"


def test_using_backend_connects_once_for_its_block(local_ray: str, pool: list[batch.RunResult]) -> None:
    """An experiment's batches share the block's one local Ray (its stop: the fixture's end)."""
    sp = short_specs(2)
    first = parallel.run_many(sp[:1], workers=2, progress=False)
    second = parallel.run_many(sp[1:], workers=2, progress=False)
    assert ray.is_initialized() and ray.get_runtime_context().get_node_id() == local_ray
    assert [comparable(r) for r in first + second] == [comparable(r) for r in pool[:2]]


def _descendants(root: int) -> set[int]:
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parent[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, grew = {root}, True
    while grew:
        more = {p for p, pp in parent.items() if pp in out} - out
        grew = bool(more)
        out |= more
    return out


def _listening(pids: set[int]) -> list[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} has them) of the TCP sockets these processes
    listen on."""
    inodes: set[str] = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:["):
                    inodes.add(link[8:-1])
        except OSError:
            continue
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:         # 0A: LISTEN
                found.append(f[1].split(":")[0])
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux's /proc")
def test_local_ray_listens_on_loopback_only(local_ray: str) -> None:
    loopback = {"0100007F",                                 # 127.0.0.1
                "0000000000000000FFFF00000100007F",         # ::ffff:127.0.0.1
                "00000000000000000000000001000000"}         # ::1
    addrs = _listening(_descendants(os.getpid()))
    assert addrs, "found none of Ray's listening sockets"
    assert set(addrs) <= loopback, addrs


def comparable(r: batch.RunResult) -> dict[str, Any]:
    d = r.as_dict()
    d["summary"] = {k: v for k, v in d["summary"].items() if k != "wall_time"}
    return d


def short_specs(runs: int = 3) -> list[batch.RunSpec]:
    sch = replace(ShapingSchedule.load("learning_short.yaml"), max_payload=0.5)
    return batch.specs(World.load(), sch, runs, 40, noise=SensorNoise(0.005, 0.05, 1),
                          trace_every=16)


@pytest.fixture(scope="module")
def pool() -> list[batch.RunResult]:
    """The process pool's results for ``short_specs()``, in this process: the reference the Ray
    runs must equal (``short_specs(n)`` is its first ``n``)."""
    return parallel.run_many(short_specs(), workers=1, progress=False, backend="pool")


def test_ray_equals_the_pool(local_ray: str, pool: list[batch.RunResult]) -> None:
    sp = short_specs()
    seen: list[int] = []
    on_ray = parallel.run_many(sp, workers=2, progress=False, backend="ray",
                               on_result=lambda r: seen.append(r.run))
    assert [comparable(r) for r in on_ray] == [comparable(r) for r in pool]
    assert [r.run for r in on_ray] == [0, 1, 2] and sorted(seen) == [0, 1, 2]
    # using_backend routes the run_many calls that name no backend (the experiments')
    with parallel.using_backend("ray"):
        again = parallel.run_many(sp[:1], workers=2, progress=False)
    assert comparable(again[0]) == comparable(pool[0])


def test_a_run_whose_worker_dies_is_retried_once_counted(local_ray: str, pool: list[batch.RunResult],
                                                        tmp_path: Path) -> None:
    sp = short_specs(2)
    marker = str(tmp_path / "killed")

    def dies_once(spec: batch.RunSpec, q: Any) -> batch.RunResult:
        if spec.run == 1:
            try:
                os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
            except FileExistsError:
                pass
            else:
                q.put(("trials", 32))      # progress of the attempt that is lost
                os._exit(1)                # the worker process dies mid-run
        return batch.run_one(spec, q)

    on_ray = ray_backend.run_many_ray(sp, 2, progress=False, work=dies_once)
    assert os.path.exists(marker)
    assert [comparable(r) for r in on_ray] == [comparable(r) for r in pool[:2]]


def test_progress_counts_a_retried_run_once() -> None:
    count = ray_backend.TrialCount()
    for run, trials in [(0, 32), (1, 32), (1, 64), (1, 32), (1, 64), (1, 96), (0, 64)]:
        count.report(run, trials)
    assert count.total == 160
    assert count.report(1, 96) == 0


def test_learn_cli_on_ray(local_ray: str, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["learn", "--runs", "2", "--seed", "9", "--schedule", "learning_short.yaml",
            "--max-payload", "0.25", "--json"]
    assert main(args) == 0
    serial = json.loads(capsys.readouterr().out)
    assert main([*args, "--backend", "ray", "--workers", "2"]) == 0
    on_ray = json.loads(capsys.readouterr().out)
    for key in ("max_payload", "trials", "end_reasons"):
        assert on_ray[key] == serial[key]


def test_experiment_cli_on_ray(local_ray: str, tmp_path: Path) -> None:
    tiny = ["--schedule", "learning_short.yaml", "--no-progress", "--seed", "3", "--runs", "2",
            "--max-payload", "0.5", "--conditions", "standard"]
    assert main(["experiment", "fig5", "--out", str(tmp_path / "pool"), "--workers", "1", *tiny]) == 0
    assert main(["experiment", "fig5", "--out", str(tmp_path / "ray"), "--workers", "2",
                 "--backend", "ray", *tiny]) == 0
    pool = (tmp_path / "pool" / "fig5_runs.csv").read_text()
    assert pool == (tmp_path / "ray" / "fig5_runs.csv").read_text() and pool.count("\n") == 3
    # the manifests say where the runs ran (the two-node cluster: bench/ray_two_nodes.py)
    on_ray = json.loads((tmp_path / "ray" / "fig5.json").read_text())
    assert (on_ray["backend"], on_ray["address"], on_ray["nodes"], on_ray["cluster_cpus"]) == \
        ("ray", None, 1, 2)
    on_pool = json.loads((tmp_path / "pool" / "fig5.json").read_text())
    assert (on_pool["backend"], on_pool["nodes"]) == ("pool", 1)


def test_bad_backend(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="backend"):
        parallel.run_many([], backend="spark")
    with pytest.raises(ValueError, match="address"):
        parallel.run_many([], address="127.0.0.1:6379", backend="pool")
    with pytest.raises(SystemExit) as e:
        main(["learn", "--address", "auto", "--runs", "2"])
    assert e.value.code == 2 and "address" in capsys.readouterr().err
