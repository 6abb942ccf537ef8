"""The experiments' figures (matplotlib, Agg backend: files only, no display)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.sim.geometry import link_polyline

matplotlib.use("Agg")

_COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]
FILMSTRIP_FRAMES = 8        # poses in a filmstrip of a whole lift


def _save(fig: Any, path: str | Path) -> Path:
    p = Path(path)
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return p


def config_space(panels: Sequence[tuple[str, FloatArray]], marks: Mapping[str, Sequence[float]],
                 path: str | Path, extra_marks: Sequence[Mapping[str, Sequence[float]]] | None = None
                 ) -> Path:
    """Configuration-space trajectories (degrees), one 3-D panel each, start/via/goal marked.
    ``marks``: label -> (q1, q2, q3) deg shared by all panels; ``extra_marks[i]`` per panel."""
    n = len(panels)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig = plt.figure(figsize=(5.2 * cols, 4.6 * rows))
    # one box for every panel (paths and marks), so that the panels compare at a glance
    every = np.vstack([q for _, q in panels] + [np.asarray(m, dtype=float)[None, :]
                                                 for m in marks.values()]
                      + [np.asarray(m, dtype=float)[None, :] for e in (extra_marks or ())
                         for m in e.values()])
    lo, hi = every.min(axis=0), every.max(axis=0)
    pad = 0.05 * (hi - lo) + 1.0
    for i, (title, q) in enumerate(panels):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        ax.plot(q[:, 0], q[:, 1], q[:, 2], lw=1.4, color=_COLORS[0])
        allmarks = dict(marks)
        if extra_marks is not None and i < len(extra_marks):
            allmarks.update(extra_marks[i])
        for label, m in allmarks.items():
            ax.scatter([m[0]], [m[1]], [m[2]], color="k", s=18)
            ax.text(m[0], m[1], m[2], f" {label}", fontsize=10, weight="bold")
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.set_zlim(lo[2] - pad[2], hi[2] + pad[2])
        ax.set_xlabel("q1 (deg)")
        ax.set_ylabel("q2 (deg)")
        ax.set_zlabel("q3 (deg)")
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def curves(x: FloatArray, series: Mapping[str, tuple[FloatArray, FloatArray]],
           significant: Mapping[str, FloatArray] | None, path: str | Path, ylabel: str,
           title: str, xlabel: str = "trial", vlines: Mapping[str, float] | None = None) -> Path:
    """Mean curves with a +-1 s.e.m. band; where ``significant[label]`` is true the marker is
    solid, elsewhere open; ``vlines[label]`` draws a dotted line in the label's colour there."""
    fig, ax = plt.subplots(figsize=(8, 4.8))
    for i, (label, (mean, sem)) in enumerate(series.items()):
        c = _COLORS[i % len(_COLORS)]
        ax.plot(x, mean, color=c, lw=1.2, label=label)
        ax.fill_between(x, mean - sem, mean + sem, color=c, alpha=0.15, lw=0)
        if significant is not None and label in significant:
            sig = np.asarray(significant[label], dtype=bool)
            step = max(1, len(x) // 40)
            idx = np.arange(0, len(x), step)
            ax.scatter(x[idx][sig[idx]], mean[idx][sig[idx]], color=c, s=16, zorder=3)
            ax.scatter(x[idx][~sig[idx]], mean[idx][~sig[idx]], facecolors="none", edgecolors=c,
                       s=16, zorder=3)
        if vlines is not None and label in vlines:
            ax.axvline(vlines[label], color=c, ls=":", lw=1.0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def arena_axes(ax: Any, world: World) -> None:
    for name, (x0, x1, y0, y1) in zip(world.arena.names, world.arena.rects, strict=True):
        hatch = "////" if "striped" in name else None
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="0.85", edgecolor="0.3",
                               hatch=hatch, lw=1.0))
    ax.plot([0], [0], "ko", ms=4)
    ax.set_aspect("equal")
    ax.set_xlim(-3.4, 3.4)
    ax.set_ylim(-3.5, 3.4)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def strobe(world: World, frames: Sequence[tuple[float, FloatArray]], path: str | Path,
           title: str, highlight: Mapping[str, FloatArray] | None = None,
           time_labels: bool = True) -> Path:
    """The arm drawn at each (t, q) of ``frames`` over the arena, darker with time; the
    configurations in ``highlight`` (label -> q) drawn bold and labelled."""
    model = world.arm.packed()
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    arena_axes(ax, world)
    n = len(frames)
    last = np.array([np.inf, np.inf])
    for i, (t, q) in enumerate(frames):
        pts = link_polyline(model, q)
        shade = 0.85 - 0.75 * (i / max(1, n - 1))
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=str(shade), lw=2.0, ms=2.5)
        # label the time where the tip has moved on
        if time_labels and np.hypot(*(pts[-1] - last)) > 0.25:
            ax.text(pts[-1, 0], pts[-1, 1], f" {t:.1f}", fontsize=6, color="0.2")
            last = pts[-1]
    for label, q in (highlight or {}).items():
        pts = link_polyline(model, q)
        ax.plot(pts[:, 0], pts[:, 1], "-", color="tab:red", lw=2.6)
        ax.text(pts[-1, 0], pts[-1, 1], f"  {label}", color="tab:red", fontsize=11, weight="bold")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def bars(labels: Sequence[str], samples: Sequence[Sequence[float]], path: str | Path,
         ylabel: str, title: str, pvalues: Sequence[tuple[int, int, float]] = ()) -> Path:
    """Mean +- sd bars with the individual runs as dots; brackets with p-values between bars."""
    fig, ax = plt.subplots(figsize=(1.9 * len(labels) + 2.5, 4.8))
    rng = np.random.default_rng(0)
    top = 0.0
    for i, s in enumerate(samples):
        a = np.asarray(s, dtype=float)
        m, sd = (float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0) if len(a) else (0, 0)
        ax.bar(i, m, yerr=sd, color=_COLORS[i % len(_COLORS)], alpha=0.6, capsize=6, width=0.6)
        ax.scatter(i + rng.uniform(-0.18, 0.18, len(a)), a, s=9, color="k", alpha=0.6, zorder=3)
        top = max(top, float(a.max()) if len(a) else 0.0, m + sd)
    h = top * 0.06 + 0.1
    for k, (i, j, p) in enumerate(pvalues):
        y = top + h * (k + 1)
        ax.plot([i, i, j, j], [y - h * 0.3, y, y, y - h * 0.3], color="k", lw=0.8)
        ax.text(0.5 * (i + j), y, f"p = {p:.1e}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(labels)), labels, fontsize=9)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.set_ylim(0, top + h * (len(pvalues) + 1.5))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def joint_angles(t: FloatArray, q_deg: FloatArray, path: str | Path, title: str,
                 vlines: Sequence[float] = ()) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for j, name in enumerate(("q1", "q2", "q3")):
        ax.plot(t, q_deg[:, j], label=name)
    for v in vlines:
        ax.axvline(v, color="0.5", ls="--", lw=0.8)
    ax.axhline(0, color="0.7", lw=0.6)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("deg")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def torque_traces(series: Mapping[str, tuple[FloatArray, FloatArray]], path: str | Path,
                  title: str, t_max: float | None = None) -> Path:
    """Applied torque per joint against time, one line per series (label -> (t, tau (n, 3)))."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), sharey=True)
    for i, (label, (t, tau)) in enumerate(series.items()):
        keep = t <= t_max if t_max is not None else np.ones(len(t), dtype=bool)
        for j, ax in enumerate(axes):
            ax.step(t[keep], tau[keep, j], where="pre", lw=0.9, color=_COLORS[i % len(_COLORS)],
                    label=label)
    for j, (ax, name) in enumerate(zip(axes, ("shoulder", "elbow", "wrist"), strict=True)):
        ax.set_title(f"{name} torque", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        if j == 0:
            ax.set_ylabel("Nm")
    axes[-1].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def filmstrip(world: World, frames: Sequence[tuple[float, FloatArray]], path: str | Path,
              title: str, labels: Mapping[int, str] | None = None) -> Path:
    """One small arena panel per (t, q) of ``frames``, left to right; ``labels[i]`` names frame i
    (e.g. V1, V2)."""
    model = world.arm.packed()
    n = len(frames)
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.9 * cols, 3.0 * rows), squeeze=False)
    for i, ax in enumerate(axes.ravel()):
        if i >= n:
            ax.axis("off")
            continue
        t, q = frames[i]
        arena_axes(ax, world)
        pts = link_polyline(model, q)
        ax.plot(pts[:, 0], pts[:, 1], "-o", color="tab:blue", lw=2.4, ms=3)
        ax.plot(pts[-1, 0], pts[-1, 1], "s", color="k", ms=5)
        name = f"{labels[i]}: " if labels and i in labels else ""
        ax.set_title(f"{name}t = {t:.2f} s", fontsize=9,
                     weight="bold" if name else "normal")
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def learning_curves(runs: Mapping[str, tuple[FloatArray, FloatArray, FloatArray]], path: str | Path,
                    title: str) -> Path:
    """Payload and best cost (y_best of the current phase) against trial, a line per run
    (label -> (trial, payload, best_cost))."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.6), sharex=True)
    many = len(runs) > 1
    for i, (label, (trial, payload, best)) in enumerate(runs.items()):
        c = _COLORS[i % len(_COLORS)]
        a1.step(trial, payload, where="post", color=c, lw=1.0 if many else 1.4, label=label)
        a2.plot(trial, best, color=c, lw=0.8 if many else 1.1, label=label)
    a1.set_ylabel("payload (kg)")
    a2.set_ylabel("best cost of the phase (Nm*s)")
    a2.set_xlabel("trial")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    if len(runs) <= 10:
        a1.legend(fontsize=7)
    a1.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def q_and_tau(t: FloatArray, q_deg: FloatArray, tau: FloatArray, path: str | Path, title: str,
              switch_times: Sequence[float] = ()) -> Path:
    """Joint angles and applied torques against time, the switching times t1*, t2*, ... marked."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.6), sharex=True)
    for j, name in enumerate(("shoulder", "elbow", "wrist")):
        a1.plot(t, q_deg[:, j], color=_COLORS[j], lw=1.2, label=f"q{j + 1} ({name})")
        a2.step(t, tau[:, j], where="pre", color=_COLORS[j], lw=0.8, label=f"tau{j + 1}")
    for i, s in enumerate(switch_times):
        for ax in (a1, a2):
            ax.axvline(s, color="0.4", ls="--", lw=0.8)
        a1.text(s, a1.get_ylim()[1], f" t{i + 1}*", va="top", fontsize=8, color="0.3")
    a1.set_ylabel("deg")
    a2.set_ylabel("Nm")
    a2.set_xlabel("t since trial start (s)")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    a1.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def proportions(labels: Sequence[str], k: Sequence[int], n: Sequence[int], path: str | Path,
                ylabel: str, title: str) -> Path:
    """k/n per label as a point with its 95 % Wilson interval (never past 0 or 1), "k/n" beside."""
    from weightlift_ros.experiments.common import wilson

    fig, ax = plt.subplots(figsize=(1.7 * len(labels) + 2.5, 4.2))
    for i, (ki, ni) in enumerate(zip(k, n, strict=True)):
        lo, hi = wilson(ki, ni)
        p = ki / ni if ni else math.nan
        ax.errorbar([i], [p], yerr=[[p - lo], [hi - p]], fmt="o", color=_COLORS[i % len(_COLORS)],
                    capsize=6, ms=7, lw=1.6)
        ax.text(i + 0.08, p, f"{ki}/{ni}\n[{100 * lo:.1f}, {100 * hi:.1f}] %", fontsize=8,
                va="center")
    ax.set_xticks(range(len(labels)), labels, fontsize=9)
    ax.set_xlim(-0.5, len(labels) - 0.3)
    top = max(wilson(ki, ni)[1] for ki, ni in zip(k, n, strict=True))
    ax.set_ylim(0, min(1.0, top * 1.25 + 0.02))
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
