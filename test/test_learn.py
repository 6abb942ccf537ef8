"""In-process learning runs: the compiled kernel and the step-by-step trial give the same run,
with and without sensor noise; progress lines; the summary."""

from __future__ import annotations

import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from test.support.programs import imitation
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import World
from weightlift_ros.run.learn import Progress, kernel_evaluator, learn_run, load_records, python_evaluator
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.sim.noise import NoiseStream, SensorNoise

WORLD = World.load()
PROGRAM = imitation()
SHORT = ShapingSchedule.load("learning_short.yaml")


@pytest.mark.parametrize("noise", [None, SensorNoise(0.002, 0.01, 77)])
@pytest.mark.slow
def test_kernel_and_step_by_step_runs_agree(tmp_path: Path, noise: SensorNoise | None) -> None:
    """Two payloads of the short schedule, evaluated once by the compiled kernel and once by the
    in-process trial loop (the ROS graph's arithmetic): identical records."""
    schedule = replace(SHORT, max_payload=0.25)
    a = learn_run(WORLD, schedule, 3, out=tmp_path / "k", program=PROGRAM, noise=noise,
                  evaluator=kernel_evaluator(WORLD, noise))
    b = learn_run(WORLD, schedule, 3, out=tmp_path / "p", program=PROGRAM, noise=noise,
                  evaluator=python_evaluator(WORLD, noise))
    ra, rb = load_records(tmp_path / "k"), load_records(tmp_path / "p")
    assert len(ra) == len(rb) == a["trials"] > 0
    for x, y in zip(ra, rb, strict=True):
        assert x.outcome == y.outcome and x.steps == y.steps
        assert x.cost == pytest.approx(y.cost, rel=1e-9, abs=1e-9)
        assert x.x == y.x
    assert a["max_payload"] == b["max_payload"]


def test_noise_changes_the_trial_and_is_seeded() -> None:
    k = Kernel(WORLD)
    clean = k.evaluate(PROGRAM, 0.0)[0]
    n1 = k.evaluate(PROGRAM, 0.0, SensorNoise(0.01, 0.05, 1))[0]
    n1b = k.evaluate(PROGRAM, 0.0, SensorNoise(0.01, 0.05, 1))[0]
    n2 = k.evaluate(PROGRAM, 0.0, SensorNoise(0.01, 0.05, 2))[0]
    assert n1 == n1b
    assert n1.cost != clean.cost and n1.cost != n2.cost
    # the in-process trial draws the very same noise
    assert run_trial(WORLD, PROGRAM, 0.0, SensorNoise(0.01, 0.05, 1)).result.cost == pytest.approx(
        n1.cost, rel=1e-9)


def test_noise_stream_blocks_do_not_depend_on_look_ahead() -> None:
    noise = SensorNoise(0.1, 0.2, 5)
    a = NoiseStream(noise).table(3000)
    s = NoiseStream(noise)
    b = np.array([s.sample(k) for k in range(3000)])
    np.testing.assert_array_equal(a, b)
    assert a[:, :3].std() == pytest.approx(0.1, rel=0.05)
    assert a[:, 3:].std() == pytest.approx(0.2, rel=0.05)
    with pytest.raises(ValueError, match=r"noise\.q_std: -1(\.0)? is outside the allowed range"):
        SensorNoise(-1.0, 0.0).validate()


def test_progress_line_per_payload_and_summary(tmp_path: Path) -> None:
    stream = io.StringIO()
    schedule = replace(SHORT, max_payload=0.5)
    s = learn_run(WORLD, schedule, 2, out=tmp_path, program=PROGRAM, progress=Progress(stream))
    lines = stream.getvalue().splitlines()
    payloads = sorted({r.payload for r in load_records(tmp_path)})
    assert len(lines) == len(payloads)
    for line, p in zip(lines, payloads, strict=True):
        assert f"payload {p:5.2f} kg" in line and "trials/s" in line and "best cost" in line
    assert s["trials"] == len(load_records(tmp_path))
    assert {"run", "trials", "max_payload", "finished", "end_reason", "best_cost", "best_program",
            "wall_time"} <= set(s)
    on_disk = json.loads((tmp_path / "run_000" / "summary.json").read_text())
    assert on_disk["max_payload"] == s["max_payload"]
    cfg = json.loads((tmp_path / "run_000" / "config.json").read_text())
    assert cfg["seed"] == 2 and cfg["schedule"]["max_payload"] == 0.5
    assert cfg["initial_program"]["switch_times"] == PROGRAM.switch_times.tolist()
