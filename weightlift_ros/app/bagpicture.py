"""``weightlift bags picture BAG --out PNG``: the arm drawn from a bag's own ``/tf`` and
``/tf_static`` (each pose is the TF tree a listener would resolve at that stamp), over the arena
the bag's ``/arm/markers`` carry - nothing from the arm model, so the picture shows what a viewer
opening the bag would show."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from weightlift_ros.app.args import fail
from weightlift_ros.model.units import FloatArray
from weightlift_ros.rosio import contract, tf
from weightlift_ros.rosio.bag_reader import Bag
from weightlift_ros.rosio.errors import BagError
from weightlift_ros.rosio.typestore import decode

# The arm's polyline: shoulder, elbow, wrist (each link's frame origin), tip (the payload frame).
ARM_FRAMES = (*contract.LINK_FRAMES, contract.PAYLOAD_FRAME)


@dataclass
class BagPoses:
    """The arm's points in ``world`` at each ``/tf`` stamp, and the arena's boxes."""

    stamps: list[int]
    points: FloatArray                                   # (n, 4, 3)
    arena: list[tuple[str, FloatArray, FloatArray]]      # name, centre, size (world)
    payload: float | None


def poses_from_bag(path: str | Path) -> BagPoses:
    bag = Bag.open(path)
    bag.check()
    for topic in (contract.TF, contract.TF_STATIC):
        if topic not in bag.topics:
            raise BagError(f"{bag.path}: no {topic} recorded (a bag without the scene)")
    static: dict[str, tf.Transform] = {}
    stamps: list[int] = []
    points: list[list[tuple[float, float, float]]] = []
    arena: list[tuple[str, FloatArray, FloatArray]] = []
    for m in bag.messages((contract.TF_STATIC, contract.TF, contract.MARKERS)):
        if m.topic == contract.TF_STATIC:
            static.update({t.child: t for _, t in tf.read_tf(m.data)})
        elif m.topic == contract.TF:
            moving = tf.read_tf(m.data)
            tree = tf.compose_to(contract.WORLD_FRAME, {**static, **{t.child: t for _, t in moving}})
            missing = [f for f in ARM_FRAMES if f not in tree]
            if missing:
                raise BagError(f"{bag.path}: /tf at {moving[0][0] if moving else '?'} ns does not "
                               f"reach {', '.join(missing)} from {contract.WORLD_FRAME}")
            stamps.append(moving[0][0])
            points.append([tree[f].translation for f in ARM_FRAMES])
        elif not arena:
            for mk in decode(contract.TOPICS[contract.MARKERS].msgtype, m.data).markers:
                if mk.ns == "arena":
                    p, s = mk.pose.position, mk.scale
                    arena.append((mk.text, np.array([p.x, p.y, p.z]), np.array([s.x, s.y, s.z])))
    if not stamps:
        raise BagError(f"{bag.path}: no /tf message")
    payload = contract.BagInfo.from_custom_data(bag.custom_data).payload
    return BagPoses(stamps, np.array(points), arena, payload)


def draw(poses: BagPoses, out: Path, n_poses: int, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    for name, c, s in poses.arena:
        ax.add_patch(Rectangle((c[0] - s[0] / 2, c[2] - s[2] / 2), s[0], s[2], color="0.6", alpha=0.8))
        ax.text(c[0], c[2], name, ha="center", va="center", fontsize=7)
    n = len(poses.stamps)
    picks = sorted({round(i * (n - 1) / max(n_poses - 1, 1)) for i in range(n_poses)})
    t0 = poses.stamps[0]
    cmap = plt.get_cmap("viridis")
    for k, i in enumerate(picks):
        p = poses.points[i]
        colour = cmap(k / max(len(picks) - 1, 1))
        ax.plot(p[:, 0], p[:, 2], "-o", color=colour, lw=3 if i == picks[-1] else 1.5, ms=3,
                label=f"t = {(poses.stamps[i] - t0) * 1e-9:.2f} s")
        ax.plot(p[3, 0], p[3, 2], "o", color=colour, ms=9 if poses.payload else 5)
    tips = poses.points[:, 3]
    ax.plot(tips[:, 0], tips[:, 2], ":", color="0.3", lw=0.8, label="tip (every /tf)")
    ax.set_aspect("equal")
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world z (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def cmd_picture(args: argparse.Namespace, paths: list[str]) -> int:
    if len(paths) != 1:
        fail("bags picture: expected one BAG")
    try:
        poses = poses_from_bag(paths[0])
    except BagError as e:
        fail(f"BAG: {e}")
    out = Path(args.out)
    kg = f", {poses.payload:g} kg" if poses.payload is not None else ""
    try:
        draw(poses, out, args.poses, f"{Path(paths[0]).name}{kg}: the arm from the bag's /tf "
             f"({len(poses.stamps)} transforms), arena from /arm/markers")
    except OSError as e:
        fail(f"--out: cannot write {out} ({e.strerror})")
    print(f"{out}: {min(args.poses, len(poses.stamps))} poses of {len(poses.stamps)} /tf messages")
    return 0
