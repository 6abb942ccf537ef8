"""The arm on MuJoCo behind the interface of :class:`weightlift_ros.sim.plant.Plant` (true state,
applied torque, events, the protective stop, measured state with the same sensor noise), so the
driver node and the in-process trial run it unchanged.

The model is the robot description (:func:`weightlift_ros.rosio.urdf.robot_description`, the one
generator) loaded by MuJoCo's URDF importer, plus what the URDF does not carry:

- collision geometry as the core has it (SPEC §2): each link a capsule of ``arena.link_radius``
  along its rod; each obstacle rectangle a box in the arm's x–z plane (``rosio/frames``), deep in
  y so the planar capsules meet it exactly where the core's capsule meets the rectangle. The box
  is given as the convex mesh of its 8 corners, which MuJoCo collides by its general convex
  (GJK/EPA) path: its dedicated capsule–box test (MuJoCo 4.0.1) reports no contact when the
  capsule's axis passes right through the box (82 of 3000 random configurations of this arena,
  all of them crossings; test/test_mujoco_plant.py checks the mesh against the core's geometry);
- self-contact between links 1 and 3 only: MuJoCo never collides a body with its parent, which
  leaves link 1–link 3 as the one pair, as in the core; ``arena.self_contact: false`` excludes it;
- gravity along the core's -y, and the time step ``arm.dt / arm.substeps``.

The elbow's and wrist's ±``arm.joint_limit_deg`` are MuJoCo joint limits (from the URDF's
revolute ``<limit>``): a constraint force, not an event. ±``arm.torque_limit`` saturation and the
protective stop are the core's (they are the driver's, not the arm's physics).

Integrator: MuJoCo's ``Euler`` - semi-implicit (velocity first, then position with the new
velocity). It is MuJoCo's default; the torques come from an outside controller through
``qfrc_applied`` and the model has no damping or actuators, so ``implicit``/``implicitfast``
(which differ from Euler only in how they treat velocity-dependent forces *inside* the model) would
compute the same step; and only Euler (and the implicit ones) can be split into
``mj_step1``/``mj_step2``, which lets the collision pass of the new state serve both its event and
the next step. RK4 would be more accurate but cannot be split and costs four evaluations.

Events come from MuJoCo's own detection at each new state: an active joint-limit constraint is
``joint_limit``; a contact (distance <= 0) is ``contact:<obstacle>`` or ``contact:self``; limit
first, then obstacles in arena order, then self-contact - the core's order of precedence. Unlike
the core, MuJoCo checks configurations, not swept motion between them (docs/results.md, transfer).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import mujoco
import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.frames import to_world
from weightlift_ros.rosio.urdf import robot_description
from weightlift_ros.sim.events import (
    EVENT_FIRST_OBSTACLE,
    EVENT_JOINT_LIMIT,
    EVENT_NONE,
    EVENT_SELF_CONTACT,
    event_name,
)
from weightlift_ros.sim.geometry import joint_points, step_event
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant, saturate

# An obstacle's half-depth across the plane (m): any value above the capsules' radius makes the
# box's section in the plane the rectangle; 1 m keeps it plainly a wall.
OBSTACLE_HALF_DEPTH = 1.0
INTEGRATOR = mujoco.mjtIntegrator.mjINT_EULER
PHYSICS = "mujoco"


def arm_spec(world: World, payload: float) -> Any:
    """The MuJoCo spec (``mujoco.MjSpec``) of the arm of ``world`` holding ``payload`` kg in its
    arena (module docstring)."""
    arm, arena = world.arm, world.arena
    spec = mujoco.MjSpec.from_string(robot_description(world, payload))
    spec.modelname = contract.ROBOT_NAME
    spec.option.timestep = arm.step
    spec.option.integrator = INTEGRATOR
    spec.option.gravity = np.array(to_world(0.0, -arm.gravity))
    r = arena.link_radius
    x1, y1, x2, y2, x3, y3 = joint_points(arm.packed(), np.zeros(3))
    rest = [np.array(to_world(x, y)) for x, y in ((0.0, 0.0), (x1, y1), (x2, y2), (x3, y3))]
    for i, link in enumerate(contract.LINK_FRAMES):
        # a link's frame is at its proximal joint, turned by zero at rest (rosio/urdf.py)
        rod = rest[i + 1] - rest[i]
        spec.body(link).add_geom(name=link, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                                 fromto=[0.0, 0.0, 0.0, *rod], size=[r, 0.0, 0.0])
    for name, (xa, xb, ya, yb) in zip(arena.names, arena.rects, strict=True):
        # a box as the convex mesh of its corners (module docstring: MuJoCo's box collider)
        half = np.array([0.5 * (xb - xa), OBSTACLE_HALF_DEPTH, 0.5 * (yb - ya)])
        corners = [half * (sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
        spec.add_mesh(name=name, uservert=np.ravel(corners))
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                                pos=np.array(to_world(0.5 * (xa + xb), 0.5 * (ya + yb))))
    if not arena.self_contact:
        spec.add_exclude(bodyname1=contract.LINK_FRAMES[0], bodyname2=contract.LINK_FRAMES[2])
    return spec


@lru_cache(maxsize=64)
def compiled(world: World, payload: float, contacts: bool = True) -> Any:
    """The compiled ``mujoco.MjModel`` (cached: a reset recompiles nothing it has seen)."""
    model = arm_spec(world, payload).compile()
    if not contacts:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model


def geom_codes(model: Any, arena_names: tuple[str, ...]) -> np.ndarray:
    """Per geom of ``model``: its obstacle's event code, or EVENT_NONE for a link."""
    code = np.full(model.ngeom, EVENT_NONE, dtype=np.int64)
    for j, name in enumerate(arena_names):
        code[model.geom(name).id] = EVENT_FIRST_OBSTACLE + j
    return code


_LIMIT = mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT


def event_of(data: Any, geom_code: np.ndarray) -> int:
    """The event code of the state in ``data`` after MuJoCo's collision and constraint pass
    (``mj_step1`` or ``mj_forward``): an active joint limit, else the first obstacle touched in
    arena order, else self-contact, else EVENT_NONE (module docstring)."""
    if data.nefc == 0:                   # no active constraint: no limit, no contact
        return EVENT_NONE
    if np.any(data.efc_type[:data.nefc] == _LIMIT):
        return EVENT_JOINT_LIMIT
    best = EVENT_NONE
    for c in data.contact[:data.ncon]:
        if c.dist > 0.0:
            continue
        code = int(max(geom_code[c.geom[0]], geom_code[c.geom[1]])) or EVENT_SELF_CONTACT
        if best == EVENT_NONE or (code != EVENT_SELF_CONTACT
                                  and (best == EVENT_SELF_CONTACT or code < best)):
            best = code
    return best


class MujocoPlant(Plant):
    """:class:`Plant` on MuJoCo. ``contacts=False`` disables MuJoCo's collision detection (and
    with it every contact event; the joint limits stay), for attributing the transfer gap.
    ``events=False``: a bare arm - MuJoCo's contacts and limits still act as forces, but nothing
    is reported and no protective stop latches (whoever watches the joint states judges)."""

    physics = PHYSICS

    def __init__(self, world: World, payload: float, noise: SensorNoise | None = None,
                 contacts: bool = True, events: bool = True) -> None:
        self._contacts = contacts
        self._mj: Any = None
        super().__init__(world, payload, noise)    # validates the payload, then reset()
        self.events = events

    def _build(self) -> None:
        m = compiled(self.world, self.payload, self._contacts)
        self._mj = m
        self._data = mujoco.MjData(m)
        names = self.world.arm.joint_names
        self._qadr = np.array([int(m.joint(n).qposadr[0]) for n in names])
        self._vadr = np.array([int(m.joint(n).dofadr[0]) for n in names])
        self._geom_code = geom_codes(m, self.world.arena.names)

    def reset(self) -> None:
        super().reset()
        if self._mj is None:
            self._build()
        d = self._data
        mujoco.mj_resetData(self._mj, d)
        d.qpos[self._qadr] = self.q
        d.qvel[self._vadr] = 0.0
        mujoco.mj_step1(self._mj, d)         # positions and collisions of the start posture

    def mount(self, payload: float) -> None:
        # The payload is in the compiled model (the tip body's mass and inertia): a new one is
        # the model compiled for it, the state carried over.
        super().mount(payload)
        self._build()
        self.set_state(self.q.copy(), self.qd.copy())

    def set_state(self, q: FloatArray, qd: FloatArray) -> None:
        super().set_state(q, qd)
        d = self._data
        d.qpos[self._qadr] = self.q
        d.qvel[self._vadr] = self.qd
        mujoco.mj_step1(self._mj, d)         # positions and collisions of that state

    def apply(self, tau: FloatArray) -> str | None:
        if self.stop_event is None:
            saturate(tau, self.world.arm.torque_limit, self.applied)
        else:
            self.applied[:] = 0.0
        d = self._data
        d.qfrc_applied[self._vadr] = self.applied
        mujoco.mj_step2(self._mj, d)
        mujoco.mj_step1(self._mj, d)         # the new state's collisions: its event, next step's
        self.q[:] = d.qpos[self._qadr]
        self.qd[:] = d.qvel[self._vadr]
        self.k += 1
        if self.stop_event is not None or not self.events:
            return None
        code = event_of(self._data, self._geom_code)
        if code == EVENT_NONE:
            return None
        self.stop_event = event_name(code, self.world.arena.names)
        return self.stop_event


class AdaptedMujocoPlant(MujocoPlant):
    """MuJoCo's bare arm as ``driver_adapter`` makes it whole: the in-process twin of a trial
    over ``weightlift graph --bare --driver mujoco``. MuJoCo's contacts and limits act as forces;
    the events are the adapter's - each state judged against the one before by the core's rule
    (``sim.geometry.step_event``, swept motion), not MuJoCo's detection - and no protective stop
    takes the torque off (the learner stops the controller; the trial is decided by then)."""

    def __init__(self, world: World, payload: float, noise: SensorNoise | None = None) -> None:
        super().__init__(world, payload, noise, events=False)
        self.judged: str | None = None

    def reset(self) -> None:
        super().reset()
        self.judged = None

    def apply(self, tau: FloatArray) -> str | None:
        self._q_prev[:] = self.q
        super().apply(tau)
        if self.judged is not None:
            return None
        code = step_event(self._model, self._arena, self._q_prev, self.q, self._scratch)
        if code == EVENT_NONE:
            return None
        self.judged = event_name(code, self.world.arena.names)
        return self.judged
