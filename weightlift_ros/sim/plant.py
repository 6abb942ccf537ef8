"""The arm as its driver sees it: true state, applied torque, events and the protective stop.

This is the simulator node's whole physics, and the in-process trial's: one object, so that the
ROS graph in lockstep and the in-process evaluation step through the same arithmetic.
"""

from __future__ import annotations

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import PAYLOAD_RANGE, FloatArray, outside
from weightlift_ros.model.world import World
from weightlift_ros.sim.dynamics import step_inplace
from weightlift_ros.sim.events import EVENT_NONE, event_name
from weightlift_ros.sim.geometry import step_event
from weightlift_ros.sim.noise import NoiseStream, SensorNoise


@leaf
def saturate(tau: FloatArray, limit: float, out: FloatArray) -> None:
    out[0] = min(limit, max(-limit, tau[0]))
    out[1] = min(limit, max(-limit, tau[1]))
    out[2] = min(limit, max(-limit, tau[2]))


def checked_payload(payload: float) -> float:
    lo, hi = PAYLOAD_RANGE
    if not (np.isfinite(payload) and lo <= payload <= hi):
        raise ValueError(outside("payload_mass", payload, lo, hi, "kg"))
    return float(payload)


class Plant:
    physics = "core"        # which arithmetic steps it (the driver's diagnostics say it)

    def __init__(self, world: World, payload: float, noise: SensorNoise | None = None,
                 events: bool = True) -> None:
        self.world = world
        self._payload = checked_payload(payload)
        self.noise = noise if noise is not None and noise.enabled else None
        # False: a bare arm (docs/interfaces.md, "A bare arm"), which has no contact test and no
        # protective stop - whoever watches its joint states judges the events.
        self.events = events
        self._model = world.arm.packed()
        self._arena = world.arena.packed()
        self._integrator = world.arm.integrator_code
        # dt / arm.substeps: one step of the controller and the integrator (docs/model.md)
        self._dt = world.arm.step
        self.step_ns = world.arm.step_ns
        self._scratch = np.zeros(3)
        self._q_prev = np.zeros(3)
        self.reset()

    @property
    def payload(self) -> float:
        """kg held at the tip; changed only by :meth:`mount`."""
        return self._payload

    def mount(self, payload: float) -> None:
        """Hold ``payload`` from the next step on, the arm's state kept (a bare arm's payload
        changes when it is mounted, not at a reset: docs/interfaces.md, "A bare arm")."""
        self._payload = checked_payload(payload)

    def reset(self) -> None:
        self.q = np.array(self.world.task.start, dtype=np.float64)
        self.qd = np.zeros(3)
        self.applied = np.zeros(3)       # torque applied over the last step
        self.k = 0                       # steps since the reset
        self.stop_event: str | None = None
        self._noise = NoiseStream(self.noise) if self.noise is not None else None

    def set_state(self, q: FloatArray, qd: FloatArray) -> None:
        """Put the arm at (q, qd) now (a trial that starts where a homing move left the arm)."""
        self.q[:], self.qd[:] = q, qd

    def measured(self) -> tuple[FloatArray, FloatArray]:
        """What the joint encoders report for the current step (a copy)."""
        if self._noise is None:
            return self.q.copy(), self.qd.copy()
        z = self._noise.sample(self.k)
        return self.q + z[:3], self.qd + z[3:]

    def apply(self, tau: FloatArray) -> str | None:
        """Hold ``tau`` (saturated at the arm's limit; zero under a protective stop) for one step.
        Returns the event of this step - a contact or a joint limit - which latches the stop."""
        if self.stop_event is None:
            saturate(tau, self.world.arm.torque_limit, self.applied)
        else:
            self.applied[:] = 0.0
        self._q_prev[:] = self.q
        step_inplace(self._model, self._integrator, self._dt, self.q, self.qd, self.applied,
                     self._payload)
        self.k += 1
        if self.stop_event is not None or not self.events:
            return None
        code = step_event(self._model, self._arena, self._q_prev, self.q, self._scratch)
        if code == EVENT_NONE:
            return None
        self.stop_event = event_name(code, self.world.arena.names)
        return self.stop_event
