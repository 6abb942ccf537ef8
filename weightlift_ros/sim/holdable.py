"""A way home through the postures in which the arm can be held still: for a heavy arm whose
own path back cannot be retraced within the torque limit (:mod:`weightlift_ros.sim.retrace`).

Why not the trial's path at the trial's pace: the frictionless arm's reversed motion takes the
torques the trial took, but a trial that lifted a heavy payload took the full limit for most of
its way (the PD's torque saturated over 60 ms windows; the reversed motion's smoothed
feed-forward reaches 54-59 Nm from 1.5 kg up, and more than 45 Nm for 53-87 % of its time at
every uniform time scale tried, 0.5-2x), which leaves nothing for the feedback that keeps the
arm on it. Slower, on the path's own lines, holding the arm where the trial swung through takes
more than the limit. So for those ends the way is planned afresh, in the arena's geometry and
the arm's statics: a grid over joint space (shoulder across the way from the arm to the start,
elbow and wrist over their range), a node only where holding the arm still takes at most
``hold`` Nm for the payload and every obstacle, the support and link 1 are cleared by the
margin, the shortest chain of neighbouring nodes (Dijkstra), then the longest straight lines
along it that keep the margin and the hold bound along their whole length (the same checks as
every other line of the retrace). A heavy arm then comes down folded, its load kept over the
shoulder, moved slowly enough that the rest of the limit accelerates and corrects it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_G, P_QLIM
from weightlift_ros.sim.dynamics import bias_torques
from weightlift_ros.sim.geometry import clearance_at, link_sincos

# rad between grid nodes, every joint; the shoulder's grid reaches this far past the arm and the
# start; the extra clearance a node keeps so that the lines between neighbours keep the margin
GRID_STEP = 0.1
GRID_PAST = 0.6
NODE_CLEARANCE = 0.05
# Nm below ``hold`` a node keeps (the lines between nodes pass between them)
NODE_HOLD = 0.5


@leaf
def holdable_nodes(model: FloatArray, arena: FloatArray, q1s: FloatArray, q2s: FloatArray,
                   q3s: FloatArray, payload: float, margin: float, hold: float,
                   ok: np.ndarray, scratch: FloatArray) -> None:
    """ok[i, j, k]: holding the arm still at (q1s[i], q2s[j], q3s[k]) takes at most ``hold`` Nm
    on every joint, and its clearance is at least ``margin``."""
    for i in range(len(q1s)):
        for j in range(len(q2s)):
            for k in range(len(q3s)):
                scratch[0] = q1s[i]
                scratch[1] = q2s[j]
                scratch[2] = q3s[k]
                s1, c1, s2, c2, s3, c3 = link_sincos(scratch)
                g1, g2, g3 = bias_torques(model, s1, c1, s2, c2, s3, c3, 0.0, 0.0, 0.0,
                                          model[P_G], payload)
                ok[i, j, k] = (max(abs(g1), max(abs(g2), abs(g3))) <= hold
                               and clearance_at(model, arena, scratch) >= margin)


def _axis(lo: float, hi: float) -> FloatArray:
    """Grid values k * GRID_STEP within [lo, hi] (0 is one: the start is a node)."""
    ks = np.arange(math.ceil(lo / GRID_STEP), math.floor(hi / GRID_STEP) + 1, dtype=np.float64)
    return np.asarray(ks * GRID_STEP, dtype=np.float64)


def holdable_way(model: FloatArray, arena: FloatArray, q: FloatArray, start: FloatArray,
                 margin: float, payload: float, hold: float,
                 fits: Callable[[FloatArray, FloatArray], float]) -> list[FloatArray] | None:
    """Waypoints from q to ``start`` through postures holdable within ``hold`` Nm (module
    docstring), each line accepted by ``fits(a, b) >= margin`` (the retrace's own check), or
    None when the grid has no such way. ``start`` must be a grid node's shoulder angle apart from
    the grid (the task's start is straight down: 0)."""
    lim = float(model[P_QLIM]) - 0.02
    q1s = _axis(min(q[0], start[0]) - GRID_PAST, max(q[0], start[0]) + GRID_PAST)
    q2s = q3s = _axis(-lim, lim)
    ok = np.zeros((len(q1s), len(q2s), len(q3s)), dtype=np.bool_)
    holdable_nodes(model, arena, q1s, q2s, q3s, payload, margin + NODE_CLEARANCE,
                   hold - NODE_HOLD, ok, np.zeros(3))
    shape = ok.shape
    index = np.arange(ok.size).reshape(shape)
    rows, cols, weights = [], [], []
    # the 13 of the 26 neighbour offsets that point forward: every edge once, undirected
    for d in itertools.product((-1, 0, 1), repeat=3):
        if d <= (0, 0, 0):
            continue
        a = tuple(slice(max(0, -x), n - max(0, x)) for x, n in zip(d, shape, strict=True))
        b = tuple(slice(max(0, x), n - max(0, -x)) for x, n in zip(d, shape, strict=True))
        both = ok[a] & ok[b]
        rows.append(index[a][both])
        cols.append(index[b][both])
        weights.append(np.full(int(both.sum()), GRID_STEP * math.sqrt(sum(x * x for x in d))))
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(ok.size, ok.size)).tocsr()
    home = tuple(int(np.argmin(np.abs(axis - s))) for axis, s in zip((q1s, q2s, q3s), start,
                                                                       strict=True))
    if not ok[home]:
        return None
    dist, pred = dijkstra(graph, directed=False, indices=int(index[home]),
                          return_predecessors=True)
    nodes = np.stack(np.meshgrid(q1s, q2s, q3s, indexing="ij"), -1).reshape(-1, 3)
    # the way on: from q straight to a reachable node near it, the nearest that a line fits
    near = np.flatnonzero(np.isfinite(dist))
    near = near[np.argsort(np.max(np.abs(nodes[near] - q), axis=1))][:40]
    entry = next((int(n) for n in near if fits(q, nodes[n]) >= margin), None)
    if entry is None:
        return None
    chain = [entry]
    while chain[-1] != index[home]:
        chain.append(int(pred[chain[-1]]))
    pts = [q, *nodes[chain], start]
    # the longest lines along the chain that fit (by halving, the next point the fallback)
    ways = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        lo, hi = i + 1, len(pts) - 1
        if fits(pts[i], pts[hi]) >= margin:
            lo = hi
        else:
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if fits(pts[i], pts[mid]) >= margin:
                    lo = mid
                else:
                    hi = mid
            if fits(pts[i], pts[lo]) < margin:
                return None
        ways.append(pts[lo])
        i = lo
    return ways


def unholdable_note(model: FloatArray, q: FloatArray, payload: float, hold: float) -> str:
    """Why :func:`holdable_way` found no way from q, as a clause for the reset's one line."""
    wrist = abs(bias_torques(model, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, model[P_G],
                             payload)[2])
    phi3 = float(q[0] + q[1] + q[2])
    why = f"nor is there a way through postures holdable within {hold:.0f} Nm"
    if math.cos(phi3) < 0.0 and wrist > hold - NODE_HOLD:
        # link 3 points up and must come down past level, where the wrist alone holds the rest
        why += (f" (link 3 points up, and holding it level takes {wrist:.0f} Nm at the wrist "
                f"with {payload:g} kg)")
    return why
