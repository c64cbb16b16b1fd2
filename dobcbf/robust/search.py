"""The robust quadrotor filter's input search: the fixed candidate set over the input box, the
nearest certified candidate, local refinement when none is, and the bisection towards the
command, for a batch of states (:func:`filter_inputs`) and for one state in floats
(:func:`search_one`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dobcbf.models import Quadrotor2D

if TYPE_CHECKING:
    from dobcbf.robust.filter import RobustQuadrotorFilter
    from dobcbf.robust.loop import DeployedBoxes

# What an input whose next box fails the look-ahead counts as above rho (it is not certified).
LOOKAHEAD_FAIL = 1e-6


def candidate_inputs(model: Quadrotor2D, t_rot: float, m_env: float) -> np.ndarray:
    """The fixed fallback set over the input box: thrust levels times moment fractions, plus
    one rotor at ``m_env`` (just enough to follow the attitude envelope's braking curve)."""
    umax = float(model.u_max[0])
    thrusts = [0.0, 0.5 * t_rot, t_rot, 1.5 * t_rot, 0.3, 0.6, 1.0, 2.0, 2 * umax]
    fracs = [-1.0, -0.5, 0.0, 0.5, 1.0]
    cands = []
    for t in thrusts:
        lim = min(t, 2 * umax - t)
        for fr in fracs:
            mom = fr * lim
            cands.append((0.5 * (t - mom), 0.5 * (t + mom)))
    for k in (1.0, 1.15):
        cands += [(0.0, k * m_env), (k * m_env, 0.0)]
    return np.unique(np.clip(np.array(cands), model.u_min, model.u_max), axis=0)


def filter_inputs(
    filt: RobustQuadrotorFilter,
    x: np.ndarray,
    u_rl: np.ndarray,
    known_bad: bool = False,
    boxes: DeployedBoxes | None = None,
):
    """The filter decision for a batch: ``x (B, 6)``, ``u_rl (B, 2)`` ->
    ``(u_safe (B, 2), status (B,) str array, slack (B,))``. Stateless (the observer plays no
    part in the decision), so a sweep may call it on many rollouts at once. ``boxes``
    (:meth:`RobustQuadrotorFilter.deployed_boxes`, latency or measurement error): certify from
    the box of states each command may start from (``x``: its centre), and accept only inputs
    after which the next command's box passes :meth:`~RobustQuadrotorFilter.lookahead_ok`
    (others count as just above ``rho``)."""
    err = None if boxes is None else boxes.half
    if boxes is not None:
        sv, rho = filt.cert.successor_value, filt.cert.rho

        def succ(xb, t, m, rows=slice(None), extra_axis=False):
            e = err[rows]
            w = sv(xb, t, m, err=e[:, None, :] if extra_axis else e)
            if filt.latency == 0.0:  # the next box is the next measurement's error box alone
                return w
            ok = filt.loop.lookahead_ok(boxes, rows, t, m, extra_axis)
            return np.where(ok, w, np.maximum(w, rho) + LOOKAHEAD_FAIL)
    else:

        def succ(xb, t, m, rows=slice(None), extra_axis=False):
            return filt.cert.successor_value(xb, t, m)

    cert, model = filt.cert, filt.model
    B = x.shape[0]
    u_out = u_rl.copy()
    status = np.full(B, "unchanged", dtype=object)
    slack = np.zeros(B)
    in_box = np.all((u_rl >= model.u_min) & (u_rl <= model.u_max), -1)
    T, M = cert.inputs_to_tm(u_rl)
    ok = in_box.copy()
    if known_bad:  # the caller has already found the command not certified
        ok[:] = False
    elif np.any(in_box):
        idx = np.nonzero(in_box)[0]
        ok[idx] = succ(x[idx], T[idx], M[idx], idx) <= cert.rho
    bad = np.nonzero(~ok)[0]
    if bad.size == 0:
        return u_out, status, slack
    xb = x[bad]
    target = np.clip(u_rl[bad], model.u_min, model.u_max)
    diff = filt.candidates[None, :, :] - target[:, None, :]
    dist = np.einsum("bci,ij,bcj->bc", diff, filt.P, diff)
    # First the candidates nearest the command among those whose successor stays in the
    # attitude envelope (cheap: attitude only); the whole set only where none of them works.
    nc = len(filt.candidates)
    eb = None if err is None else err[bad][:, None, :]
    env_ok = cert.envelope_ok(xb[:, None, :], filt._cand_m[None, :], eb)
    near = np.argsort(np.where(env_ok, dist, np.inf), -1, kind="stable")
    near = near[:, : min(filt.params.first_pass, nc)]
    wc = np.full((bad.size, nc), np.inf)
    rows = np.arange(bad.size)[:, None]
    wc[rows, near] = succ(xb[:, None, :], filt._cand_t[near], filt._cand_m[near], bad, True)
    rest = np.nonzero(~np.any(wc <= cert.rho, -1))[0]
    if rest.size:
        ct, cm = filt._cand_t[None, :], filt._cand_m[None, :]
        wc[rest] = succ(xb[rest, None, :], ct, cm, bad[rest], True)
    feasible = wc <= cert.rho
    dist = np.where(feasible, dist, np.inf)
    best = np.argmin(dist, -1)
    has = np.isfinite(dist[np.arange(bad.size), best])
    lo = filt.candidates[best]
    least = np.argmin(wc, -1)
    w_least = wc[np.arange(bad.size), least]
    lo = np.where(has[:, None], lo, filt.candidates[least])
    # Nothing in the fixed set certified: refine locally around the best candidate (a 7 x 7
    # grid, halving its spacing each round); still nothing: the smallest worst-case W.
    span = 0.25 * float(model.u_max[0])
    offs = np.linspace(-1.0, 1.0, 7)
    grid = np.stack(np.meshgrid(offs, offs), -1).reshape(-1, 2)
    for _ in range(filt.params.refine_rounds):
        j = np.nonzero(~has)[0]
        if j.size == 0:
            break
        cand = np.clip(lo[j, None, :] + span * grid[None], model.u_min, model.u_max)
        ct, cm = cert.inputs_to_tm(cand)
        wr = succ(xb[j, None, :], ct, cm, bad[j], True)
        k = np.argmin(wr, -1)
        wk = wr[np.arange(j.size), k]
        better = wk < w_least[j]
        lo[j[better]] = cand[better, k[better]]
        w_least[j[better]] = wk[better]
        has[j] = w_least[j] <= cert.rho
        span *= 0.5
    # Bisection from the certified candidate towards the (box-projected) command.
    a_lo, a_hi = np.zeros(bad.size), np.ones(bad.size)
    tgt_ok = in_box[bad] == False  # noqa: E712 - projected targets are tried once
    if np.any(has & tgt_ok):
        j = np.nonzero(has & tgt_ok)[0]
        tt, mm = cert.inputs_to_tm(target[j])
        pass_t = succ(xb[j], tt, mm, bad[j]) <= cert.rho
        a_lo[j[pass_t]] = 1.0
    if bad.size == 1 and has[0] and a_lo[0] < 1.0 and err is None:  # step(): plain floats
        xl, (l1, l2), (t1, t2) = xb[0].tolist(), lo[0].tolist(), target[0].tolist()
        lo_f, hi_f = 0.0, 1.0
        for _ in range(filt.params.bisection_steps):
            mid = 0.5 * (lo_f + hi_f)
            v1, v2 = l1 + mid * (t1 - l1), l2 + mid * (t2 - l2)
            if filt.point.successor_value(xl, v1 + v2, v2 - v1) <= cert.rho:
                lo_f = mid
            else:
                hi_f = mid
        a_lo[0] = lo_f
        has_todo = False
    else:
        has_todo = True
    for _ in range(filt.params.bisection_steps if has_todo else 0):
        mid = 0.5 * (a_lo + a_hi)
        todo = has & (a_lo < 1.0)
        if not np.any(todo):
            break
        j = np.nonzero(todo)[0]
        um = lo[j] + mid[j, None] * (target[j] - lo[j])
        tt, mm = cert.inputs_to_tm(um)
        passed = succ(xb[j], tt, mm, bad[j]) <= cert.rho
        a_lo[j] = np.where(passed, mid[j], a_lo[j])
        a_hi[j] = np.where(passed, a_hi[j], mid[j])
    u_new = lo + a_lo[:, None] * (target - lo)
    u_new = np.minimum(np.maximum(u_new, model.u_min), model.u_max)
    u_out[bad] = u_new
    status[bad] = np.where(has, "solved", "infeasible_relaxed")
    slack[bad] = np.where(has, 0.0, w_least - cert.rho)
    return u_out, status, slack


def search_one(filt: RobustQuadrotorFilter, x, xl, u_rl, in_box: bool):
    """:func:`filter_inputs` for one state whose command is not certified, in plain
    floats: the candidates in the batch's order (nearest first, stable on ties; those whose
    attitude leaves the envelope fail at once, as the batch puts them last), stopping at
    the first certified one -- the batch's choice -- then the same bisection. Nothing
    certified: the batch function."""
    point, model, rho = filt.point, filt.model, filt.cert.rho
    target = np.minimum(np.maximum(u_rl, model.u_min), model.u_max)
    diff = filt.candidates - target
    dist = np.einsum("ci,ij,cj->c", diff, filt.P, diff)
    order = np.argsort(dist, kind="stable").tolist()
    cands = filt._cand_list
    best = None
    for c in order:
        _, _, t, m = cands[c]
        if point.successor_value(xl, t, m, rho) <= rho:
            best = c
            break
    if best is None:  # outside the certified set: the batch search (refinement, least W)
        u, status, slack = filter_inputs(filt, x[None, :], u_rl[None, :], known_bad=True)
        return u[0], str(status[0]), float(slack[0])
    l1, l2 = cands[best][0], cands[best][1]
    t1, t2 = target.tolist()
    lo_f, hi_f = 0.0, 1.0
    if not in_box and point.successor_value(xl, t1 + t2, t2 - t1, rho) <= rho:
        lo_f = 1.0  # the box-projected command itself is certified
    else:
        for _ in range(filt.params.bisection_steps):
            mid = 0.5 * (lo_f + hi_f)
            v1, v2 = l1 + mid * (t1 - l1), l2 + mid * (t2 - l2)
            if point.successor_value(xl, v1 + v2, v2 - v1, rho) <= rho:
                lo_f = mid
            else:
                hi_f = mid
    lo = np.array([l1, l2])
    u = lo + lo_f * (target - lo)
    return np.minimum(np.maximum(u, model.u_min), model.u_max), "solved", 0.0
