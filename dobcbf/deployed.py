"""The loop as deployed, simulated: a plant whose commands act a latency after the measurement
they were computed from, actuators that may follow their command at a limited rate, and a
measurement that is off by a bounded error.

Used by ``dobcbf verify`` and the tests to exercise the filter in the loop its guarantee names
(:class:`~dobcbf.robust.RobustQuadrotorFilter` with ``latency`` / ``state_error``) and, with a
slew limit (:func:`slewed_batch`), in a loop outside it: no filter models a slew limit.
"""

from __future__ import annotations

import numpy as np

from dobcbf.models import ControlAffineModel, simulate_step


def _segments(commands, latency: float, dt: float):
    """The commands acting over one period and how long each acts (see :func:`delayed_step`)."""
    latency = check_latency(latency, dt)
    if latency <= dt:
        return ((commands[1], latency), (commands[0], dt - latency))
    return ((commands[2], latency - dt), (commands[1], 2.0 * dt - latency))


def check_latency(latency, dt: float) -> float:
    """``latency`` as a float in ``[0, 2 dt]`` (what :func:`delayed_step` can model: at most
    two commands in the pipeline); ``ValueError`` naming it otherwise."""
    try:
        value = float(latency)
    except (TypeError, ValueError):
        raise ValueError(f"latency must be a number of seconds, got {latency!r}") from None
    if not 0.0 <= value <= 2.0 * dt * (1 + 1e-12):  # also refuses NaN
        raise ValueError(f"latency must be in [0, 2 dt] = [0, {2 * dt}] s, got {latency!r}")
    return value


def acting_mean(commands, latency: float, dt: float) -> np.ndarray:
    """The time-weighted mean of the commands acting over one period of :func:`delayed_step`
    (``commands`` newest first): the newest at ``latency = 0``, the one before at ``dt``."""
    return sum(np.asarray(u, float) * d for u, d in _segments(commands, latency, dt)) / dt


def delayed_step(
    model: ControlAffineModel,
    x,
    commands,
    latency: float,
    disturbance=True,
    return_switch: bool = False,
):
    """One sampling period ``dt`` of the plant from ``x`` when every command starts acting
    ``latency`` (``0 <= latency <= 2 dt``) after its measurement. ``commands``: the last three
    returned, newest first (``commands[0]`` computed from ``x``): with ``latency <= dt`` the
    previous one acts until ``latency``, then the newest; above ``dt`` the two before it share
    the period (the older until ``latency - dt``). ``disturbance`` as in
    :func:`~dobcbf.models.simulate_step`. ``return_switch``: also return the state at the
    period's switch (where the certificate's claim is made: a command starts acting there)."""
    segments = _segments(commands, latency, model.dt)
    x = np.asarray(x, float)
    at_switch = x
    for i, (u, d) in enumerate(segments):
        if d > 0.0:
            x = simulate_step(model, x, u, dt=d, disturbance=disturbance)
        if i == 0:
            at_switch = x
    return (x, at_switch) if return_switch else x


def delayed_batch(model: ControlAffineModel, x, commands, latencies, disturbance_of_rows):
    """:func:`delayed_step` for a batch whose rows have their own constant latencies
    (``latencies (B,)``): rows of equal latency are integrated together.
    ``disturbance_of_rows(rows)`` gives the disturbance of those rows. Returns the states after
    the period and at its switch."""
    x = np.asarray(x, float)
    nxt, at_switch = np.empty_like(x), np.empty_like(x)
    for ell in np.unique(latencies):
        j = np.nonzero(latencies == ell)[0]
        nxt[j], at_switch[j] = delayed_step(
            model,
            x[j],
            [c[j] for c in commands],
            float(ell),
            disturbance_of_rows(j),
            return_switch=True,
        )
    return nxt, at_switch


def check_slew_rate(slew_rate, m: int) -> np.ndarray | None:
    """``slew_rate`` as ``(m,)`` rates (one number: the same for every input), each finite and
    > 0; ``None`` stays ``None`` (actuators act as commanded)."""
    if slew_rate is None:
        return None
    try:
        r = np.asarray(slew_rate, float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"slew_rate must be numbers, got {slew_rate!r}") from None
    if r.size == 1:
        r = np.full(m, r[0])
    if r.size != m or not np.all(np.isfinite(r)) or np.any(r <= 0.0):
        raise ValueError(
            f"slew_rate must be one rate or {m} (one per input), each finite and > 0, "
            f"got {np.asarray(slew_rate).tolist()!r}"
        )
    return r


def slew_toward(a0, target, rate, s):
    """The actuator ``s`` after it started at ``a0`` towards ``target``, moving at most ``rate``
    per second in each input (a first-order rate limiter: linear, then at the target)."""
    step = rate * s
    return a0 + np.clip(target - a0, -step, step)


def slew_mean(a0, target, rate, d: float):
    """The exact mean of :func:`slew_toward` over ``[0, d]``: what acted over that time."""
    reach = np.minimum(np.abs(target - a0) / rate, d)  # when each input is at its target
    ramp = a0 * reach + 0.5 * np.sign(target - a0) * rate * reach**2
    return (ramp + target * (d - reach)) / d


def slewed_step(
    model: ControlAffineModel,
    x,
    actuator,
    commands,
    latency: float,
    slew_rate,
    disturbance=True,
    substeps: int = 4,
):
    """One period ``dt`` of a batch ``x (B, n)`` whose actuators ``actuator (B, m)`` follow the
    commands at most ``slew_rate`` per second per input. The command the actuators are driven
    towards changes as in :func:`delayed_step` (``latency`` after its measurement); within each
    such segment every input ramps linearly towards it and then holds it. The ramp is integrated
    as it is, not sampled at step boundaries: each segment is cut at the times the inputs reach
    their targets, and each piece (where the input is linear in time) gets ``substeps`` RK4
    steps with the input evaluated at every stage's time.

    Returns ``(x_next, at_switch, actuator_next, actuator_mean)``: the state after the period
    and at its switch, the actuators at its end, and their exact mean over the period (what
    acted since the measurement)."""
    rate = check_slew_rate(slew_rate, model.m)
    if rate is None:
        raise ValueError("slewed_step needs a slew_rate; delayed_step is the loop without one")
    if int(substeps) < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps!r}")
    dt = model.dt
    x = np.atleast_2d(np.asarray(x, float))
    a = np.atleast_2d(np.asarray(actuator, float))
    if a.shape != (x.shape[0], model.m):
        raise ValueError(f"actuator must have shape ({x.shape[0]}, {model.m}), got {a.shape}")
    integral = np.zeros_like(a)
    at_switch = x
    for i, (u, d) in enumerate(_segments(commands, latency, dt)):
        u = np.broadcast_to(np.asarray(u, float), a.shape)
        if d > 0.0:
            reach = np.minimum(np.abs(u - a) / rate, d)  # when each input is at its target
            cuts = np.sort(reach, axis=1)
            starts = np.column_stack([np.zeros(len(a)), cuts])
            ends = np.column_stack([cuts, np.full(len(a), d)])
            for s0, s1 in zip(starts.T, ends.T):
                x = _rk4_ramp(model, x, a, u, rate, s0, s1 - s0, int(substeps), disturbance)
            integral += d * slew_mean(a, u, rate, d)
            a = slew_toward(a, u, rate, d)
        if i == 0:
            at_switch = x
    return x, at_switch, a, integral / dt


def _rk4_ramp(model, x, a0, target, rate, s0, length, substeps, disturbance):
    """RK4 over ``[s0, s0 + length]`` (per row) with the actuators on their ramp."""
    h = (length / substeps)[:, None]
    s = s0[:, None].copy()

    def rate_of(xs, t):
        return model.dynamics(xs, slew_toward(a0, target, rate, t), disturbance)

    for _ in range(substeps):
        k1 = rate_of(x, s)
        k2 = rate_of(x + 0.5 * h * k1, s + 0.5 * h)
        k3 = rate_of(x + 0.5 * h * k2, s + 0.5 * h)
        k4 = rate_of(x + h * k3, s + h)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        s = s + h
    return x


def slewed_batch(
    model: ControlAffineModel,
    x,
    actuator,
    commands,
    latencies,
    slew_rate,
    disturbance_of_rows,
    substeps: int = 4,
):
    """:func:`slewed_step` for a batch whose rows have their own constant latencies, as
    :func:`delayed_batch`. Returns ``(x_next, at_switch, actuator_next, actuator_mean)``."""
    x = np.asarray(x, float)
    a = np.asarray(actuator, float)
    out = [np.empty_like(x), np.empty_like(x), np.empty_like(a), np.empty_like(a)]
    for ell in np.unique(latencies):
        j = np.nonzero(latencies == ell)[0]
        res = slewed_step(
            model,
            x[j],
            a[j],
            [c[j] for c in commands],
            float(ell),
            slew_rate,
            disturbance_of_rows(j),
            substeps,
        )
        for o, r in zip(out, res):
            o[j] = r
    return tuple(out)


def measure(x, state_error, rng: np.random.Generator, edge_share: float = 0.5):
    """``x`` as a sensor within ``state_error`` reports it: per component uniform in
    ``[-e, e]``, or at one of the bound's edges (``edge_share`` of the samples), where a filter
    that ignores the error is hurt most. ``state_error=None``: exact."""
    x = np.asarray(x, float)
    if state_error is None:
        return x
    e = np.asarray(state_error, float)
    noise = rng.uniform(-1.0, 1.0, x.shape)
    edge = rng.uniform(0.0, 1.0, x.shape) < edge_share
    noise = np.where(edge, np.sign(noise), noise)
    return x + noise * e
