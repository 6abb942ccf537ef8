"""The MuJoCo plant (mjsim/plant.py) against the core's: the same interface and bookkeeping
(saturation, protective stop, sensor noise, payload), MuJoCo's Euler as the core's semi-implicit
step, and MuJoCo's contact detection agreeing with the core's geometry (sim/geometry.py) on
random configurations of the arm in its arena."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from weightlift_ros.engine.imitation import imitate
from weightlift_ros.mjsim.plant import MujocoPlant, compiled, event_of, geom_codes
from weightlift_ros.model.world import World
from weightlift_ros.sim.events import EVENT_JOINT_LIMIT, EVENT_NONE, EVENT_SELF_CONTACT
from weightlift_ros.sim.geometry import contact_at, limit_violated
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant

WORLD = World.load()
SEMI = replace(WORLD, arm=replace(WORLD.arm, integrator="semi_implicit"))


def run_torque(plant: Plant, tau: list[float], steps: int) -> str | None:
    event = None
    for _ in range(steps):
        event = plant.apply(np.array(tau)) or event
    return event


def test_mujoco_euler_is_the_cores_semi_implicit_step() -> None:
    """Free motion under the same torques, 300 steps: MuJoCo's Euler follows the core's
    semi-implicit Euler to rounding, and the core's default (explicit) Euler measurably not."""
    mj, semi, expl = MujocoPlant(WORLD, 1.5), Plant(SEMI, 1.5), Plant(WORLD, 1.5)
    rng = np.random.default_rng(5)
    for _ in range(300):
        tau = rng.uniform(-30.0, 30.0, 3)
        for p in (mj, semi, expl):
            assert p.apply(tau) is None
    np.testing.assert_allclose(mj.q, semi.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(mj.qd, semi.qd, rtol=0, atol=1e-8)
    assert np.abs(mj.q - expl.q).max() > 1e-5
    assert mj.k == 300 and mj.physics == "mujoco" and semi.physics == "core"


def test_saturation_payload_and_noise_are_the_cores() -> None:
    noise = SensorNoise(0.01, 0.02, 77)
    mj, core = MujocoPlant(SEMI, 3.0, noise), Plant(SEMI, 3.0, noise)
    for p in (mj, core):
        p.apply(np.array([120.0, -80.0, 10.0]))
        np.testing.assert_array_equal(p.applied, [50.0, -50.0, 10.0])
    (qm, qdm), (qc, qdc) = mj.measured(), core.measured()
    # the same noise stream: measured minus true is the same sample
    np.testing.assert_allclose(qm - mj.q, qc - core.q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(qdm - mj.qd, qdc - core.qd, rtol=0, atol=1e-15)
    model = compiled(WORLD, 3.0)
    assert model.body_subtreemass[0] == pytest.approx(sum(WORLD.arm.link_masses) + 3.0)
    with pytest.raises(ValueError, match="payload_mass"):
        MujocoPlant(WORLD, -1.0)


@pytest.mark.parametrize(("tau", "event"), [([50.0, 0.0, 0.0], "contact:support_structure"),
                                            ([0.0, 50.0, 0.0], "joint_limit"),
                                            ([-50.0, 0.0, 0.0], "contact:support_structure")])
def test_events_and_the_protective_stop(tau: list[float], event: str) -> None:
    """The same push gives the same event on both arms within a few steps; afterwards the
    MuJoCo plant applies zero torque and reports nothing more, as the core's does."""
    steps = {}
    for p in (MujocoPlant(WORLD, 0.0), Plant(SEMI, 0.0)):
        k = None
        while p.stop_event is None and p.k < 3000:
            if p.apply(np.array(tau)) is not None:
                k = p.k
        assert p.stop_event == event
        assert run_torque(p, tau, 20) is None
        np.testing.assert_array_equal(p.applied, 0.0)
        steps[p.physics] = k
    assert steps["mujoco"] is not None and steps["core"] is not None
    assert abs(steps["mujoco"] - steps["core"]) <= 10


def test_contact_detection_agrees_with_the_cores_geometry() -> None:
    """2000 random configurations: MuJoCo's contacts (capsules, boxes, link 1-link 3) name the
    core's event wherever the core's clearance is not within 1 mm of touching."""
    model = compiled(WORLD, 0.0)
    data = mujoco.MjData(model)
    codes = geom_codes(model, WORLD.arena.names)
    packed, arena = WORLD.arm.packed(), WORLD.arena.packed()
    thin = replace(WORLD.arena, link_radius=WORLD.arena.link_radius - 1e-3).packed()
    thick = replace(WORLD.arena, link_radius=WORLD.arena.link_radius + 1e-3).packed()
    rng = np.random.default_rng(3)
    seen: dict[int, int] = {}
    lim = WORLD.arm.joint_limit
    for _ in range(2000):
        q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-lim, lim), rng.uniform(-lim, lim)])
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        core = contact_at(packed, arena, q)
        if contact_at(packed, thin, q) != contact_at(packed, thick, q):
            continue                                    # a graze: either answer is right
        assert event_of(data, codes) == core, q
        seen[core] = seen.get(core, 0) + 1
    assert {EVENT_NONE, EVENT_SELF_CONTACT, 3, 4} <= set(seen), seen


def test_joint_limit_is_a_mujoco_limit() -> None:
    model = compiled(WORLD, 0.0)
    data = mujoco.MjData(model)
    codes = geom_codes(model, WORLD.arena.names)
    for q2, expected in ((WORLD.arm.joint_limit - 1e-6, False), (WORLD.arm.joint_limit + 1e-6, True)):
        q = np.array([0.0, q2, 0.0])
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        assert limit_violated(WORLD.arm.packed(), q) is expected
        assert (event_of(data, codes) == EVENT_JOINT_LIMIT) is expected
    assert list(model.jnt_limited) == list(WORLD.arm.limited_joints)


def test_imitation_trial_lifts_on_mujoco() -> None:
    core, mj = imitate(WORLD), imitate(WORLD, plant_factory=MujocoPlant)
    assert mj.complete and mj.trial.result.outcome == "goal"
    # the switching times are the arm's own: close to the core's, not the same
    assert np.abs(np.subtract(mj.switch_times, core.switch_times)).max() < 0.1


def test_a_bare_mujoco_arm_reports_nothing_and_never_stops() -> None:
    """events=False: the push that stops the full arm at the support structure goes on with the
    torque applied; MuJoCo's contact forces act (the arm touches the wall) but nothing is said."""
    p = MujocoPlant(WORLD, 0.0, events=False)
    touched = 0
    for _ in range(1500):
        assert p.apply(np.array([50.0, 0.0, 0.0])) is None
        touched += p._data.ncon > 0
    assert p.stop_event is None and touched > 0
    np.testing.assert_array_equal(p.applied, [50.0, 0.0, 0.0])
