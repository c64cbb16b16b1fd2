"""The loop as deployed, simulated: a plant whose commands act a latency after the measurement
they were computed from, and a measurement that is off by a bounded error.

Used by ``dobcbf verify`` and the tests to exercise the filter in the loop its guarantee names
(:class:`~dobcbf.robust.RobustQuadrotorFilter` with ``latency`` / ``state_error``).
"""

from __future__ import annotations

import numpy as np

from dobcbf.models import ControlAffineModel, simulate_step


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
    dt = model.dt
    if not 0.0 <= latency <= 2.0 * dt * (1 + 1e-12):
        raise ValueError(f"latency must be in [0, 2 dt] = [0, {2 * dt}] s, got {latency!r}")
    if latency <= dt:
        segments = ((commands[1], latency), (commands[0], dt - latency))
    else:
        segments = ((commands[2], latency - dt), (commands[1], 2.0 * dt - latency))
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
