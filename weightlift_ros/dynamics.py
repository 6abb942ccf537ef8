"""The stable public entry point ``weightlift_ros.dynamics.forward_dynamics(q, qd, tau, payload)``
(SPEC §1), checked against independent libraries; the dynamics live in
:mod:`weightlift_ros.sim.dynamics`."""

from weightlift_ros.sim.dynamics import energy, euler_step, forward_dynamics, inverse_dynamics

__all__ = ["energy", "euler_step", "forward_dynamics", "inverse_dynamics"]
