"""Gridded validity check of the robust quadrotor certificate.

The certified set ``S = {W <= rho, E <= 0}`` is robustly control invariant if from every state
of ``S`` some input in the box keeps the *worst-case* successor (over the disturbance class) in
``S``. Far inside ``S`` any input near hover does; what can fail is the boundary layer. This check
grids that layer -- attitude, rate and velocity on a grid inside the attitude envelope (its edge
included), the position direction on a grid, and the position pushed out along that direction
until ``W`` reaches ``rho - offset`` for a few small offsets -- and runs at every point the
filter's own fallback search (the fixed candidate set plus local refinement, exactly what
:func:`dobcbf.robust.filter_inputs` does online). It reports the share of points where it finds a
certified input and the worst point: the one whose best input leaves the largest worst-case
``W - rho`` (negative everywhere = valid on the grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dobcbf.robust import RobustQuadrotorFilter, filter_inputs


@dataclass
class ValidityReport:
    points: int
    feasible: int
    worst_excess: float  # max over points of (best worst-case successor W) - rho
    worst_state: np.ndarray
    worst_input: np.ndarray
    seconds: float

    @property
    def valid(self) -> bool:
        return self.feasible == self.points

    def summary(self) -> dict:
        return {
            "points": self.points,
            "feasible": self.feasible,
            "valid": self.valid,
            "worst_excess": self.worst_excess,
            "worst_state": self.worst_state.tolist(),
            "worst_input": self.worst_input.tolist(),
            "seconds": self.seconds,
        }


def boundary_layer(filt: RobustQuadrotorFilter, directions: int = 24, speeds: int = 9,
                   attitudes: int = 7, rates: int = 7, offsets=(0.0, 2e-3),
                   max_speed: float = 2.0) -> np.ndarray:  # fmt: skip
    """Grid states on the boundary layer of the certified set (rows ``(K, 6)``)."""
    tm = filt.cert.params.tilt_max
    ang = 2 * math.pi * np.arange(directions) / directions
    vs = np.linspace(-max_speed, max_speed, speeds)
    ths = np.linspace(-tm, tm, attitudes)
    g = np.stack(np.meshgrid(ang, vs, vs, ths, np.linspace(-1, 1, rates), indexing="ij"), -1)
    return _push_to_layer(filt, g.reshape(-1, 5), offsets)


def random_boundary_layer(filt: RobustQuadrotorFilter, rng: np.random.Generator, size: int,
                          offsets=(0.0, 2e-3), max_speed: float = 2.0) -> np.ndarray:  # fmt: skip
    """Random states on the boundary layer: direction, velocity, attitude and (envelope-scaled)
    rate uniform, layer depth uniform in ``[min(offsets), max(offsets)]`` (complements the
    grid between its nodes)."""
    tm = filt.cert.params.tilt_max
    g = np.column_stack([
        rng.uniform(0, 2 * math.pi, size), rng.uniform(-max_speed, max_speed, (size, 2)),
        rng.uniform(-tm, tm, size), rng.uniform(-1, 1, size),
    ])  # fmt: skip
    depth = rng.uniform(min(offsets), max(offsets), size)
    return _push_to_layer(filt, g, (depth,))


def _push_to_layer(filt, g: np.ndarray, offsets) -> np.ndarray:
    """Rows ``(direction, v_x, v_z, theta, rate in [-1, 1])`` -> states with the position pushed
    along the direction until ``W = rho - offset`` (each offset a scalar or one per row)."""
    cert = filt.cert
    tm, a = cert.params.tilt_max, cert.params.alpha_rot
    th = g[:, 3]
    # Rates scaled to the envelope at this attitude: the edge (E = 0) is on the grid.
    w_hi = np.sqrt(np.maximum(2 * a * (tm - th), 0.0))
    w_lo = -np.sqrt(np.maximum(2 * a * (tm + th), 0.0))
    om = np.where(g[:, 4] >= 0, g[:, 4] * w_hi, -g[:, 4] * w_lo)
    rows = []
    for off in offsets:
        x = np.column_stack([np.zeros(len(g)), np.zeros(len(g)), th, g[:, 1], g[:, 2], om])
        e = np.column_stack([np.cos(g[:, 0]), np.sin(g[:, 0])])
        # W along the ray grows with the distance; bisection for W = rho - off.
        lo, hi = np.zeros(len(g)), np.full(len(g), cert.model.safe_radius)
        x[:, :2] = 0.0
        ok = cert.value(x) <= cert.rho - off
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            x[:, :2] = mid[:, None] * e
            inside = cert.value(x) <= cert.rho - off
            lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
        x[:, :2] = lo[:, None] * e
        keep = ok & cert.contains(x)
        rows.append(x[keep])
    return np.vstack(rows)


def check_validity(
    filt: RobustQuadrotorFilter,
    states: np.ndarray | None = None,
    chunk: int = 2000,
    progress: bool = False,
    **grid,
) -> ValidityReport:
    """Run the fallback search at every boundary-layer point (``states`` or a fresh grid)."""
    import time

    t0 = time.perf_counter()
    xs = boundary_layer(filt, **grid) if states is None else np.asarray(states, float)
    cert = filt.cert
    feasible = 0
    worst, worst_x, worst_u = -np.inf, np.zeros(6), np.zeros(2)
    # A command that is never certified (box corner, full moment) forces the fallback search.
    probe = np.array([cert.model.u_max[0], 0.0])
    it = range(0, len(xs), chunk)
    if progress:
        from dobcbf.progress import progress as bar

        it = bar(it, desc="validity", unit="chunk")
    for s in it:
        xb = xs[s : s + chunk]
        u, status, _ = filter_inputs(filt, xb, np.repeat(probe[None], len(xb), 0))
        t, m = cert.inputs_to_tm(u)
        excess = cert.successor_value(xb, t, m) - cert.rho
        feasible += int(np.sum(excess <= 0))
        j = int(np.argmax(excess))
        if excess[j] > worst:
            worst, worst_x, worst_u = float(excess[j]), xb[j].copy(), u[j].copy()
    return ValidityReport(len(xs), feasible, worst, worst_x, worst_u, time.perf_counter() - t0)


def format_report(rep: ValidityReport) -> str:
    names = ("p_x", "p_z", "theta", "v_x", "v_z", "omega")
    state = ", ".join(f"{n}={v:+.3f}" for n, v in zip(names, rep.worst_state))
    verdict = "VALID on the grid" if rep.valid else "NOT valid on the grid"
    return (
        f"validity check: {rep.points} boundary-layer points, {rep.feasible} with a certified "
        f"input ({verdict}); worst point: {state}; best input there "
        f"u=({rep.worst_input[0]:.3f}, {rep.worst_input[1]:.3f}) N leaves worst-case "
        f"W - rho = {rep.worst_excess:+.2e} m ({rep.seconds:.1f} s)"
    )
