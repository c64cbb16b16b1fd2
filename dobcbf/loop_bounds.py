"""Reachable boxes of the planar quadrotor under held commands: the deployed-loop part of the
robust certificate (latency, measurement error).

The robust filter certifies a command from a *box* of states instead of one state
(:meth:`dobcbf.robust.BrakingCertificate.successor_value` with ``err``). This module computes the
box: the measured state widened by the measurement-error bound, then carried forward through the
commands still pending in the actuators during the latency (any latency in ``[0, latency]``),
for every member of the disturbance class. Plain interval arithmetic, vectorised over leading
axes, sound for every thrust loss in ``[lam_lo, lam_hi]``, every wind in the box and every drag
coefficient in ``[0, drag_max]``; loose only by the independence of the intervals.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from dobcbf.models import Quadrotor2D


def _lo_of(values):
    """Elementwise minimum of broadcastable arrays."""
    return functools.reduce(np.minimum, values)


def _hi_of(values):
    """Elementwise maximum of broadcastable arrays."""
    return functools.reduce(np.maximum, values)


def _mul(alo, ahi, blo, bhi):
    """Interval product ``[alo, ahi] * [blo, bhi]``."""
    p = np.stack([alo * blo, alo * bhi, ahi * blo, ahi * bhi])
    return p.min(0), p.max(0)


def _scale(alo, ahi, s):
    """``[alo, ahi] * s`` for the duration interval ``s = (s_lo, s_hi)`` (both >= 0)."""
    return _mul(alo, ahi, s[0], s[1])


def sin_range(lo, hi):
    """Range of ``sin`` over ``[lo, hi]`` (exact: extremes at the ends or at +-pi/2 + 2 pi k)."""
    a, b = np.sin(lo), np.sin(hi)
    smin, smax = np.minimum(a, b), np.maximum(a, b)
    two_pi = 2.0 * math.pi
    has_max = np.ceil((lo - 0.5 * math.pi) / two_pi) <= np.floor((hi - 0.5 * math.pi) / two_pi)
    has_min = np.ceil((lo + 0.5 * math.pi) / two_pi) <= np.floor((hi + 0.5 * math.pi) / two_pi)
    return np.where(has_min, -1.0, smin), np.where(has_max, 1.0, smax)


def cos_range(lo, hi):
    """Range of ``cos`` over ``[lo, hi]``."""
    return sin_range(lo + 0.5 * math.pi, hi + 0.5 * math.pi)


def _speed_bound(v0_abs, accel, s_hi, drag_max):
    """A bound ``V`` on ``|v_j|`` over a window of length ``s_hi``: the smallest root of
    ``drag_max s V^2 - V + (|v0| + s accel) = 0`` (``|v| <= |v0| + s (accel + drag_max V^2)``
    cannot be crossed first at a larger root); ``inf`` where there is none."""
    c = v0_abs + s_hi * accel
    q = drag_max * s_hi
    disc = 1.0 - 4.0 * q * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.where(q > 0, 2.0 * c / (1.0 + np.sqrt(np.maximum(disc, 0.0))), c)
    return np.where(disc >= 0, root, np.inf)


def _accel_range(model, lo, hi, win_th, f_lo, f_hi, window, drag_max, wind_max):
    """Ranges of the translational accelerations over a window of length ``window`` from the
    box ``[lo, hi]``: thrust ``[f_lo, f_hi]`` (per mass) along ``(-sin, cos)`` of the attitudes
    in ``win_th``, gravity, wind in its box, drag ``|c v|v|| <= c V^2``."""
    sn, cs = sin_range(*win_th), cos_range(*win_th)
    fx = _mul(f_lo, f_hi, -sn[1], -sn[0])
    fz = _mul(f_lo, f_hi, cs[0], cs[1])
    wx, wz = float(wind_max[0]), float(wind_max[1])
    vmax_x = _speed_bound(
        np.maximum(np.abs(lo[..., 3]), np.abs(hi[..., 3])), f_hi + wx, window, drag_max
    )
    vmax_z = _speed_bound(
        np.maximum(np.abs(lo[..., 4]), np.abs(hi[..., 4])),
        f_hi + model.gravity + wz,
        window,
        drag_max,
    )
    dx = drag_max * vmax_x * vmax_x
    dz = drag_max * vmax_z * vmax_z
    ax = (fx[0] - wx - dx, fx[1] + wx + dx)
    az = (fz[0] - model.gravity - wz - dz, fz[1] - model.gravity + wz + dz)
    return ax, az


def hold_box(
    model: Quadrotor2D,
    lo,
    hi,
    thrust,
    moment,
    durations,
    lam_lo: float,
    lam_hi: float,
    drag_max: float,
    wind_max,
):
    """The box of states reached from any state in ``[lo, hi]`` (``(..., 6)``) with ``(T, M)``
    held (total thrust, ``u_2 - u_1``) for any time in ``durations = (s_lo, s_hi)`` (the union of
    those boxes; ``s_lo = s_hi``: one duration).

    Attitude: ``omega`` moves by ``(1 - lambda) k M s``, ``theta`` by ``omega_0 s`` plus half
    that times ``s``. Translation: thrust ``(1 - lambda) T / m`` along ``(-sin, cos)`` of the
    attitude's range over the window, gravity, wind in its box and drag ``|c v|v|| <= c V^2``
    (``V`` from :func:`_speed_bound`); velocity ``v_0 + a s``, position ``p_0 + v_0 s + a s^2 / 2``
    with ``a`` in its range."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    T = np.maximum(np.asarray(thrust, float), 0.0)
    kM = model.arm / model.inertia * np.asarray(moment, float)
    s = (float(durations[0]), float(durations[1]))
    w = (0.0, s[1])  # the whole window, for the ranges the integrals see
    f_lo, f_hi = T / model.mass * (1.0 - lam_hi), T / model.mass * (1.0 - lam_lo)
    a_lo = np.minimum(kM * (1.0 - lam_lo), kM * (1.0 - lam_hi))
    a_hi = np.maximum(kM * (1.0 - lam_lo), kM * (1.0 - lam_hi))
    th_lo, th_hi, om_lo, om_hi = lo[..., 2], hi[..., 2], lo[..., 5], hi[..., 5]
    # attitude over the window and at its end(s)
    dth_w = _scale(om_lo, om_hi, w)
    dq_w = _scale(0.5 * a_lo, 0.5 * a_hi, (0.0, w[1] * w[1]))
    win_th = (th_lo + dth_w[0] + dq_w[0], th_hi + dth_w[1] + dq_w[1])
    dth = _scale(om_lo, om_hi, s)
    dq = _scale(0.5 * a_lo, 0.5 * a_hi, (s[0] * s[0], s[1] * s[1]))
    dom = _scale(a_lo, a_hi, s)
    ax, az = _accel_range(model, lo, hi, win_th, f_lo, f_hi, w[1], drag_max, wind_max)
    out_lo = np.empty(np.broadcast_shapes(lo.shape, np.shape(T) + (6,)))
    out_hi = np.empty_like(out_lo)
    for p, v, a in ((0, 3, ax), (1, 4, az)):
        dv = _scale(a[0], a[1], s)
        dpv = _scale(lo[..., v], hi[..., v], s)
        dpa = _scale(0.5 * a[0], 0.5 * a[1], (s[0] * s[0], s[1] * s[1]))
        out_lo[..., p] = lo[..., p] + dpv[0] + dpa[0]
        out_hi[..., p] = hi[..., p] + dpv[1] + dpa[1]
        out_lo[..., v] = lo[..., v] + dv[0]
        out_hi[..., v] = hi[..., v] + dv[1]
    out_lo[..., 2], out_hi[..., 2] = th_lo + dth[0] + dq[0], th_hi + dth[1] + dq[1]
    out_lo[..., 5], out_hi[..., 5] = om_lo + dom[0], om_hi + dom[1]
    if s[0] == 0.0:  # the window's start belongs to the union (exactly: no rounding)
        out_lo, out_hi = np.minimum(out_lo, lo), np.maximum(out_hi, hi)
    return out_lo, out_hi


def command_start_box(
    model: Quadrotor2D,
    lo,
    hi,
    pending,
    latency,
    lam_lo: float,
    lam_hi: float,
    drag_max: float,
    wind_max,
):
    """The box of true states at the moment a command computed from a measurement starts
    acting, for every latency in ``latency = (l_min, l_max)`` (``l_max <= 2 dt``); ``[lo, hi]``:
    the true states at the measurement (the measurement widened by its error bound).

    ``pending``: the commands still in the pipeline as ``(T, M)`` pairs, newest first
    (``pending[0]`` returned at the previous step, ``pending[1]`` the one before). With a latency
    ``l <= dt`` the newest acts from the measurement until the switch; with ``dt < l <= 2 dt``
    the older one acts for ``l - dt``, then the newest for ``dt``. Returns ``(lo, hi)``."""
    dt = model.dt
    l_min, l_max = float(latency[0]), float(latency[1])
    if l_max <= 0.0:
        return lo, hi
    args = (lam_lo, lam_hi, drag_max, wind_max)
    (t1, m1), (t2, m2) = pending[0], pending[1]
    b_lo = b_hi = None
    if l_min <= dt:  # the switch within the newest pending command's first step
        b_lo, b_hi = hold_box(model, lo, hi, t1, m1, (l_min, min(l_max, dt)), *args)
    if l_max > dt:  # the older one acts first, for l - dt
        o_lo, o_hi = hold_box(model, lo, hi, t2, m2, (max(l_min - dt, 0.0), l_max - dt), *args)
        c_lo, c_hi = hold_box(model, o_lo, o_hi, t1, m1, (dt, dt), *args)
        if b_lo is None:
            b_lo, b_hi = c_lo, c_hi
        else:
            b_lo, b_hi = np.minimum(b_lo, c_lo), np.maximum(b_hi, c_hi)
    return b_lo, b_hi


def two_phase_box(
    model: Quadrotor2D,
    lo,
    hi,
    first,
    second,
    switch,
    lam_lo: float,
    lam_hi: float,
    drag_max: float,
    wind_max,
):
    """The box of true states exactly one ``dt`` after any state in ``[lo, hi]``, with the
    command ``first = (T, M)`` held until a switch at any ``l`` in ``switch = (l_lo, l_hi)``
    (within ``[0, dt]``) and ``second`` from then on.

    The elapsed time is known, so the drift terms ``omega_0 dt`` and ``v_0 dt`` carry no union
    over time. ``omega`` moves by ``(1 - lambda) k (M_1 l + M_2 (dt - l))`` (affine in ``l``
    and ``lambda``), ``theta`` by ``(1 - lambda) k (M_1 (l dt - l^2 / 2) + M_2 (dt - l)^2 / 2)``
    (monotone in ``l`` on ``[0, dt]``): both extreme at the corners. Velocity and position move by
    ``a dt`` and ``a dt^2 / 2`` with ``a`` in the range of the translational acceleration over the
    step (both thrusts, the attitude's range over the step)."""
    dt, k = model.dt, model.arm / model.inertia
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    (t1, m1), (t2, m2) = first, second
    t1, t2 = np.maximum(np.asarray(t1, float), 0.0), np.maximum(np.asarray(t2, float), 0.0)
    km1, km2 = k * np.asarray(m1, float), k * np.asarray(m2, float)
    ls = (max(float(switch[0]), 0.0), min(float(switch[1]), dt))
    dom = [(1.0 - lam) * (km1 * l + km2 * (dt - l)) for l in ls for lam in (lam_lo, lam_hi)]
    dth = [
        (1.0 - lam) * (km1 * (l * dt - 0.5 * l * l) + km2 * 0.5 * (dt - l) ** 2)
        for l in ls
        for lam in (lam_lo, lam_hi)
    ]
    dom_lo, dom_hi = _lo_of(dom), _hi_of(dom)
    dth_lo, dth_hi = _lo_of(dth), _hi_of(dth)
    th_lo, th_hi, om_lo, om_hi = lo[..., 2], hi[..., 2], lo[..., 5], hi[..., 5]
    # the attitude over the step: drift over [0, dt] plus the largest angular acceleration's
    a_all = [(1.0 - lam) * km for km in (km1, km2) for lam in (lam_lo, lam_hi)]
    a_lo, a_hi = _lo_of(a_all), _hi_of(a_all)
    drift = _scale(om_lo, om_hi, (0.0, dt))
    quad = _scale(0.5 * a_lo, 0.5 * a_hi, (0.0, dt * dt))
    win_th = (th_lo + drift[0] + quad[0], th_hi + drift[1] + quad[1])
    f_lo = np.minimum(t1, t2) / model.mass * (1.0 - lam_hi)
    f_hi = np.maximum(t1, t2) / model.mass * (1.0 - lam_lo)
    ax, az = _accel_range(model, lo, hi, win_th, f_lo, f_hi, dt, drag_max, wind_max)
    out_lo = np.empty(np.broadcast_shapes(lo.shape, np.shape(dom_lo) + (6,)))
    out_hi = np.empty_like(out_lo)
    for p, v, a in ((0, 3, ax), (1, 4, az)):
        out_lo[..., p] = lo[..., p] + lo[..., v] * dt + 0.5 * dt * dt * a[0]
        out_hi[..., p] = hi[..., p] + hi[..., v] * dt + 0.5 * dt * dt * a[1]
        out_lo[..., v] = lo[..., v] + a[0] * dt
        out_hi[..., v] = hi[..., v] + a[1] * dt
    out_lo[..., 2], out_hi[..., 2] = th_lo + om_lo * dt + dth_lo, th_hi + om_hi * dt + dth_hi
    out_lo[..., 5], out_hi[..., 5] = om_lo + dom_lo, om_hi + dom_hi
    return out_lo, out_hi


def next_measurement_box(
    model: Quadrotor2D,
    lo,
    hi,
    command,
    pending,
    latency: float,
    lam_lo: float,
    lam_hi: float,
    drag_max: float,
    wind_max,
):
    """The box of true states at the next measurement (one ``dt`` after the measurement box
    ``[lo, hi]``) if ``command`` is returned now: with a latency ``l <= dt`` the newest pending
    command acts until ``l``, then ``command``; with ``dt < l <= 2 dt`` the two pending commands
    share the step (the older until ``l - dt``). ``pending``, ``latency`` as in
    :func:`command_start_box`."""
    args = (lam_lo, lam_hi, drag_max, wind_max)
    dt = model.dt
    l_min, l_max = float(latency[0]), float(latency[1])
    boxes = []
    if l_min <= dt:
        boxes.append(two_phase_box(model, lo, hi, pending[0], command, (l_min, l_max), *args))
    if l_max > dt:
        sw = (max(l_min - dt, 0.0), l_max - dt)
        boxes.append(two_phase_box(model, lo, hi, pending[1], pending[0], sw, *args))
    return _lo_of([b[0] for b in boxes]), _hi_of([b[1] for b in boxes])


def box_centre(lo, hi):
    """Centre and half-widths of ``[lo, hi]``, the half-widths rounded up so that
    ``centre +- half`` contains the box in floating point."""
    c = 0.5 * (lo + hi)
    half = np.maximum(hi - c, c - lo)
    return c, half * (1.0 + 1e-12) + 1e-15
