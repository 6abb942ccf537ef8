"""``weightlift urdf``: the robot description (:mod:`weightlift_ros.rosio.urdf`) on stdout or in a
file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from weightlift_ros.app.args import payload_arg, world_from
from weightlift_ros.model.units import PAYLOAD_RANGE
from weightlift_ros.rosio.urdf import robot_description


def cmd_urdf(args: argparse.Namespace) -> int:
    text = robot_description(world_from(args), args.payload)
    if args.out is None:
        print(text, end="")
    else:
        Path(args.out).write_text(text)
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("urdf", help="print the arm's URDF, generated from the arm and arena files")
    p.add_argument("--payload", type=payload_arg, default=0.0,
                   help=f"mass of the payload link at the tip, kg in [{PAYLOAD_RANGE[0]:g}, "
                        f"{PAYLOAD_RANGE[1]:g}] (default 0)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write the URDF to FILE instead of standard output")
    p.add_argument("--arm", default="arm.yaml",
                   help="arm/task parameter file (default: config/arm.yaml)")
    p.add_argument("--arena", default="arena.yaml",
                   help="arena parameter file, for the links' radius (default: config/arena.yaml)")
    p.set_defaults(func=cmd_urdf, no_obstacles=False)
