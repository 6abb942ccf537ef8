"""The trial judge: goal region, effort integral, failure reasons and their order, and the
recorded-stream judgement against the live in-process trial."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import Task, World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim.events import EVENT_NONE, event_name
from weightlift_ros.sim.geometry import step_event
from weightlift_ros.sim.judge import GOAL, TIMEOUT, TrialJudge, in_goal, judge_stream

WORLD = World.load()
TASK = WORLD.task
GOAL_Q = np.array(TASK.goal)
MS = 1_000_000


def test_task_constants_are_the_papers() -> None:
    assert TASK.goal == pytest.approx((-math.pi, 0.0, 0.0))
    assert TASK.goal_position_tolerance == pytest.approx(math.radians(5))
    assert TASK.goal_velocity_tolerance == 0.5
    assert TASK.max_duration_ns == 5_000_000_000
    assert TASK.failure_cost == 500.0


@pytest.mark.parametrize(("dq", "dqd", "inside"), [
    ((0, 0, 0), (0, 0, 0), True),
    ((math.radians(4.99), -math.radians(4.99), 0), (0.49, -0.49, 0.49), True),
    ((math.radians(5.01), 0, 0), (0, 0, 0), False),
    ((0, 0, -math.radians(5.01)), (0, 0, 0), False),
    ((0, 0, 0), (0, 0.51, 0), False),
    ((0, 0, 0), (0, 0, -0.51), False),
])
def test_goal_region(dq: tuple[float, ...], dqd: tuple[float, ...], inside: bool) -> None:
    assert bool(in_goal(TASK.packed(), GOAL_Q + np.array(dq), np.array(dqd, float))) is inside


def test_goal_is_not_reached_counterclockwise_modulo_2pi() -> None:
    # +180 deg is the same pose, but the goal is -180 deg (reached clockwise): no wrap-around
    assert not in_goal(TASK.packed(), np.array([math.pi, 0, 0]), np.zeros(3))


def _feed(judge: TrialJudge, stamps: list[int], qs: list[np.ndarray], taus: list[np.ndarray],
          events: dict[int, str] | None = None) -> None:
    for s, q, tau in zip(stamps, qs, taus, strict=True):
        judge.update(s, q, np.zeros(3), tau, (events or {}).get(s))


def test_effort_integral_and_goal() -> None:
    """cost = sum_k sum_j |tau_kj| (stamp_k - stamp_k-1), tau_k applied since the previous sample;
    the sample interval is taken from the stamps (here uneven)."""
    t0 = 7 * MS
    judge = TrialJudge(TASK, t0)
    far = np.zeros(3)
    stamps = [t0, t0 + 1 * MS, t0 + 3 * MS, t0 + 4 * MS]
    taus = [np.array([9.0, 9.0, 9.0]), np.array([1.0, -2.0, 3.0]), np.array([-10.0, 0.0, 0.0]),
            np.array([0.5, 0.5, -0.5])]
    _feed(judge, stamps[:3], [far, far, far], taus[:3])
    assert not judge.done
    judge.update(stamps[3], GOAL_Q, np.zeros(3), taus[3])
    r = judge.result
    assert r is not None and r.outcome == GOAL and r.success
    expect = 6.0 * 1e-3 + 10.0 * 2e-3 + 1.5 * 1e-3     # sample 0's effort counts for nothing
    assert r.cost == pytest.approx(expect, rel=1e-12)
    assert r.effort == r.cost
    assert r.duration == pytest.approx(4e-3)
    assert r.steps == 3
    # decided: later samples change nothing
    judge.update(stamps[3] + MS, far, np.zeros(3), np.array([50.0, 50, 50]), "joint_limit")
    assert judge.result is r


def test_samples_before_the_start_are_ignored() -> None:
    judge = TrialJudge(TASK, 10 * MS)
    judge.update(9 * MS, GOAL_Q, np.zeros(3), np.ones(3))          # would be a goal - too early
    assert not judge.done
    judge.update(10 * MS, np.zeros(3), np.zeros(3), np.ones(3))
    judge.update(11 * MS, GOAL_Q, np.zeros(3), np.ones(3))
    assert judge.result is not None and judge.result.cost == pytest.approx(3e-3)


def test_event_beats_goal_at_the_same_sample() -> None:
    judge = TrialJudge(TASK, 0)
    judge.update(0, np.zeros(3), np.zeros(3), np.zeros(3))
    r = judge.update(MS, GOAL_Q, np.zeros(3), np.array([20.0, 0, 0]), "contact:support_structure")
    assert r is not None
    assert (r.outcome, r.cost, r.effort) == ("contact:support_structure", 500.0, pytest.approx(0.02))


def test_goal_beats_timeout_at_the_last_sample() -> None:
    t_end = TASK.max_duration_ns
    judge = TrialJudge(TASK, 0)
    judge.update(0, np.zeros(3), np.zeros(3), np.zeros(3))
    judge.update(t_end - MS, np.zeros(3), np.zeros(3), np.ones(3))
    assert not judge.done
    r = judge.update(t_end, GOAL_Q, np.zeros(3), np.ones(3))
    assert r is not None and r.outcome == GOAL


def test_timeout_at_five_seconds() -> None:
    judge = TrialJudge(TASK, 2 * MS)
    stamps = list(range(2 * MS, 2 * MS + TASK.max_duration_ns + 1, MS))
    tau = np.array([1.0, 1.0, 0.0])
    for s in stamps[:-1]:
        assert judge.update(s, np.zeros(3), np.zeros(3), tau) is None
    r = judge.update(stamps[-1], np.zeros(3), np.zeros(3), tau)
    assert r is not None
    assert (r.outcome, r.cost, r.steps) == (TIMEOUT, 500.0, 5000)
    assert r.duration == pytest.approx(5.0)
    assert r.effort == pytest.approx(2.0 * 5.0)


def test_failure_cost_comes_from_the_task() -> None:
    judge = TrialJudge(replace(TASK, failure_cost=123.0), 0)
    judge.update(0, np.zeros(3), np.zeros(3), np.zeros(3))
    r = judge.update(MS, np.zeros(3), np.zeros(3), np.zeros(3), "joint_limit")
    assert r is not None and r.cost == 123.0 and not r.success


def test_judge_stream_event_timing() -> None:
    """An event counts at the first sample stamped at or after it; events before t0 do not
    count; the earliest event wins."""
    n = 20
    stamps = np.arange(n) * MS
    q = np.zeros((n, 3))
    eff = np.ones((n, 3))
    events = [(int(7.5 * MS), "contact:self"), (int(9 * MS), "joint_limit"), (-MS, "joint_limit")]
    r = judge_stream(TASK, 0, stamps, q, q, eff, events)
    assert r is not None
    assert r.outcome == "contact:self" and r.duration == pytest.approx(8e-3) and r.steps == 8
    # started after the first event: the second one decides
    r = judge_stream(TASK, 8 * MS, stamps, q, q, eff, events)
    assert r is not None and r.outcome == "joint_limit" and r.duration == pytest.approx(1e-3)
    # undecided stream: no result
    assert judge_stream(TASK, 0, stamps, q, q, eff) is None


def _events_of(world: World, q: np.ndarray, stamps: np.ndarray) -> list[tuple[int, str]]:
    """The driver's events, re-derived from the recorded true configurations (no noise)."""
    model, arena = world.arm.packed(), world.arena.packed()
    out = []
    for k in range(1, len(q)):
        code = step_event(model, arena, q[k - 1], q[k], np.zeros(3))
        if code != EVENT_NONE:
            out.append((int(stamps[k]), event_name(code, world.arena.names)))
            break
    return out


@pytest.mark.parametrize(("policy", "payload", "obstacles", "outcome"), [
    ("imitation", 0.0, True, GOAL),
    ("single-pd", 0.0, True, "contact:striped_obstacle"),
    ("single-pd", 1.0, False, TIMEOUT),
    ("imitation", 0.75, True, "contact:support_structure"),
])
def test_judge_stream_agrees_with_run_trial(policy: str, payload: float, obstacles: bool,
                                            outcome: str) -> None:
    world = WORLD if obstacles else replace(WORLD, arena=WORLD.arena.without_obstacles())
    program = imitation_program(WORLD) if policy == "imitation" else MotorProgram.single_pd(WORLD)
    trial = run_trial(world, program, payload, record=True)
    live = trial.result
    assert live.outcome == outcome
    traj = trial.trajectory
    assert traj is not None
    assert len(traj.t) == live.steps + 1
    assert traj.t[0] == 0.0 and np.all(traj.tau[0] == 0.0)
    assert np.all(np.abs(traj.tau) <= WORLD.arm.torque_limit)
    stamps = np.rint(traj.t * 1e9).astype(np.int64) + 123 * MS      # any start stamp will do
    events = _events_of(world, traj.q, stamps)
    r = judge_stream(world.task, int(stamps[0]), stamps, traj.q, traj.qd, traj.tau, events)
    assert r is not None
    assert r.outcome == live.outcome
    assert r.steps == live.steps
    assert r.cost == pytest.approx(live.cost, rel=1e-12, abs=1e-12)
    assert r.effort == pytest.approx(live.effort, rel=1e-12)
    assert r.duration == pytest.approx(live.duration, abs=1e-12)
    # the recorded effort integrates to the judged effort
    assert float(np.sum(np.abs(traj.tau)) * 1e-3) == pytest.approx(live.effort, rel=1e-12)


def test_trial_records_the_controller_command_saturated() -> None:
    # the first command of the single PD from rest: Kp * (-pi) on the shoulder, saturated
    trial = run_trial(WORLD, MotorProgram.single_pd(WORLD), 0.0, record=True)
    assert trial.trajectory is not None
    np.testing.assert_allclose(trial.trajectory.tau[1], [-50.0, 0.0, 0.0])


def test_task_from_params_validates() -> None:
    from weightlift_ros.model.config import load_parameters
    from weightlift_ros.model.errors import ConfigError

    p = load_parameters("arm.yaml")
    assert Task.from_params(p) == TASK
    p["task"]["goal_deg"] = [0.0, 0.0]
    with pytest.raises(ConfigError, match=r"task\.goal_deg"):
        Task.from_params(p)
