"""Parallel shaping runs: reproducible per run, independent of the worker count."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from weightlift_ros.model.world import World
from weightlift_ros.run import batch, parallel
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.noise import SensorNoise

pytestmark = [pytest.mark.slow]   # processes, pools or a build: not in make test-fast

REPO = Path(__file__).resolve().parent.parent


def short_schedule(cap: float = 0.75) -> ShapingSchedule:
    return replace(ShapingSchedule.load("learning_short.yaml"), max_payload=cap)


def comparable(r: batch.RunResult) -> dict:
    d = r.as_dict()
    d["summary"] = {k: v for k, v in d["summary"].items() if k != "wall_time"}
    return d


def test_specs_seed_each_run_independently() -> None:
    sp = batch.specs(World.load(), short_schedule(), 4, 100, noise=SensorNoise(0.01, 0.1, 7))
    assert [s.seed for s in sp] == [100, 101, 102, 103]
    seeds = [s.noise.seed for s in sp if s.noise is not None]
    assert len(set(seeds)) == 4 and seeds[0] == 7
    # trial t of run r uses noise seed + t: the streams of two runs never coincide in a run's life
    assert min(b - a for a, b in itertools.pairwise(seeds)) >= batch.NOISE_SEED_STRIDE
    assert batch.specs(World.load(), short_schedule(), 2, 5)[0].noise is None


def test_same_results_for_any_worker_count(tmp_path: Path) -> None:
    world = World.load()
    sp = batch.specs(world, short_schedule(), 3, 40, noise=SensorNoise(0.005, 0.05, 1),
                        trace_every=16)
    one = parallel.run_many(sp, workers=1, progress=False)
    two = parallel.run_many(sp, workers=2, progress=False)
    assert [comparable(r) for r in one] == [comparable(r) for r in two]
    assert [r.run for r in two] == [0, 1, 2]
    # different seeds give different runs, and a run repeated gives itself
    assert len({json.dumps(r.trace_best_cost) for r in one}) == 3
    again = batch.run_one(sp[1])
    assert comparable(again) == comparable(one[1])
    for r in one:
        assert r.trace_trials == list(range(0, r.trials, 16))
        assert r.trace_coupling[0] == 0.0          # the imitation program: W = I
        assert all(c >= 0.0 for c in r.trace_coupling)


def test_run_folders_from_workers(tmp_path: Path) -> None:
    world = World.load()
    sp = batch.specs(world, short_schedule(0.25), 2, 3, out=tmp_path)
    res = parallel.run_many(sp, workers=2, progress=False)
    for r in res:
        folder = tmp_path / f"run_{r.run:03d}"
        lines = (folder / "trials.jsonl").read_text().splitlines()
        assert len(lines) == r.trials
        assert json.loads((folder / "summary.json").read_text())["max_payload"] == r.max_payload


def test_held_payload_keeps_learning_at_the_cap() -> None:
    sch = short_schedule(0.25)           # two payloads of 32 trials
    r = batch.run_one(batch.specs(World.load(), sch, 1, 8, hold_trials=200,
                                        trace_every=8)[0])
    per_block = sch.trials_per_payload
    assert r.summary["held_blocks"] >= 1
    assert r.trials == 2 * per_block + r.summary["held_blocks"] * per_block
    assert r.trials >= 200 or r.summary["end_reason"].startswith("no success")
    assert len(r.trace_trials) == len(range(0, r.trials, 8))


def test_bad_worker_count() -> None:
    with pytest.raises(ValueError, match="workers"):
        parallel.run_many([], workers=0)


def _learn(*extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "weightlift_ros.app.cli", "learn", "--runs", "2",
                           "--schedule", "learning_short.yaml", "--max-payload", "0.25", "--json",
                           "--seed", "11", *extra], cwd=REPO, capture_output=True, text=True,
                          timeout=240)


def test_cli_learn_workers_matches_sequential() -> None:
    seq, par = _learn("--workers", "1"), _learn("--workers", "2")
    assert seq.returncode == 0, seq.stderr
    assert par.returncode == 0, par.stderr
    a, b = json.loads(seq.stdout), json.loads(par.stdout)
    assert a["max_payload"] == b["max_payload"] and a["trials"] == b["trials"]
    assert a["end_reasons"] == b["end_reasons"]


def test_cli_learn_rejects_bad_worker_count(capsys: pytest.CaptureFixture[str]) -> None:
    from weightlift_ros.app.cli import main

    with pytest.raises(SystemExit) as e:
        main(["learn", "--workers", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--workers" in err and "[1, 64]" in err
