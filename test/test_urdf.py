"""The robot description (rosio/urdf.py) against the core, through independent libraries: the
forward dynamics of Pinocchio and MuJoCo built from the generated URDF equal
``weightlift_ros.dynamics.forward_dynamics``; Pinocchio's forward kinematics equals the core's
joint points mapped into ``world`` (rosio/frames.py); an independent parser (yourdfpy) reads the
model's values back; the committed ``urdf/weightlifter.urdf`` is the generator's output."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from weightlift_ros.app import cli
from weightlift_ros.dynamics import forward_dynamics
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.world import World
from weightlift_ros.rosio import contract, frames
from weightlift_ros.rosio.urdf import VELOCITY_LIMIT, robot_description
from weightlift_ros.sim.geometry import joint_points

REPO = Path(__file__).resolve().parent.parent
WORLD = World.load()
ARM = WORLD.arm
PAYLOADS = [0.0, 0.25, 1.0, 3.7, 9.25, 20.0]
# gravity along the core's -y, in world
GRAVITY = np.array(frames.to_world(0.0, -ARM.gravity))


def states(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Random (q, qd, tau): q1 anywhere (the shoulder is continuous), q2 and q3 within their
    limits (MuJoCo would add a limit force outside), torques within the saturation."""
    rng = np.random.default_rng(seed)
    lim = ARM.joint_limit
    out = []
    for _ in range(n):
        q = np.array([rng.uniform(-2 * math.pi, 2 * math.pi), rng.uniform(-lim, lim),
                      rng.uniform(-lim, lim)])
        out.append((q, rng.uniform(-8.0, 8.0, 3), rng.uniform(-ARM.torque_limit,
                                                              ARM.torque_limit, 3)))
    return out


class PinocchioArm:
    def __init__(self, payload: float) -> None:
        self.model = pin.buildModelFromXML(robot_description(WORLD, payload))
        self.model.gravity.linear = GRAVITY
        self.data = self.model.createData()

    def config(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio's configuration of the core's q: a continuous joint is (cos, sin)."""
        x = pin.neutral(self.model)
        for name, angle in zip(ARM.joint_names, q, strict=True):
            j = self.model.joints[self.model.getJointId(name)]
            if j.nq == 2:
                x[j.idx_q:j.idx_q + 2] = math.cos(angle), math.sin(angle)
            else:
                x[j.idx_q] = angle
        return x

    def velocity(self, v: np.ndarray) -> np.ndarray:
        out = np.zeros(self.model.nv)
        for name, value in zip(ARM.joint_names, v, strict=True):
            out[self.model.joints[self.model.getJointId(name)].idx_v] = value
        return out

    def accelerations(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        a = pin.aba(self.model, self.data, self.config(q), self.velocity(qd), self.velocity(tau))
        return np.array([a[self.model.joints[self.model.getJointId(n)].idx_v]
                         for n in ARM.joint_names])


class MujocoArm:
    def __init__(self, payload: float) -> None:
        self.model = mujoco.MjModel.from_xml_string(robot_description(WORLD, payload))
        self.model.opt.gravity[:] = GRAVITY
        # The core's contacts are failure events, not forces: the free arm's dynamics only.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        self.data = mujoco.MjData(self.model)
        self.qpos = [int(self.model.joint(n).qposadr[0]) for n in ARM.joint_names]
        self.dof = [int(self.model.joint(n).dofadr[0]) for n in ARM.joint_names]

    def accelerations(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        d = self.data
        d.qpos[self.qpos] = q
        d.qvel[self.dof] = qd
        d.qfrc_applied[self.dof] = tau
        mujoco.mj_forward(self.model, d)
        return np.array(d.qacc[self.dof])


def max_error(arm: PinocchioArm | MujocoArm, payload: float, n: int, seed: int) -> float:
    """The largest |qdd - core| (rad/s^2) over ``n`` random states."""
    return max(float(np.abs(arm.accelerations(q, qd, tau)
                            - forward_dynamics(q, qd, tau, payload)).max())
               for q, qd, tau in states(n, seed))


def max_errors(n: int = 200, seed: int = 42) -> dict[str, float]:
    """docs/interfaces.md's numbers: the largest error of each library over PAYLOADS."""
    return {kind.__name__: max(max_error(kind(p), p, n, seed) for p in PAYLOADS)
            for kind in (PinocchioArm, MujocoArm)}


@pytest.mark.parametrize("payload", PAYLOADS)
def test_pinocchio_forward_dynamics_equals_the_core(payload: float) -> None:
    arm = PinocchioArm(payload)
    assert arm.model.nv == 3
    assert max_error(arm, payload, 200, seed=int(payload * 100)) <= 1e-9


@pytest.mark.parametrize("payload", PAYLOADS)
def test_mujoco_forward_dynamics_equals_the_core(payload: float) -> None:
    arm = MujocoArm(payload)
    assert arm.model.nv == 3
    np.testing.assert_allclose(arm.model.body_subtreemass[0], sum(ARM.link_masses) + payload)
    assert max_error(arm, payload, 200, seed=1 + int(payload * 100)) <= 1e-9


def test_random_payloads_both_libraries() -> None:
    rng = np.random.default_rng(7)
    for payload in rng.uniform(0.0, 15.0, 6):
        p, m = PinocchioArm(float(payload)), MujocoArm(float(payload))
        for q, qd, tau in states(20, seed=int(payload * 1000)):
            core = forward_dynamics(q, qd, tau, float(payload))
            np.testing.assert_allclose(p.accelerations(q, qd, tau), core, rtol=0, atol=1e-9)
            np.testing.assert_allclose(m.accelerations(q, qd, tau), core, rtol=0, atol=1e-9)


def test_a_wrong_payload_is_seen() -> None:
    """The comparison can fail: the description of another payload disagrees with the core."""
    arm = PinocchioArm(1.0)
    q, qd, tau = states(1, seed=3)[0]
    assert np.abs(arm.accelerations(q, qd, tau) - forward_dynamics(q, qd, tau, 1.5)).max() > 1e-3


def test_forward_kinematics_is_the_cores_geometry_in_world() -> None:
    """Pinocchio's frame placements of the URDF = the core's joint points mapped by
    rosio/frames.py, and each link turned by its absolute angle about frames.JOINT_AXIS."""
    arm = PinocchioArm(2.0)
    model, data = arm.model, arm.data
    packed = ARM.packed()
    for q, _, _ in states(100, seed=11):
        pin.framesForwardKinematics(model, data, arm.config(q))
        x1, y1, x2, y2, x3, y3 = joint_points(packed, q)
        expected = {contract.LINK_FRAMES[0]: (0.0, 0.0), contract.LINK_FRAMES[1]: (x1, y1),
                    contract.LINK_FRAMES[2]: (x2, y2), contract.PAYLOAD_FRAME: (x3, y3)}
        phi = np.cumsum(q)
        turned = {**dict(zip(contract.LINK_FRAMES, phi, strict=True)),
                  contract.PAYLOAD_FRAME: phi[2]}
        for frame, (x, y) in expected.items():
            placement = data.oMf[model.getFrameId(frame)]
            np.testing.assert_allclose(placement.translation, frames.to_world(x, y), atol=1e-12)
            np.testing.assert_allclose(placement.rotation, frames.rotation_matrix(turned[frame]),
                                       atol=1e-12)
            qx, qy, qz, qw = frames.rotation_quaternion(turned[frame])
            np.testing.assert_allclose(pin.Quaternion(qw, qx, qy, qz).toRotationMatrix(),
                                       placement.rotation, atol=1e-12)


def test_the_mapping_keeps_the_sense_of_rotation() -> None:
    """z up, the arm in x–z: a positive core angle swings the hanging arm toward +x in both
    pictures (the core: (sin q1, -cos q1)), and carries +x toward +z (counterclockwise seen from
    -y, where the world picture is the core's: x right, z up)."""
    assert frames.JOINT_AXIS == (0.0, -1.0, 0.0)
    assert frames.to_world(0.3, -0.7) == (0.3, 0.0, -0.7)
    r = frames.rotation_matrix(0.1)
    assert (r @ np.array([1.0, 0.0, 0.0]))[2] > 0
    hanging = r @ np.array(frames.to_world(0.0, -1.0))
    np.testing.assert_allclose(hanging, frames.to_world(math.sin(0.1), -math.cos(0.1)), atol=1e-15)


def test_an_independent_parser_reads_the_models_values(tmp_path: Path) -> None:
    import yourdfpy  # here, not at collection: it takes 0.5 s to import (trimesh, ...)

    path = tmp_path / "arm.urdf"
    path.write_text(robot_description(WORLD, 3.25))
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert robot.validate()
    assert robot.robot.name == contract.ROBOT_NAME
    joints = {j.name: j for j in robot.robot.joints}
    assert set(joints) == {*ARM.joint_names, contract.PAYLOAD_JOINT}
    for i, name in enumerate(ARM.joint_names):
        j = joints[name]
        assert j.type == ("revolute" if ARM.limited_joints[i] else "continuous")
        np.testing.assert_array_equal(j.axis, frames.JOINT_AXIS)
        assert j.limit.effort == ARM.torque_limit == 50.0
        assert j.limit.velocity == VELOCITY_LIMIT
        if ARM.limited_joints[i]:
            assert j.limit.lower == -ARM.joint_limit and j.limit.upper == ARM.joint_limit
            assert j.limit.upper == pytest.approx(math.radians(150.0), abs=1e-15)
    assert joints["shoulder"].type == "continuous"
    assert joints[contract.PAYLOAD_JOINT].type == "fixed"
    links = {link.name: link for link in robot.robot.links}
    assert set(links) == {contract.WORLD_FRAME, *contract.LINK_FRAMES, contract.PAYLOAD_FRAME}
    for i, name in enumerate(contract.LINK_FRAMES):
        inertial = links[name].inertial
        m, length = ARM.link_masses[i], ARM.link_lengths[i]
        assert inertial.mass == m
        np.testing.assert_allclose(inertial.origin[:3, 3], frames.to_world(0.0, -0.5 * length))
        # m l^2 / 12 about the joint axis (and across the rod)
        np.testing.assert_allclose(inertial.inertia[1, 1], m * length ** 2 / 12, rtol=1e-15)
        np.testing.assert_allclose(inertial.inertia[0, 0], m * length ** 2 / 12, rtol=1e-15)
    assert links[contract.PAYLOAD_FRAME].inertial.mass == 3.25
    np.testing.assert_array_equal(links[contract.PAYLOAD_FRAME].inertial.inertia, np.zeros((3, 3)))
    assert robot.base_link == contract.WORLD_FRAME
    # its forward kinematics too: the tip is the core's, mapped
    for q, _, _ in states(20, seed=5):
        robot.update_cfg(dict(zip(ARM.joint_names, q, strict=True)))
        tip = robot.get_transform(contract.PAYLOAD_FRAME, contract.WORLD_FRAME)[:3, 3]
        np.testing.assert_allclose(tip, frames.to_world(*joint_points(ARM.packed(), q)[4:]),
                                   atol=1e-12)


def test_committed_file_is_the_generators_output() -> None:
    """urdf/weightlifter.urdf (installed to share/weightlift_ros/urdf) is regenerated by
    ``weightlift urdf --out urdf/weightlifter.urdf``; this fails when the config changed and it
    was not."""
    committed = (REPO / "urdf" / "weightlifter.urdf").read_text()
    assert committed == robot_description(World.load(), 0.0)


def test_cli_writes_and_prints_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "a.urdf"
    assert cli.main(["urdf", "--payload", "1.75", "--out", str(out)]) == 0
    assert out.read_text() == robot_description(WORLD, 1.75)
    assert cli.main(["urdf"]) == 0
    assert capsys.readouterr().out == robot_description(WORLD, 0.0)
    ET.fromstring(out.read_text())


@pytest.mark.parametrize("value", ["-1", "nan", "101", "heavy"])
def test_cli_bad_payload_is_one_line(value: str, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "a.urdf"
    with pytest.raises(SystemExit) as e:
        cli.main(["urdf", "--payload", value, "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--payload" in err[0], err
    assert not out.exists()


def test_a_zero_link_radius_is_refused() -> None:
    from dataclasses import replace

    world = replace(WORLD, arena=replace(WORLD.arena, link_radius=0.0))
    with pytest.raises(ConfigError, match=r"arena\.link_radius"):
        robot_description(world)
    with pytest.raises(ValueError, match="payload"):
        robot_description(WORLD, -0.5)
