"""The arm on MuJoCo: a second plant behind the driver's interface, built from the generated URDF
(rosio/urdf.py) and the arena. A layer above ``rosio`` because the model is the robot
description; below ``experiments`` and ``nodes``, which run it."""
