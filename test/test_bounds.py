"""The baseline-pair bounds (experiments/bounds.py, docs/calibration.md)."""

from __future__ import annotations

import math

import pytest

from weightlift_ros.experiments.bounds import quasi_static_bound, single_pd_work, straight_arm_bound
from weightlift_ros.model.world import World


def test_straight_arm_energy_bound() -> None:
    b = straight_arm_bound(World.load())
    assert b["shoulder_work_max_J"] == pytest.approx(50.0 * math.pi)
    # 2 g (first mass moment): rods 2 * 9.81 * (0.5 + 1.5 + 2.5), payload 2 * 9.81 * 3 per kg
    assert b["rise_0kg_J"] == pytest.approx(2 * 9.81 * 4.5)
    assert b["rise_per_kg_J"] == pytest.approx(2 * 9.81 * 3.0)
    assert b["payload_bound_kg"] == pytest.approx(1.1687, abs=1e-4)


def test_quasi_static_bound_is_the_wrists() -> None:
    q = quasi_static_bound(World.load(), 15.0)
    # the wrist holds link 3 and the payload horizontal: 9.81 (0.5 + m) = 50
    assert q["payload_bound_kg"] == pytest.approx(50.0 / 9.81 - 0.5, abs=1e-6)
    assert q["straight_arm_horizontal_kg"] == pytest.approx((50.0 / 9.81 - 4.5) / 3.0)


def test_single_pd_stalls_past_its_capacity() -> None:
    ok, stall = single_pd_work(World.load(), [0.8, 0.85])
    assert ok["outcome"] == "goal" and stall["outcome"] == "timeout"
    assert stall["highest_q1_deg"] > -135.0
