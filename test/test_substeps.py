"""arm.substeps (k): the in-process controller and Euler step at dt/k (docs/model.md, Chatter).

k = 1 is the paper's 1 ms and must change nothing (test_golden, test_kernel pin that); here: the
config key is required and validated, the kernel and the step-by-step trial still agree bit for
bit at k > 1, and a finer step removes the chatter the 1 ms step has.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import yaml

from weightlift_ros.app.cli import main
from weightlift_ros.engine.imitation import imitate, imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.config import config_dir
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.world import World
from weightlift_ros.sim.noise import SensorNoise

GOLDEN_COST = 228.6388471106368     # the imitation program at 0 kg, k = 1 (test_kernel)


@cache
def world() -> World:
    return World.load()


def _arm_file(tmp_path: Path, **changes: object) -> Path:
    doc = yaml.safe_load((config_dir() / "arm.yaml").read_text(encoding="utf-8"))
    arm = doc["/**"]["ros__parameters"]["arm"]
    for key, value in changes.items():
        if value is None:
            del arm[key]
        else:
            arm[key] = value
    p = tmp_path / "arm.yaml"
    p.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return p


def test_the_config_says_k_1() -> None:
    assert world().arm.substeps == 1
    assert world().arm.step_ns == world().arm.dt_ns


def test_missing_key_names_file_and_key(tmp_path: Path) -> None:
    p = _arm_file(tmp_path, substeps=None)
    with pytest.raises(ConfigError, match=rf"{tmp_path}/arm\.yaml: arm\.substeps: expected an integer"):
        World.load(str(p))


@pytest.mark.parametrize("value, message", [
    (0, r"arm\.substeps: expected an integer in \[1, 1000\], got 0"),
    (2.0, r"arm\.substeps: expected an integer"),
    (True, r"arm\.substeps: expected an integer"),
    (3, r"arm\.substeps: 3 does not divide dt = 1000000 ns"),
])
def test_bad_values(tmp_path: Path, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        World.load(str(_arm_file(tmp_path, substeps=value)))


def test_with_substeps_validates() -> None:
    with pytest.raises(ConfigError, match=r"arm\.substeps"):
        world().with_substeps(1001)
    assert replace(world().arm, substeps=8).step_ns == 125_000


def test_k_1_is_the_paper() -> None:
    w = world().with_substeps(1)
    r, _ = Kernel(w).evaluate(imitation_program(w), 0.0)
    assert r.cost == GOLDEN_COST and r.steps == 2210


@pytest.mark.parametrize("k", [2, 5])
@pytest.mark.parametrize("noise", [None, SensorNoise(0.01, 0.05, 7)])
def test_kernel_equals_trial_at_k(k: int, noise: SensorNoise | None) -> None:
    w = world().with_substeps(k)
    program = imitation_program(w)
    for payload in (0.0, 0.5):
        a, rec = Kernel(w).evaluate(program, payload, noise, record=True)
        b = run_trial(w, program, payload, noise, record=True)
        assert (a.outcome, a.steps, a.cost, a.effort, a.duration) == (
            b.result.outcome, b.result.steps, b.result.cost, b.result.effort, b.result.duration)
        assert rec is not None and b.trajectory is not None
        assert np.array_equal(rec[:, 0], b.trajectory.t)
        assert np.array_equal(rec[:, 7:10], b.trajectory.tau)


def test_finer_step_removes_the_chatter() -> None:
    """At 1 ms the goal PD's torques flip sign at most steps (dt Kv / mu_min > 2); at 0.2 ms they
    do not, and the imitation trial's effort drops by about a quarter (docs/model.md)."""
    flips = {}
    cost = {}
    for k in (1, 5):
        w = world().with_substeps(k)
        im = imitate(w, record=True)
        assert im.complete
        tau = im.trial.trajectory.tau[1:] if im.trial.trajectory is not None else None
        assert tau is not None
        flips[k] = float(np.mean(np.sign(tau[1:, 2]) * np.sign(tau[:-1, 2]) < 0))
        cost[k] = im.trial.result.cost
    assert flips[1] > 0.3 and flips[5] < 0.05
    assert cost[1] == GOLDEN_COST and cost[5] < 0.8 * cost[1]


def test_cli_option(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trial", "--policy", "single-pd", "--no-obstacles", "--substeps", "2"]) == 0
    assert "goal" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["trial", "--substeps", "0"])
    assert e.value.code == 2
    assert "--substeps" in capsys.readouterr().err


def test_pd3_at_rest_at_the_goal_settles_off_it_at_1ms() -> None:
    from weightlift_ros.experiments.chatter import settle_at_goal, stability_number

    assert stability_number(world(), np.zeros(3), world().program.kv) > 6.0   # needs < 2
    coarse = settle_at_goal(world())
    assert min(coarse["error_deg"][1:]) > 4.0 and coarse["in_goal_box_last_0.5s"] == 0.0
    fine = settle_at_goal(world().with_substeps(5))
    assert max(fine["error_deg"]) < 0.01 and fine["in_goal_box_last_0.5s"] == 1.0
