"""The weightlifting task as Gymnasium environments (the optional extra ``pip install .[rl]``).

Importing this subpackage registers:

- ``weightlift_ros/Torque-v0``: torques in, one 1 ms plant step per step (envs/torque.py); its
  ``vector_entry_point`` is the compiled batch form (envs/vector.py), so
  ``gymnasium.make_vec("weightlift_ros/Torque-v0", num_envs=64)`` steps 64 trials in one loop;
- ``weightlift_ros/MotorProgram-v0``: the 26 program parameters in, one whole trial per step
  (envs/program.py); ``weightlift_ros/MotorProgramDelta-v0``: the same with the action a delta
  to the base program.

The core never imports this subpackage, so ``import weightlift_ros`` works without gymnasium.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as e:        # pragma: no cover - depends on the installed extras
    raise ImportError("weightlift_ros.envs needs gymnasium: pip install .[rl] "
                      "(or pip install gymnasium)") from e

TORQUE_ID = "weightlift_ros/Torque-v0"
PROGRAM_ID = "weightlift_ros/MotorProgram-v0"
PROGRAM_DELTA_ID = "weightlift_ros/MotorProgramDelta-v0"


def _register() -> None:
    registered = gymnasium.registry
    if TORQUE_ID not in registered:
        # no TimeLimit wrapper: the env truncates itself at the task's max_duration
        gymnasium.register(id=TORQUE_ID, entry_point="weightlift_ros.envs.torque:TorqueEnv",
                           vector_entry_point="weightlift_ros.envs.vector:TorqueVectorEnv")
    if PROGRAM_ID not in registered:
        gymnasium.register(id=PROGRAM_ID, entry_point="weightlift_ros.envs.program:MotorProgramEnv")
    if PROGRAM_DELTA_ID not in registered:
        gymnasium.register(id=PROGRAM_DELTA_ID,
                           entry_point="weightlift_ros.envs.program:MotorProgramEnv",
                           kwargs={"delta": True})


_register()
