"""The homing move (weightlift_ros/sim/homing.py), in-process on the core's Plant as a bare arm:
its torque is the arm's inverse dynamics while unsaturated, stays within the limit, homes from
postures a trial ends in - also with the command several steps late, as over a realtime arm -
and fails with why when it cannot. With the trial's path (the adapter's way) it retraces it on
both arms, the core's and MuJoCo's, keeping the clearance margin at every step; the clearance
itself agrees with the contact test."""

from __future__ import annotations

import itertools
import json
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from test.support.programs import imitation
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.mjsim.plant import MujocoPlant
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim.dynamics import inverse_dynamics
from weightlift_ros.sim.events import EVENT_NONE
from weightlift_ros.sim.geometry import clearance_at, contact_at, segment_clearance
from weightlift_ros.sim.homing import HomingMove, HomingSpec, homing_torque
from weightlift_ros.sim.pathtime import Profile
from weightlift_ros.sim.plant import Plant
from weightlift_ros.sim.retrace import (
    CHECK_STEP,
    HOLD_SHARE,
    PLANNED,
    STRAIGHT,
    TRACK_SHARE,
    JointPath,
    line_hold_torque,
    plan_retrace,
)

WORLD = World.load()
START = np.array(WORLD.task.start)
# the adapter's gains and bounds (config/nodes.yaml, driver_adapter)
SPEC = HomingSpec(frequency=8.0, damping=1.0, speed=4.0, position_tolerance=1e-3,
                  velocity_tolerance=1e-2, hold_ns=50_000_000, timeout_ns=30_000_000_000)


def home(q: tuple[float, ...], qd: tuple[float, ...], payload: float, delay: int = 0,
         spec: HomingSpec = SPEC) -> tuple[HomingMove, Plant]:
    plant = Plant(WORLD, payload, events=False)
    plant.set_state(np.array(q), np.array(qd))
    move = HomingMove(WORLD.arm, WORLD.task.start, payload, spec)
    pending: deque[np.ndarray] = deque(np.zeros(3) for _ in range(delay))
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        assert np.all(np.abs(tau) <= WORLD.arm.torque_limit)
        pending.append(tau.copy())
        plant.apply(pending.popleft())
    return move, plant


def test_the_torque_is_the_inverse_dynamics_of_the_law_while_unsaturated() -> None:
    rng = np.random.default_rng(1)
    out = np.zeros(3)
    for _ in range(20):
        q, qd, m = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), float(rng.uniform(0, 2))
        z = np.zeros(3)
        homing_torque(WORLD.arm.packed(), START, z, z, q, qd, 4.0, 1.0, 1e9, m, 1e9, out)
        want = inverse_dynamics(q, qd, 16.0 * (START - q) - 8.0 * qd, m, WORLD.arm)
        np.testing.assert_allclose(out, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("delay", [0, 10])
@pytest.mark.parametrize(("q", "qd", "payload"), [
    # the moves of several seconds of arm time, stepped sample by sample (2-5 s each): slow
    pytest.param((-np.pi, 0.0, 0.0), (0.0, 0.0, 0.0), 1.5,  # at the goal: falls and is caught
                 marks=pytest.mark.slow),
    pytest.param((-2.5, 2.6, -2.6), (3.0, -4.0, 5.0), 4.5,  # folded, moving, heavy
                 marks=pytest.mark.slow),
    ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.0)])
def test_homes_from_where_trials_end_also_with_a_late_command(
        q: tuple[float, ...], qd: tuple[float, ...], payload: float, delay: int) -> None:
    move, plant = home(q, qd, payload, delay)
    assert move.homed_at is not None and not move.why
    assert np.max(np.abs(plant.q - START)) <= SPEC.position_tolerance
    assert np.max(np.abs(plant.qd)) <= SPEC.velocity_tolerance
    # done on the sample that ended it, after holding inside the tolerances
    assert move.homed_at == plant.k * plant.step_ns
    assert move.inside_since is not None and move.homed_at - move.inside_since >= SPEC.hold_ns


@pytest.mark.slow      # 30 s of arm time stepped sample by sample, as the adapter would (5-15 s)
def test_a_move_that_cannot_home_fails_and_says_why() -> None:
    # A heavy arm whose continuous shoulder went a half turn past the top: 50 Nm cannot lift
    # it back over the top.
    move, _ = home((-4.8, 0.0, 0.0), (0.0, 0.0, 0.0), 4.25)
    assert move.homed_at is None
    assert move.why.startswith("homing did not hold the start posture within 30 s of arm time")
    assert "largest joint error" in move.why
    # ... and a time-out too short for any move.
    short = HomingSpec(**{**SPEC.__dict__, "timeout_ns": 100_000_000})
    move, plant = home((-np.pi, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, spec=short)
    assert move.homed_at is None and "within 0.1 s" in move.why and plant.k == 100


MODEL, ARENA = WORLD.arm.packed(), WORLD.arena.packed()
PROGRAM = imitation()
SPEC_RETRACE = HomingSpec(**{**SPEC.__dict__, "acceleration": 16.0, "clearance": 0.02})


def test_clearance_is_positive_exactly_where_there_is_no_contact() -> None:
    rng = np.random.default_rng(3)
    seen = 0
    for _ in range(3000):
        q = rng.uniform(-np.pi, np.pi, 3)
        c = clearance_at(MODEL, ARENA, q)
        touching = contact_at(MODEL, ARENA, q) != EVENT_NONE
        seen += touching
        assert touching == (c <= 0.0), (q, c)
    assert seen > 100
    # straight down: links 1 and 3 are 1 m apart along the arm, less two radii (the support
    # structure is farther: 1 m less one radius)
    assert clearance_at(MODEL, ARENA, np.zeros(3)) == pytest.approx(1.0 - 2 * 0.05)
    # straight out to the left at shoulder height: link 3 lies along the striped obstacle's
    # middle (y = 0, faces at y = +-0.5), its deepest point 0.5 m inside, plus the radius
    q_in = np.array([-np.pi / 2, 0.0, 0.0])
    assert clearance_at(MODEL, ARENA, q_in) == pytest.approx(-0.5 - 0.05)


def test_the_path_is_decimated_bounded_and_ends_at_the_last_clear_sample() -> None:
    path = JointPath(MODEL, ARENA, 0.02, spacing=0.05, capacity=50)
    path.restart(np.zeros(3))
    for x in np.linspace(0.0, -1.0, 2001):          # 1 rad of shoulder: 6 m of travel bound
        path.add(np.array([x, 0.0, 0.0]))
    assert path.n <= 50 and path.spacing > 0.05     # halved at least once
    pts = path.points()
    assert np.array_equal(pts[0], np.zeros(3)) and pts[-1][0] == -1.0
    # on toward the striped obstacle: the path stops at the last sample clear by the margin
    for x in np.linspace(-1.0, -np.pi / 2, 2001):
        path.add(np.array([x, 0.0, 0.0]))
    assert not path.clear
    last = path.points()[-1]
    assert clearance_at(MODEL, ARENA, last) >= 0.02
    assert clearance_at(MODEL, ARENA, last + np.array([-0.001, 0.0, 0.0])) < 0.02 + 0.01


def _trial_end(payload: float, plant: type[Plant] = Plant) -> tuple[JointPath, np.ndarray,
                                                                     np.ndarray, str]:
    t = run_trial(WORLD, PROGRAM, payload, record=True, plant_factory=plant)
    assert t.trajectory is not None
    path = JointPath(MODEL, ARENA, SPEC_RETRACE.clearance)
    path.restart(t.trajectory.q[0], t.trajectory.qd[0])
    for q, qd in zip(t.trajectory.q[1:], t.trajectory.qd[1:], strict=True):
        path.add(q, qd)
    return path, t.trajectory.q[-1], t.trajectory.qd[-1], t.result.outcome


def test_every_line_of_a_retrace_keeps_the_margin() -> None:
    path, q, _, outcome = _trial_end(0.0)
    assert outcome == "goal"
    plan = plan_retrace(MODEL, ARENA, path.points(), q, START, 0.02, 0.0, 40.0)
    assert not plan.why and len(plan.waypoints) < path.n      # shortcut
    assert np.array_equal(plan.waypoints[-1], START)
    for a, b in zip(plan.waypoints[1:-1], plan.waypoints[2:], strict=True):
        for f in np.linspace(0.0, 1.0, 400):
            assert clearance_at(MODEL, ARENA, a + f * (b - a)) >= 0.02


@pytest.mark.parametrize("arm", [Plant, MujocoPlant])
@pytest.mark.parametrize(("payload", "trial_arm"), [(0.0, Plant), (0.0, MujocoPlant),
                                                    (0.5, MujocoPlant)])
def test_the_retrace_homes_both_arms_clear_of_everything(
        arm: type[Plant], payload: float, trial_arm: type[Plant]) -> None:
    path, q, qd, outcome = _trial_end(payload, trial_arm)
    move, plant, worst = _home(arm, path, q, qd, payload)
    assert move.homed_at is not None, (outcome, move.why)
    assert np.max(np.abs(plant.q - START)) <= SPEC.position_tolerance
    # the arm stays within half the margin of the checked lines: clear by at least the rest
    assert worst >= 0.5 * SPEC_RETRACE.clearance, (outcome, worst)


def test_a_retrace_that_would_need_more_than_the_torque_limit_fails_before_it_moves() -> None:
    path, q, qd, _ = _trial_end(0.0)
    plant = Plant(WORLD, 4.5, events=False)
    plant.set_state(q, qd)
    move = HomingMove(WORLD.arm, WORLD.task.start, 4.5, SPEC_RETRACE, WORLD.arena, path)
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        plant.apply(tau)
    assert move.homed_at is None
    assert move.why.startswith("homing cannot retrace: holding the arm still at q = ")
    assert "\n" not in move.why
    # it ended braked, before any retrace: the arm at rest where the trial left it
    assert "retrace" not in move.phases and np.max(np.abs(plant.qd)) <= 0.05


@pytest.mark.parametrize("arm", [Plant, MujocoPlant])
def test_a_way_too_slow_to_retrace_replays_the_motion_backwards_clear_of_everything(
        arm: type[Plant]) -> None:
    # so slow a retrace that it cannot end within the time-out: the move replays the trial's
    # motion reversed in time instead (the torques the trial took), checked on the model first
    slow = HomingSpec(**{**SPEC_RETRACE.__dict__, "acceleration": 0.02, "replay": True})
    # (one that replays: from most ends the chattering trial's torques leave no room to correct
    # the reversed motion's drift, the check on the model sees it, and the reset fails saying so)
    path, q, qd, outcome = _trial_end(0.25)
    assert outcome == "goal" and path.motion() is not None
    plant = arm(WORLD, 0.25, events=False)
    plant.set_state(q, qd)
    move = HomingMove(WORLD.arm, WORLD.task.start, 0.25, slow, WORLD.arena, path)
    worst = np.inf
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        plant.apply(tau)
        if move.phase != "brake":
            worst = min(worst, clearance_at(MODEL, ARENA, plant.q))
    assert move.replay and move.homed_at is not None, move.why
    assert worst >= 0.5 * slow.clearance


HEAVY = json.loads((Path(__file__).parent / "fixtures" / "heavy_trial_programs.json")
                   .read_text())["ends"]


def _heavy_end(trial: int) -> tuple[JointPath, np.ndarray, np.ndarray, float]:
    end = next(e for e in HEAVY if e["trial"] == trial)
    t = run_trial(WORLD, MotorProgram.from_json(end["program"]), float(end["payload"]),
                  record=True)
    assert t.trajectory is not None and t.result.outcome == "goal"
    path = JointPath(MODEL, ARENA, SPEC_RETRACE.clearance)
    path.restart(t.trajectory.q[0], t.trajectory.qd[0])
    for q, qd in zip(t.trajectory.q[1:], t.trajectory.qd[1:], strict=True):
        path.add(q, qd)
    return path, t.trajectory.q[-1], t.trajectory.qd[-1], float(end["payload"])


def _home_along(arm: type[Plant], trial: int) -> tuple[HomingMove, Plant, float]:
    path, q, qd, payload = _heavy_end(trial)
    return _home(arm, path, q, qd, payload)


def _home(arm: type[Plant], path: JointPath, q: np.ndarray, qd: np.ndarray, payload: float
          ) -> tuple[HomingMove, Plant, float]:
    """The homing move run on ``arm`` from (q, qd), the torque limit checked at every step; the
    move, the plant and the least clearance on the way (braking excluded)."""
    plant = arm(WORLD, payload, events=False)
    plant.set_state(q, qd)
    move = HomingMove(WORLD.arm, WORLD.task.start, payload, SPEC_RETRACE, WORLD.arena, path)
    worst = np.inf
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        assert np.all(np.abs(tau) <= WORLD.arm.torque_limit)
        plant.apply(tau)
        if move.phase != "brake":
            worst = min(worst, clearance_at(MODEL, ARENA, plant.q))
    return move, plant, worst


@pytest.mark.parametrize("arm", [Plant, pytest.param(MujocoPlant, marks=pytest.mark.slow)])
@pytest.mark.parametrize("trial", [1500, pytest.param(3500, marks=pytest.mark.slow)])
def test_a_heavy_arm_the_trial_swung_up_comes_down_a_way_it_can_be_held_on(
        arm: type[Plant], trial: int) -> None:
    # A learned trial's end at the goal with 1.5 / 3.5 kg: the trial's own path back cannot be
    # held within the limit anywhere slow (it swung through there at the full limit), so the
    # way is planned through postures the arm can be held in, each line checked as the
    # retrace's are: the clearance margin and the hold bound along its whole length.
    move, plant, worst = _home_along(arm, trial)
    assert move.homed_at is not None, move.why
    assert move.plan is not None and move.plan.kind == PLANNED
    assert np.max(np.abs(plant.q - START)) <= SPEC.position_tolerance
    payload, scratch = plant.payload, np.zeros(3)
    hold = HOLD_SHARE * WORLD.arm.torque_limit
    for a, b in itertools.pairwise(move.plan.waypoints):
        assert segment_clearance(MODEL, ARENA, a, b, CHECK_STEP, scratch) >= 0.02
        assert line_hold_torque(MODEL, a, b, CHECK_STEP, payload, scratch) <= hold
    assert worst >= 0.5 * SPEC_RETRACE.clearance


def test_an_arm_too_heavy_to_bring_down_slowly_fails_in_one_line_and_holds() -> None:
    # With 4 kg the wrist alone needs 44 Nm to hold link 3 level, which every way down from
    # the goal passes: more than the hold bound. The reset fails before the arm moves off.
    move, plant, _ = _home_along(Plant, 4000)
    assert move.homed_at is None
    assert move.why.startswith("homing cannot retrace: holding the arm still at q = ")
    assert "holding it level takes 44 Nm at the wrist with 4 kg" in move.why
    assert "\n" not in move.why
    assert "retrace" not in move.phases and np.max(np.abs(plant.qd)) <= 0.05


def test_an_arm_against_the_obstacle_it_swung_into_falls_away_folded_clear_of_everything() -> None:
    # On MuJoCo's arm this 0.75 kg trial ends against the striped obstacle, which holds the arm
    # up: no way off it can be held within the limit. The straight move, folded first where the
    # shoulder hangs, is taken because on the model it gets off and then keeps half the margin.
    end = next(e for e in HEAVY if e["trial"] == 801)
    payload = float(end["payload"])
    t = run_trial(WORLD, MotorProgram.from_json(end["program"]), payload, record=True,
                  plant_factory=MujocoPlant)
    assert t.trajectory is not None and t.result.outcome == "contact:striped_obstacle"
    path = JointPath(MODEL, ARENA, SPEC_RETRACE.clearance)
    path.restart(t.trajectory.q[0], t.trajectory.qd[0])
    for q, qd in zip(t.trajectory.q[1:], t.trajectory.qd[1:], strict=True):
        path.add(q, qd)
    plant = MujocoPlant(WORLD, payload, events=False)
    plant.set_state(t.trajectory.q[-1], t.trajectory.qd[-1])
    move = HomingMove(WORLD.arm, WORLD.task.start, payload, SPEC_RETRACE, WORLD.arena, path)
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        assert np.all(np.abs(tau) <= WORLD.arm.torque_limit)
        plant.apply(tau)
    assert move.homed_at is not None, move.why
    assert move.plan is not None and move.plan.kind == STRAIGHT
    assert move.min_clearance < 0.0                 # it began on the obstacle ...
    assert move.min_clearance_clear >= 0.5 * SPEC_RETRACE.clearance    # ... and got clear


def test_a_bare_mujoco_arm_homes_from_the_goal_after_a_payload_is_mounted() -> None:
    # The bare MuJoCo graph's one stuck reset: the learner's first payload change (0 -> 0.25 kg)
    # is mounted on the arm at the goal, and the homing law is the one for the payload mounted.
    # Mounted without a new MuJoCo model, the arm stayed empty, the law's gravity term overshot,
    # the arm came to rest off its first line by more than the reference waits for, and the
    # reset failed after 30 s of arm time still 3.1 rad from the start.
    path, q, qd, outcome = _trial_end(0.0, MujocoPlant)
    assert outcome == "goal"
    plant = MujocoPlant(WORLD, 0.0, events=False)
    plant.set_state(q, qd)
    plant.mount(0.25)
    move = HomingMove(WORLD.arm, WORLD.task.start, 0.25, SPEC_RETRACE, WORLD.arena, path)
    worst = np.inf
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        plant.apply(tau)
        if move.phase != "brake":
            worst = min(worst, clearance_at(MODEL, ARENA, plant.q))
    assert move.homed_at is not None, move.why
    assert np.max(np.abs(plant.q - START)) <= SPEC.position_tolerance
    assert worst >= 0.5 * SPEC_RETRACE.clearance


def test_the_reference_keeps_the_torque_budget_and_rests_at_every_waypoint() -> None:
    # sim/pathtime.py: along each line as fast as the budget lets the arm go, rest to rest
    path, q, _, _ = _trial_end(0.0)
    plan = plan_retrace(MODEL, ARENA, path.points(), q, START, 0.02, 0.0, HOLD_SHARE * 50.0)
    budget = TRACK_SHARE * WORLD.arm.torque_limit
    prof = Profile(MODEL, plan.waypoints, SPEC_RETRACE.speed, SPEC_RETRACE.acceleration, 0.0,
                   budget)
    assert not prof.why
    worst, fastest, prev = 0.0, 0.0, plan.waypoints[0]
    for t in np.linspace(0.0, prof.duration, 3001):
        ref, ref_qd, ref_qdd = prof.at(t)
        worst = max(worst, float(np.max(np.abs(inverse_dynamics(ref, ref_qd, ref_qdd, 0.0,
                                                                 WORLD.arm)))))
        fastest = max(fastest, float(np.max(np.abs(ref_qd))))
        assert float(np.max(np.abs(ref - prev))) < 0.01        # continuous
        prev = ref
    # the budget holds at the points checked (0.01 rad apart); between them within 2 %
    assert worst <= 1.02 * budget and worst > 0.8 * budget      # and it is what limits the pace
    assert fastest <= SPEC_RETRACE.speed + 1e-9
    lines = [(a, b) for a, b in itertools.pairwise(plan.waypoints) if not np.array_equal(a, b)]
    assert len(prof.starts) == len(lines)
    for t, (a, _) in zip(prof.starts, lines, strict=True):
        ref, ref_qd, _ = prof.at(t)
        np.testing.assert_allclose(ref, a, atol=1e-9)
        assert np.max(np.abs(ref_qd)) < 1e-9                    # at rest on each waypoint
    np.testing.assert_array_equal(prof.at(prof.duration)[0], START)
