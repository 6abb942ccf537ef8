"""``render_mode="rgb_array"``: the arm over its arena, drawn with matplotlib's Agg canvas (no
display). The arena is drawn by the experiments' own :func:`~weightlift_ros.experiments.plots.arena_axes`
and the links by :func:`~weightlift_ros.sim.geometry.link_polyline`, the figures' geometry."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from weightlift_ros.experiments.plots import arena_axes
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.sim.geometry import link_polyline

SIZE_PX = 400


class ArenaRenderer:
    """One figure per env, reused: each frame only moves the arm's line."""

    def __init__(self, world: World, size_px: int = SIZE_PX) -> None:
        self._model = world.arm.packed()
        # a Figure without pyplot: nothing is registered globally, so envs never leak figures
        self._fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)
        self._canvas = FigureCanvasAgg(self._fig)
        ax = self._fig.add_subplot(1, 1, 1)
        arena_axes(ax, world)
        goal = link_polyline(self._model, np.asarray(world.task.goal, dtype=np.float64))
        ax.plot(goal[:, 0], goal[:, 1], "--", color="tab:green", lw=1.0, label="goal")
        (self._arm,) = ax.plot([], [], "-o", color="tab:blue", lw=3.0, ms=4)
        # a full-length title before the layout, so that it keeps room for the live one
        self._label = ax.set_title("t = 0.000 s, payload 0 kg")
        self._fig.tight_layout()

    def draw(self, q: FloatArray, t: float, payload: float) -> Any:
        pts = link_polyline(self._model, q)
        self._arm.set_data(pts[:, 0], pts[:, 1])
        self._label.set_text(f"t = {t:.3f} s, payload {payload:g} kg")
        self._canvas.draw()
        return np.asarray(self._canvas.buffer_rgba())[:, :, :3].copy()

    def close(self) -> None:
        self._fig.clear()
