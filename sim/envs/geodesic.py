"""Shortest-path distance to a goal around disc obstacles: the unicycle's geodesic progress.

The straight-line distance to the goal has a local minimum in front of a disc that blocks the
route: a policy rewarded for reducing it stalls there, since going round first means moving away.
The length of the shortest path that keeps outside every disc has no local minimum but the goal
(along the first segment of that path it falls at rate 1), so progress measured in it rewards
going round, and it still telescopes: an episode's progress is ``D(start) - D(end)``.

Each disc's boundary is replaced by the regular polygon with ``nodes_per_disc`` corners that
circumscribes it (its edges stay outside the disc); the shortest paths run along the visibility
graph of those corners and the goal, solved once from the goal (Dijkstra). A polygon path is at
most ``1 / cos(pi / nodes_per_disc) - 1`` longer than the true one (0.05 % for 96 corners).
"""

from __future__ import annotations

import math

import numpy as np

from dobcbf._validate import check_finite_array

# Relative slack of the "segment clears the disc" test: the polygon's edges touch the disc.
_CLEAR_TOL = 1e-9


class DiscGeodesic:
    """``distance(p)``: the length of the shortest path from ``p`` to ``goal`` outside every
    disc of ``discs`` (rows ``(x, y, radius)``). A point inside a disc is first carried radially
    out to its polygon (the radial length added), so the distance is defined and continuous on
    the whole plane."""

    def __init__(self, discs, goal, nodes_per_disc: int = 96):
        self.discs = check_finite_array("discs", discs, (None, 3))
        if np.any(self.discs[:, 2] <= 0):
            raise ValueError(f"disc radii must be > 0, got {self.discs[:, 2].tolist()}")
        self.goal = check_finite_array("goal", goal, (2,))
        whole = isinstance(nodes_per_disc, int) and not isinstance(nodes_per_disc, bool)
        if not whole or nodes_per_disc < 8:
            raise ValueError(f"nodes_per_disc must be an integer >= 8, got {nodes_per_disc!r}")
        if self.inside(self.goal[None]).any():
            raise ValueError(f"the goal {self.goal.tolist()} lies inside a disc")
        self._stretch = 1.0 / math.cos(math.pi / nodes_per_disc)  # corner radius / disc radius
        angles = 2.0 * math.pi * np.arange(nodes_per_disc) / nodes_per_disc
        ring = np.column_stack([np.cos(angles), np.sin(angles)])
        corners = np.concatenate([c[:2] + self._stretch * c[2] * ring for c in self.discs], axis=0)
        corners = corners[~self.inside(corners)]  # corners inside another disc are no nodes
        self.nodes = np.vstack([self.goal[None], corners])
        self.node_distance = self._dijkstra()

    def inside(self, pts) -> np.ndarray:
        """Which points ``(N, 2)`` lie strictly inside some disc."""
        pts = np.asarray(pts, float)
        d = np.hypot(pts[:, None, 0] - self.discs[:, 0], pts[:, None, 1] - self.discs[:, 1])
        return np.any(d < self.discs[:, 2] * (1 - _CLEAR_TOL), axis=1)

    def _clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment ``a -> b`` (broadcast, ``(..., 2)``) keeps outside every disc:
        its squared distance to each centre in closed form, ``|t ab - ac|^2`` at the clipped
        projection ``t`` of ``ac`` on ``ab``."""
        abx, aby = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
        den = abx * abx + aby * aby
        clear = np.ones(den.shape, bool)
        for cx, cy, r in self.discs:
            acx, acy = cx - a[..., 0], cy - a[..., 1]
            dot = abx * acx + aby * acy
            t = np.clip(dot / np.maximum(den, 1e-300), 0.0, 1.0)
            gap2 = t * (t * den - 2.0 * dot) + (acx * acx + acy * acy)
            clear &= gap2 >= (r * (1 - _CLEAR_TOL)) ** 2
        return clear

    def _dijkstra(self) -> np.ndarray:
        n = len(self.nodes)
        length = np.linalg.norm(self.nodes[:, None] - self.nodes[None], axis=-1)
        weight = np.where(self._clear(self.nodes[:, None], self.nodes[None]), length, np.inf)
        dist = np.full(n, np.inf)
        dist[0] = 0.0
        done = np.zeros(n, bool)
        for _ in range(n):
            i = int(np.argmin(np.where(done, np.inf, dist)))
            if not np.isfinite(dist[i]):
                break  # the rest is unreachable (enclosed by overlapping discs)
            done[i] = True
            dist = np.minimum(dist, dist[i] + weight[i])
        return dist

    def distance(self, p) -> float:
        p = check_finite_array("p", p, (2,))
        extra = 0.0
        for cx, cy, r in self.discs:  # inside a disc: out radially to its polygon first
            off = p - (cx, cy)
            rad = math.hypot(*off)
            if rad < r:
                unit = off / rad if rad > 0 else np.array([1.0, 0.0])
                out = np.array([cx, cy]) + self._stretch * r * unit
                extra += float(np.linalg.norm(out - p))
                p = out
        length = np.hypot(self.nodes[:, 0] - p[0], self.nodes[:, 1] - p[1])
        via = np.where(self._clear(p, self.nodes), length + self.node_distance, np.inf)
        best = float(np.min(via))  # node 0 is the goal itself (straight line, if clear)
        if not np.isfinite(best):
            raise ValueError(f"no path from {p.tolist()} to the goal keeps outside the discs")
        return best + extra
