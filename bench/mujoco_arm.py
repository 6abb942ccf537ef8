"""The weightlifter as a MuJoCo model (MJCF built from config/arm.yaml), for the speed benchmark.

Same arm as the core: three uniform rods (centre of mass at mid-length, inertia m l^2 / 12 about
it), a point-mass payload at the tip of link 3, gravity along -z, time step dt, MuJoCo's Euler
integrator. The plane of motion is MuJoCo's x-z plane (z up); every hinge turns about -y, so a
link at angle phi points along (sin phi, -cos phi) as in SPEC §1 and joint angles are the same
numbers. Contacts are disabled: the benchmark times MuJoCo's bare dynamics step.

Differences that do not matter for timing but should be known: MuJoCo's "Euler" is semi-implicit
in velocity (the core's default is explicit, config/arm.yaml), and a rod needs a small positive
inertia about its own axis (1e-9 of its mass here), which a planar model never excites.
"""

from __future__ import annotations

from typing import Any

from weightlift_ros.model.world import ArmModel

_AXIAL = 1e-9       # kg m^2 per kg: inertia about a rod's own axis (must be > 0 in MuJoCo)


def _link(name: str, joint: str, length: float, mass: float, pos_z: float, inner: str) -> str:
    i = mass * length * length / 12.0
    return (f'<body name="{name}" pos="0 0 {pos_z!r}">'
            f'<joint name="{joint}" type="hinge" axis="0 -1 0"/>'
            f'<inertial pos="0 0 {-0.5 * length!r}" mass="{mass!r}" '
            f'diaginertia="{i!r} {i!r} {_AXIAL * mass!r}"/>{inner}</body>')


def mjcf(arm: ArmModel, payload: float) -> str:
    """The MJCF text of the arm carrying ``payload`` kg at the tip."""
    l1, l2, l3 = arm.link_lengths
    m1, m2, m3 = arm.link_masses
    n1, n2, n3 = arm.joint_names
    tip = ""
    if payload > 0.0:
        # a point mass: no rotational inertia (MuJoCo accepts zero on a body without joints)
        tip = (f'<body name="payload" pos="0 0 {-l3!r}"><inertial pos="0 0 0" mass="{payload!r}" '
               f'diaginertia="0 0 0"/></body>')
    chain = _link("link1", n1, l1, m1, 0.0,
                  _link("link2", n2, l2, m2, -l1, _link("link3", n3, l3, m3, -l2, tip)))
    return (f'<mujoco model="weightlifter"><option timestep="{arm.dt!r}" integrator="Euler" '
            f'gravity="0 0 {-arm.gravity!r}"><flag contact="disable"/></option>'
            f'<worldbody>{chain}</worldbody></mujoco>')


def model(arm: ArmModel, payload: float) -> Any:
    import mujoco

    return mujoco.MjModel.from_xml_string(mjcf(arm, payload))
