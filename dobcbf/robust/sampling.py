"""Sampling of certified states of the robust quadrotor certificate: uniform draws from a box of
states, kept where ``W(x) <= rho`` and the attitude envelope holds."""

from __future__ import annotations

import math

import numpy as np

from dobcbf.robust.certificate import BrakingCertificate


def sample_certified_states(
    cert: BrakingCertificate,
    rng: np.random.Generator,
    size: int = 1,
    speed: float = 1.0,
    tilt: float = 0.4,
    rate: float = 3.0,
    max_tries: int = 200,
) -> np.ndarray:
    """``size`` certified states: position uniform in the disc, velocity uniform in
    ``[-speed, speed]^2``, attitude in ``[-tilt, tilt]``, rate in ``[-rate, rate]``, rejected
    until ``W(x) <= rho``. ``ValueError`` if ``max_tries`` rounds do not fill the batch."""
    size = int(size)
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size!r}")
    r = cert.model.safe_radius
    out = np.empty((0, 6))
    for _ in range(max_tries):
        n = max(4 * (size - len(out)), 16)
        rad = r * np.sqrt(rng.uniform(0, 1, n))
        ang = rng.uniform(0, 2 * math.pi, n)
        px, pz = rad * np.cos(ang), rad * np.sin(ang)
        theta = rng.uniform(-tilt, tilt, n)
        vx, vz = rng.uniform(-speed, speed, n), rng.uniform(-speed, speed, n)
        omega = rng.uniform(-rate, rate, n)
        xs = np.column_stack([px, pz, theta, vx, vz, omega])
        keep = cert.contains(xs)
        out = np.vstack([out, xs[keep]])
        if len(out) >= size:
            return out[:size]
    raise ValueError(f"could not sample {size} certified states; narrow speed/tilt/rate")


def sample_kept(draw, keep, size: int, hint: str = "") -> np.ndarray:
    """Rejection sampling: ``draw(missing)`` gives candidate states (``missing`` still wanted),
    ``keep(xs)`` the mask of those to keep; ``size`` kept states, in drawing order, within 200
    rounds, else ``ValueError`` (``hint`` appended to its message)."""
    out = None
    for _ in range(200):
        xs = draw(size - (0 if out is None else len(out)))
        kept = xs[keep(xs)]
        out = kept if out is None else np.vstack([out, kept])
        if len(out) >= size:
            return out[:size]
    raise ValueError(f"could not sample {size} certified states{hint}")
