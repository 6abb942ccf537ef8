"""The optimizers beyond SRS: the sequential ask/tell protocol, reproducibility, bounds, progress
on a known function, and a shaping run driven by each."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from weightlift_ros.model.world import World
from weightlift_ros.run.learn import learn_run
from weightlift_ros.search import evolution
from weightlift_ros.search.optimizer import OPTIMIZERS, Optimizer
from weightlift_ros.search.schedule import ShapingSchedule, schedule_file_parameters
from weightlift_ros.search.srs import SRSSettings

SETTINGS = SRSSettings(sigma=0.3, sigma_min=0.01, gamma=0.99, alpha=0.3, beta=0.0)
NAMES = list(evolution.NAMES)


def make(name: str, x0: np.ndarray, seed: int = 0, lo: float = -10.0, hi: float = 10.0,
         settings: SRSSettings = SETTINGS) -> Optimizer:
    bounds = (np.full(x0.shape, lo), np.full(x0.shape, hi))
    return OPTIMIZERS[name](x0, settings, np.random.default_rng(seed), bounds)


def sphere(x: np.ndarray) -> float:
    return float(np.sum((x - 0.7) ** 2))


def drive(opt: Optimizer, f: Callable[[np.ndarray], float], n: int) -> list[np.ndarray]:
    xs = []
    for _ in range(n):
        x = opt.ask()
        xs.append(x)
        opt.tell(x, f(x))
    return xs


def test_registered() -> None:
    assert {"srs", *NAMES} <= set(OPTIMIZERS)
    params = {**schedule_file_parameters(), "optimizer": "cmaes"}
    assert ShapingSchedule.from_params(params).optimizer == "cmaes"


@pytest.mark.parametrize("name", NAMES)
def test_protocol(name: str) -> None:
    x0 = np.array([0.1, -0.2, 0.3])
    opt = make(name, x0)
    first = opt.ask()
    assert np.array_equal(first, x0)                    # trial 0 evaluates the initial point
    with pytest.raises(RuntimeError):
        opt.ask()
    with pytest.raises(RuntimeError):
        opt.tell(first + 1.0, 1.0)
    with pytest.raises(ValueError):
        opt.tell(first, math.nan)
    opt.tell(first, 5.0)
    assert opt.y_best == 5.0 and np.array_equal(np.asarray(opt.x_best), x0)
    x = opt.ask()
    assert not np.array_equal(x, x0)
    opt.tell(x, 7.0)                                    # worse: the best stays
    assert opt.y_best == 5.0 and np.array_equal(np.asarray(opt.x_best), x0)
    x = opt.ask()
    opt.tell(x, 4.0)
    assert opt.y_best == 4.0 and np.array_equal(np.asarray(opt.x_best), x)
    assert opt.sigma > 0


@pytest.mark.parametrize("name", NAMES)
def test_reproducible_and_seeded(name: str) -> None:
    x0 = np.zeros(5)
    a = drive(make(name, x0, seed=4), sphere, 40)
    b = drive(make(name, x0, seed=4), sphere, 40)
    c = drive(make(name, x0, seed=5), sphere, 40)
    assert all(np.array_equal(u, v) for u, v in zip(a, b, strict=True))
    assert not all(np.array_equal(u, v) for u, v in zip(a, c, strict=True))


@pytest.mark.parametrize("name", NAMES)
def test_stays_in_bounds(name: str) -> None:
    opt = make(name, np.zeros(4), lo=-0.05, hi=0.05)
    for x in drive(opt, lambda x: float(-np.sum(x)), 60):
        assert np.all(x >= -0.05) and np.all(x <= 0.05)


@pytest.mark.parametrize("name", NAMES)
def test_improves_a_sphere_in_24_dimensions(name: str, tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)                          # pycma must not write its log files
    x0 = np.zeros(24)
    opt = make(name, x0, settings=replace(SETTINGS, sigma=0.1))
    drive(opt, sphere, 200)
    assert opt.y_best < 0.5 * sphere(x0)
    assert list(tmp_path.iterdir()) == []


def test_one_plus_one_fifth_rule() -> None:
    opt = make("one-plus-one", np.zeros(2), settings=replace(SETTINGS, sigma=0.2, sigma_min=0.1))
    x = opt.ask()
    opt.tell(x, 1.0)
    x = opt.ask()
    opt.tell(x, 0.5)                                     # success
    assert math.isclose(opt.sigma, 0.2 * math.exp(1 / 3))
    s = opt.sigma
    x = opt.ask()
    opt.tell(x, 0.9)                                     # failure
    assert math.isclose(opt.sigma, s * math.exp(-1 / 12))
    for _ in range(100):
        x = opt.ask()
        opt.tell(x, 2.0)
    assert opt.sigma == 0.1                              # floored at sigma_min
    # a plateau of equal costs (the 500 of failed trials) moves the parent, shrinks sigma
    opt2 = make("one-plus-one", np.zeros(2), settings=replace(SETTINGS, sigma=0.2, sigma_min=0.01))
    x = opt2.ask()
    opt2.tell(x, 500.0)
    for _ in range(10):
        x = opt2.ask()
        opt2.tell(x, 500.0)
    assert math.isclose(opt2.sigma, 0.2 * math.exp(-10 / 12))
    assert isinstance(opt2, evolution.OnePlusOneES) and np.array_equal(opt2.parent, x)


@pytest.mark.parametrize("name", NAMES)
def test_shaping_run_with_each_optimizer(name: str) -> None:
    world = World.load()
    sch = replace(ShapingSchedule.load("learning_short.yaml"), optimizer=name, max_payload=0.5)
    a = learn_run(world, sch, 3)
    b = learn_run(world, sch, 3)
    assert a["trials"] == 3 * sch.trials_per_payload or a["end_reason"].startswith("no success")
    assert {k: v for k, v in a.items() if k != "wall_time"} == {
        k: v for k, v in b.items() if k != "wall_time"}
    assert a["max_payload"] is not None
