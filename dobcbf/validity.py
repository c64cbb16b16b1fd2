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

from dobcbf.loop_bounds import next_measurement_box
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


def boundary_layer(
    filt: RobustQuadrotorFilter,
    directions: int = 24,
    speeds: int = 9,
    attitudes: int = 7,
    rates: int = 7,
    offsets=(0.0, 2e-3),
    max_speed: float = 2.0,
) -> np.ndarray:
    """Grid states on the boundary layer of the certified set (rows ``(K, 6)``)."""
    tm = filt.cert.params.tilt_max
    ang = 2 * math.pi * np.arange(directions) / directions
    vs = np.linspace(-max_speed, max_speed, speeds)
    ths = np.linspace(-tm, tm, attitudes)
    g = np.stack(np.meshgrid(ang, vs, vs, ths, np.linspace(-1, 1, rates), indexing="ij"), -1)
    return _push_to_layer(filt, g.reshape(-1, 5), offsets)


def random_boundary_layer(
    filt: RobustQuadrotorFilter,
    rng: np.random.Generator,
    size: int,
    offsets=(0.0, 2e-3),
    max_speed: float = 2.0,
) -> np.ndarray:
    """Random states on the boundary layer: direction, velocity, attitude and (envelope-scaled)
    rate uniform, layer depth uniform in ``[min(offsets), max(offsets)]`` (complements the
    grid between its nodes)."""
    tm = filt.cert.params.tilt_max
    g = np.column_stack(
        [
            rng.uniform(0, 2 * math.pi, size),
            rng.uniform(-max_speed, max_speed, (size, 2)),
            rng.uniform(-tm, tm, size),
            rng.uniform(-1, 1, size),
        ]
    )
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


# ---- the loop as deployed: latency and measurement error -----------------------------------
#
# With latency or measurement error the filter certifies a command from a box of states (the
# measurement widened by its error bound, carried through the commands still in the pipeline
# for every switch time in the latency window; dobcbf.loop_bounds) and bounds the worst W one
# step after the command starts over that box (BrakingCertificate.successor_value(err=)). Two
# claims can fail: the boxes and the bound must hold for the real plant (soundness: simulated
# here against a fine integrator), and from every measurement whose box passed the previous
# step's look-ahead some input must be certified (existence: counted on a layer of them).


@dataclass
class DeployedValidityReport:
    """:func:`check_deployed_validity`: soundness of the boxes and the box successor bound
    against simulated trajectories, and the share of layer states with a certified input."""

    loop: dict
    samples: int  # simulated (state, pending, input, member, switch, error) draws
    bounded: int  # of them with a finite bound (the successor's attitude stays in envelope)
    start_box_misses: int  # the state where the command starts lies outside its box
    next_box_misses: int  # the state at the next measurement lies outside the look-ahead's box
    bound_violations: int  # the true successor's W above the bound
    envelope_violations: int  # finite bound, yet the true successor outside the envelope
    worst_gap: float  # max over bounded draws of (true W - bound); <= 0: sound
    worst_draw: dict
    points: int  # existence: layer states (box in S, attitude widths within the cap)
    feasible: int  # of them with a certified input (look-ahead included)
    worst_excess: float  # max over the points of the best input's W - rho (> 0: none)
    seconds: float

    @property
    def sound(self) -> bool:
        return (
            self.start_box_misses == 0
            and self.next_box_misses == 0
            and self.bound_violations == 0
            and self.envelope_violations == 0
        )

    def summary(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["sound"] = self.sound
        out["existence"] = self.feasible / self.points if self.points else None
        return out


def _class_disturbance(model, lam, drag, wind):
    """``d(x, u)`` of a batch whose row ``b`` has thrust loss ``lam[b]``, drag ``drag[b]`` and
    wind ``wind[b]`` (the class's members, as the plant sees them)."""
    k = model.arm / model.inertia

    def d(x, u):
        out = np.zeros_like(x)
        lift = lam * (u[..., 0] + u[..., 1]) / model.mass
        out[..., 3] = np.sin(x[..., 2]) * lift - drag * x[..., 3] * np.abs(x[..., 3]) + wind[:, 0]
        out[..., 4] = -np.cos(x[..., 2]) * lift - drag * x[..., 4] * np.abs(x[..., 4]) + wind[:, 1]
        out[..., 5] = -lam * (u[..., 1] - u[..., 0]) * k
        return out

    return d


def _hold(model, x, u, durations, dist, substeps):
    """RK4 with ``u (B, 2)`` held for ``durations (B,)`` (each row its own), ``substeps`` steps."""
    h = (np.asarray(durations, float) / substeps)[:, None]
    for _ in range(substeps):
        k1 = model.dynamics(x, u, dist)
        k2 = model.dynamics(x + 0.5 * h * k1, u, dist)
        k3 = model.dynamics(x + 0.5 * h * k2, u, dist)
        k4 = model.dynamics(x + h * k3, u, dist)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _edge_or_uniform(rng, lo, hi, shape):
    """Draws in ``[lo, hi]``: a quarter at each end, the rest uniform."""
    u = rng.uniform(0.0, 1.0, shape)
    pick = rng.uniform(0.0, 1.0, shape)
    u = np.where(pick < 0.25, 0.0, np.where(pick < 0.5, 1.0, u))
    return lo + u * (hi - lo)


def simulate_deployed_step(model, x0, pending, u, latency, dist, substeps: int = 50):
    """The true plant from ``x0`` (at the measurement) with ``pending = (p1, p2)`` (newest
    first, ``(B, 2)`` each) in the actuators and ``u`` returned now, each row switching after
    its own ``latency (B,)`` in ``[0, 2 dt]``: returns the states at the next measurement (one
    ``dt`` later), where ``u`` starts acting, and one ``dt`` after that (``u`` held)."""
    dt = model.dt
    p1, p2 = pending
    late = latency > dt
    lead = np.where(late, latency - dt, 0.0)  # p2 still acting: l - dt
    xa = _hold(model, x0, p2, lead, dist, substeps)
    # l <= dt: p1 for l, then u; l > dt: p1 for the whole period, and l - dt into the next.
    start = _hold(model, xa, p1, np.where(late, dt, latency), dist, substeps)
    early_next = _hold(model, start, u, dt - latency, dist, substeps)
    late_next = _hold(model, xa, p1, dt - lead, dist, substeps)
    nxt = np.where(late[:, None], late_next, early_next)
    succ = _hold(model, start, u, np.full(len(x0), dt), dist, substeps)
    return nxt, start, succ


def check_deployed_soundness(
    filt: RobustQuadrotorFilter,
    rng: np.random.Generator,
    states: int = 200,
    draws: int = 16,
    latency=None,
    latency_min=None,
    state_error=None,
    substeps: int = 50,
) -> dict:
    """Soundness of the deployed filter's boxes and bound against the plant: from ``states``
    certified measurements, ``draws`` each of a pending pair, an input (the filter's choice
    for a random command, or a random input), a class member (thrust loss, drag and wind a
    quarter at each end of their ranges), a switch time in the loop's window (ends included)
    and a true state within the error bound (at a corner half the time). The loop simulated is
    the filter's own unless ``latency``, ``latency_min``, ``state_error`` name another (a
    filter checked against a loop it does not model: the check must then fail)."""
    model, cert = filt.model, filt.cert
    l_hi = filt.latency if latency is None else float(latency)
    l_lo = (filt.latency_min if latency is None else 0.0) if latency_min is None else latency_min
    se = filt.state_error if state_error is None else np.asarray(state_error, float)
    se = np.zeros(model.n) if se is None else se
    ys = np.repeat(filt.sample_certified(rng, states), draws, 0)
    B = len(ys)
    lo_u, hi_u = model.u_min, model.u_max
    hover = np.full((B, 2), model.hover_thrust)
    near = hover + rng.uniform(-0.05, 0.05, (B, 2))
    p1 = np.where(rng.uniform(0, 1, (B, 1)) < 0.5, near, rng.uniform(lo_u, hi_u, (B, 2)))
    p2 = np.where(rng.uniform(0, 1, (B, 1)) < 0.5, p1, rng.uniform(lo_u, hi_u, (B, 2)))
    boxes = filt.deployed_boxes(ys, [p1, p2])
    u_rl = rng.uniform(lo_u, hi_u, (B, 2))
    chosen, _, _ = filter_inputs(filt, boxes.centre, u_rl, boxes=boxes)
    u = np.where(rng.uniform(0, 1, (B, 1)) < 0.5, chosen, u_rl)
    dc = filt.params.disturbance
    lam = _edge_or_uniform(rng, 0.0, dc.thrust_loss_max, B)
    drag = _edge_or_uniform(rng, 0.0, dc.drag_max, B)
    w = np.asarray(dc.wind_max, float)
    wind = _edge_or_uniform(rng, -w, w, (B, 2))
    lat = _edge_or_uniform(rng, l_lo, l_hi, B)
    noise = rng.uniform(-1.0, 1.0, (B, model.n))
    noise = np.where(rng.uniform(0, 1, (B, 1)) < 0.5, np.sign(noise), noise)
    x0 = ys - noise * se  # the true state behind the measurement
    dist = _class_disturbance(model, lam, drag, wind)
    nxt, start, succ = simulate_deployed_step(model, x0, (p1, p2), u, lat, dist, substeps)
    tol = 1e-9
    in_start = np.all(np.abs(start - boxes.centre) <= boxes.half + tol, -1)
    t, m = cert.inputs_to_tm(u)
    t1, m1 = cert.inputs_to_tm(p1)
    t2, m2 = cert.inputs_to_tm(p2)
    cls = filt.loop.disturbance_bounds()
    n_lo, n_hi = next_measurement_box(
        model, boxes.meas_lo, boxes.meas_hi, (t, m), [(t1, m1), (t2, m2)], filt.loop.window, *cls
    )
    in_next = np.all((nxt >= n_lo - tol) & (nxt <= n_hi + tol), -1)
    bound = cert.successor_value(boxes.centre, t, m, err=boxes.half)
    w_true = cert.value(succ)
    e_true = cert.envelope(succ[:, 2], succ[:, 5])
    fin = np.isfinite(bound)
    gap = np.where(fin, w_true - bound, -np.inf)
    j = int(np.argmax(gap))
    return {
        "samples": B,
        "bounded": int(fin.sum()),
        "start_box_misses": int(np.sum(~in_start)),
        "next_box_misses": int(np.sum(~in_next)) if l_hi > 0 or filt.latency > 0 else 0,
        "bound_violations": int(np.sum(gap > 0)),
        "envelope_violations": int(np.sum(fin & (e_true > 0))),
        "worst_gap": float(gap[j]),
        "worst_draw": {
            "measured": ys[j].tolist(),
            "true": x0[j].tolist(),
            "pending": [p1[j].tolist(), p2[j].tolist()],
            "input": u[j].tolist(),
            "thrust_loss": float(lam[j]),
            "drag": float(drag[j]),
            "wind": wind[j].tolist(),
            "latency": float(lat[j]),
        },
    }


def deployed_layer(
    filt: RobustQuadrotorFilter,
    rng: np.random.Generator,
    size: int,
    offsets=(0.0, 2e-3),
    max_speed: float = 2.0,
):
    """Measurements on the edge of the deployed loop's certified set, with the commands in the
    pipeline: direction, velocity, attitude and (envelope-scaled) rate as
    :func:`random_boundary_layer`, two pending commands (half near hover, half anywhere in the
    input box), the position pushed out until the box the next command starts from reaches
    ``W = rho - offset``; kept where the box lies in ``S`` with its attitude half-widths
    within ``attitude_box_max`` -- what the previous step's look-ahead guarantees. Returns the
    measurements ``(K, 6)`` and pending commands ``(K, 2, 2)``."""
    cert, model = filt.cert, filt.model
    tm, a = cert.params.tilt_max, cert.params.alpha_rot
    th = rng.uniform(-tm, tm, size)
    w_hi = np.sqrt(np.maximum(2 * a * (tm - th), 0.0))
    w_lo = -np.sqrt(np.maximum(2 * a * (tm + th), 0.0))
    r = rng.uniform(-1, 1, size)
    om = np.where(r >= 0, r * w_hi, -r * w_lo)
    ang = rng.uniform(0, 2 * math.pi, size)
    v = rng.uniform(-max_speed, max_speed, (size, 2))
    x = np.column_stack([np.zeros(size), np.zeros(size), th, v, om])
    near = model.hover_thrust + rng.uniform(-0.05, 0.05, (size, 2, 2))
    anywhere = rng.uniform(model.u_min, model.u_max, (size, 2, 2))
    pend = np.where(rng.uniform(0, 1, (size, 1, 1)) < 0.5, near, anywhere)
    boxes = filt.deployed_boxes(x, [pend[:, 0], pend[:, 1]])
    # The box's shape does not depend on the position (translation invariance): push the
    # measurement along the ray until the box's W bound reaches rho - offset.
    depth = rng.uniform(min(offsets), max(offsets), size)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    shift = boxes.centre[:, :2] - x[:, :2]
    lo, hi = np.zeros(size), np.full(size, model.safe_radius)
    centre = boxes.centre.copy()
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        centre[:, :2] = mid[:, None] * e + shift
        inside = cert.box_value(centre, boxes.half) <= cert.rho - depth
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    x[:, :2] = lo[:, None] * e
    boxes = filt.deployed_boxes(x, [pend[:, 0], pend[:, 1]])
    cap_th, cap_om = filt.attitude_box_max
    keep = cert.box_contains(boxes.centre, boxes.half)
    keep &= (boxes.half[:, 2] <= cap_th) & (boxes.half[:, 5] <= cap_om)
    return x[keep], pend[keep]


def check_deployed_existence(
    filt: RobustQuadrotorFilter, states, pending, chunk: int = 500
) -> dict:
    """Run the deployed fallback search (:func:`~dobcbf.robust.filter_inputs` with boxes, its
    look-ahead included) at every measurement with its pending commands, from a command that
    is never certified (full moment), and count where it finds a certified input."""
    model = filt.model
    probe = np.array([model.u_max[0], 0.0])
    feasible, worst, worst_x = 0, -np.inf, np.zeros(6)
    for s in range(0, len(states), chunk):
        xb, pb = states[s : s + chunk], pending[s : s + chunk]
        boxes = filt.deployed_boxes(xb, [pb[:, 0], pb[:, 1]])
        _, status, slack = filter_inputs(
            filt, boxes.centre, np.repeat(probe[None], len(xb), 0), boxes=boxes
        )
        ok = status != "infeasible_relaxed"
        feasible += int(ok.sum())
        excess = np.where(ok, -np.inf, slack)
        j = int(np.argmax(excess))
        if excess[j] > worst:
            worst, worst_x = float(excess[j]), xb[j].copy()
    return {
        "points": len(states),
        "feasible": feasible,
        "worst_excess": worst,
        "worst_state": worst_x.tolist(),
    }


def check_deployed_validity(
    filt: RobustQuadrotorFilter,
    rng: np.random.Generator | None = None,
    states: int = 200,
    draws: int = 16,
    layer: int = 2000,
    **loop,
) -> DeployedValidityReport:
    """:func:`check_deployed_soundness` and :func:`check_deployed_existence` (on
    :func:`deployed_layer`) of a deployed filter (``latency`` and/or ``state_error``);
    ``loop``: another loop to simulate (see :func:`check_deployed_soundness`)."""
    import time

    if not filt.deployed:
        raise ValueError(
            "check_deployed_validity needs a filter with latency or state_error "
            "(the ideal loop's check is check_validity)"
        )
    rng = np.random.default_rng(0) if rng is None else rng
    t0 = time.perf_counter()
    snd = check_deployed_soundness(filt, rng, states, draws, **loop)
    xs, pend = deployed_layer(filt, rng, layer)
    ex = check_deployed_existence(filt, xs, pend)
    se = filt.state_error
    desc = {
        "latency": filt.latency,
        "latency_min": filt.latency_min,
        "state_error": None if se is None else se.tolist(),
        "simulated": loop or None,
    }
    return DeployedValidityReport(
        desc,
        snd["samples"],
        snd["bounded"],
        snd["start_box_misses"],
        snd["next_box_misses"],
        snd["bound_violations"],
        snd["envelope_violations"],
        snd["worst_gap"],
        snd["worst_draw"],
        ex["points"],
        ex["feasible"],
        ex["worst_excess"],
        time.perf_counter() - t0,
    )


def format_deployed_report(rep: DeployedValidityReport) -> str:
    verdict = "SOUND on the draws" if rep.sound else "NOT sound"
    share = 100.0 * rep.feasible / rep.points if rep.points else float("nan")
    worst = (
        f"least-W input of the others: W - rho {rep.worst_excess:+.2e} m"
        if rep.feasible < rep.points
        else "none without"
    )
    return (
        f"deployed validity (latency {rep.loop['latency']:g} s, min {rep.loop['latency_min']:g}"
        f" s, state error {'yes' if rep.loop['state_error'] else 'no'}): {rep.samples} simulated "
        f"draws ({rep.bounded} with a finite bound): {rep.start_box_misses} outside the start "
        f"box, {rep.next_box_misses} outside the next-measurement box, {rep.bound_violations} "
        f"above the successor bound, {rep.envelope_violations} outside the envelope "
        f"({verdict}; worst true W - bound {rep.worst_gap:+.2e} m); existence: {rep.feasible} of "
        f"{rep.points} layer states ({share:.1f} %) have a certified input, {worst} "
        f"({rep.seconds:.1f} s)"
    )
