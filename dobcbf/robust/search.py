"""The robust quadrotor filter's input search: the fixed candidate set over the input box, the
nearest certified candidate, local refinement when none is, and the bisection towards the
command; for a batch of states (:func:`filter_inputs`) and for one state in floats
(:func:`search_one`, the per-step path), one search with two ways of evaluating it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dobcbf.models import Quadrotor2D

if TYPE_CHECKING:
    from dobcbf.robust.filter import RobustQuadrotorFilter
    from dobcbf.robust.loop import DeployedBoxes

# What an input whose next box fails the look-ahead counts as above rho (it is not certified).
LOOKAHEAD_FAIL = 1e-6
# The local refinement around the best candidate when none is certified: a 7 x 7 grid of
# offsets, in units of a span that starts at a quarter of u_max and halves each round.
_OFFSETS = np.linspace(-1.0, 1.0, 7)
REFINE_GRID = np.stack(np.meshgrid(_OFFSETS, _OFFSETS), -1).reshape(-1, 2)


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


# ---- the search, written once ------------------------------------------------------------
def candidate_order(filt: RobustQuadrotorFilter, target, env_ok=None):
    """Distances ``(B, C)`` (weight ``P``) from each row's target ``(B, 2)`` to the candidates,
    and the candidates nearest first (stable on ties); with ``env_ok (B, C)``, those whose
    successor keeps the attitude envelope first."""
    diff = filt.candidates[None, :, :] - target[:, None, :]
    dist = np.einsum("bci,ij,bcj->bc", diff, filt.P, diff)
    key = dist if env_ok is None else np.where(env_ok, dist, np.inf)
    return dist, np.argsort(key, -1, kind="stable")


def nearest_certified(certifier, order, first_pass: int):
    """Each row's fallback candidate: the first in ``order (B, C)`` (nearest first) whose
    successor is certified, looked for among the first ``first_pass`` and, where none of those
    is, among all. Returns ``best (B,)`` (a candidate index, -1: none is certified) and, from a
    certifier that evaluates every candidate it is given (a batch), ``W (B, C)`` by candidate
    (``inf`` where not evaluated; complete on the rows without a certified one), else ``None``."""
    best, w_all = certifier.first_certified(slice(None), order[:, :first_pass])
    if first_pass < order.shape[1]:
        miss = np.nonzero(best < 0)[0]
        if miss.size:
            best[miss], w_miss = certifier.first_certified(miss, order[miss])
            if w_all is not None:
                w_all[miss] = w_miss
    return best, w_all


def bisect(passes, steps: int, lo, hi):
    """The bisection on the fraction ``s`` of the segment from a certified input (``s = 0``)
    towards the target (``s = 1``): ``steps`` halvings of ``[lo, hi]``, ``passes(s)`` telling
    whether the input at ``s`` is certified. Floats for one state, arrays ``(B,)`` for a batch
    (``passes`` then returns a bool array). Returns the largest fraction found to pass."""
    batch = isinstance(lo, np.ndarray)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        ok = passes(mid)
        if batch:
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        elif ok:
            lo = mid
        else:
            hi = mid
    return lo


def on_segment(lo, target, s, model: Quadrotor2D):
    """The input at fraction ``s`` from ``lo`` towards ``target``, inside the input box: one
    input ``(2,)`` and a float, or rows ``(B, 2)`` and ``s (B, 1)``."""
    u = lo + s * (target - lo)
    return np.minimum(np.maximum(u, model.u_min), model.u_max)


# ---- two ways of evaluating it -------------------------------------------------------------
class BatchCertifier:
    """The worst successor ``W`` of inputs from a batch of states ``x (B, 6)``, vectorised; with
    ``boxes`` (the loop as deployed) from the box of states each command may start from, an
    input whose next box fails the look-ahead counting as just above ``rho``. ``rows`` index
    the batch (an index array or a slice); inputs ``(n,)``, or ``(n, k)`` for ``k`` inputs per
    row."""

    def __init__(self, filt: RobustQuadrotorFilter, x, boxes: DeployedBoxes | None):
        self.filt, self.cert, self.x, self.boxes = filt, filt.cert, x, boxes
        self.rho = filt.cert.rho

    def values(self, rows, thrust, moment):
        per_row = np.ndim(thrust) == 2
        xb = self.x[rows][:, None, :] if per_row else self.x[rows]
        if self.boxes is None:
            return self.cert.successor_value(xb, thrust, moment)
        e = self.boxes.half[rows]
        w = self.cert.successor_value(xb, thrust, moment, err=e[:, None, :] if per_row else e)
        if self.filt.latency == 0.0:  # the next box is the next measurement's error box alone
            return w
        ok = self.filt.loop.lookahead_ok(self.boxes, rows, thrust, moment, per_row)
        return np.where(ok, w, np.maximum(w, self.rho) + LOOKAHEAD_FAIL)

    def passes(self, rows, thrust, moment):
        return self.values(rows, thrust, moment) <= self.rho

    def envelope_ok(self, rows):
        """``(n, C)``: whether each candidate's successor keeps the attitude envelope (cheap:
        attitude only), to try those first."""
        err = None if self.boxes is None else self.boxes.half[rows][:, None, :]
        return self.cert.envelope_ok(self.x[rows][:, None, :], self.filt._cand_m[None, :], err)

    def first_certified(self, rows, idx):
        """Each row's first certified candidate of ``idx (n, k)`` (-1: none), and ``W`` of
        every candidate of the filter by candidate (``inf`` where not in ``idx``)."""
        w = self.values(rows, self.filt._cand_t[idx], self.filt._cand_m[idx])
        ok = w <= self.rho
        first = np.where(np.any(ok, -1), idx[np.arange(len(idx)), np.argmax(ok, -1)], -1)
        w_all = np.full((len(idx), len(self.filt.candidates)), np.inf)
        w_all[np.arange(len(idx))[:, None], idx] = w
        return first, w_all


class PointCertifier:
    """The same for one state in plain floats (:class:`~dobcbf.robust.point.PointCertificate`):
    a test stops once the value exceeds ``rho``, a scan at the first certified candidate. Built
    once per filter (``step`` runs it some twenty times a step); :attr:`xl` is the state."""

    __slots__ = ("value", "rho", "cands", "xl")

    def __init__(self, filt: RobustQuadrotorFilter):
        self.value, self.rho = filt.point.successor_value, filt.cert.rho
        self.cands = filt._cand_list
        self.xl = None

    def passes(self, t1, t2):
        """Whether the input ``(t1, t2)`` (floats) is certified."""
        return self.value(self.xl, t1 + t2, t2 - t1, self.rho) <= self.rho

    def first_certified(self, rows, idx):
        """The first certified candidate of ``idx (1, k)`` in its order (-1: none); no values
        (a failing test stops early, so its value is only a lower bound)."""
        value, xl, rho, cands = self.value, self.xl, self.rho, self.cands
        for c in idx[0].tolist():
            _, _, t, m = cands[c]
            if value(xl, t, m, rho) <= rho:
                return np.array([c]), None
        return np.array([-1]), None


# ---- the two drivers ---------------------------------------------------------------------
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
    after which the next command's box passes
    :meth:`~dobcbf.robust.loop.DeployedLoop.lookahead_ok` (others count as just above ``rho``).

    Policy: a command inside the input box whose worst successor is certified passes unchanged;
    otherwise the nearest certified candidate (:func:`nearest_certified`, the first pass among
    those keeping the attitude envelope), moved towards the box-projected command by
    :func:`bisect`. No candidate certified: a local grid refinement around the one with the
    least ``W``; still nothing: that input, status ``"infeasible_relaxed"``, slack ``W - rho``.
    """
    ev = BatchCertifier(filt, x, boxes)
    cert, model, rho = filt.cert, filt.model, filt.cert.rho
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
        ok[idx] = ev.passes(idx, T[idx], M[idx])
    bad = np.nonzero(~ok)[0]
    if bad.size == 0:
        return u_out, status, slack
    # The search runs on the rows whose command failed.
    ev = BatchCertifier(filt, x[bad], None if boxes is None else boxes.rows(bad))
    target = np.clip(u_rl[bad], model.u_min, model.u_max)
    rows = np.arange(bad.size)
    _, order = candidate_order(filt, target, ev.envelope_ok(rows))
    first, wc = nearest_certified(ev, order, filt.params.first_pass)
    has = first >= 0
    least = np.argmin(wc, -1)
    w_least = wc[np.arange(bad.size), least]
    lo = filt.candidates[np.where(has, first, least)]
    # Nothing in the fixed set certified: refine locally around the best candidate (a 7 x 7
    # grid, halving its spacing each round); still nothing: the smallest worst-case W.
    span = 0.25 * float(model.u_max[0])
    for _ in range(filt.params.refine_rounds):
        j = np.nonzero(~has)[0]
        if j.size == 0:
            break
        cand = np.clip(lo[j, None, :] + span * REFINE_GRID[None], model.u_min, model.u_max)
        ct, cm = cert.inputs_to_tm(cand)
        wr = ev.values(j, ct, cm)
        k = np.argmin(wr, -1)
        wk = wr[np.arange(j.size), k]
        better = wk < w_least[j]
        lo[j[better]] = cand[better, k[better]]
        w_least[j[better]] = wk[better]
        has[j] = w_least[j] <= rho
        span *= 0.5
    # Bisection from the certified input towards the (box-projected) command; a projected
    # command (the command was outside the box) is tried first.
    a_lo = np.zeros(bad.size)
    j = np.nonzero(has & ~in_box[bad])[0]
    if j.size:
        tt, mm = cert.inputs_to_tm(target[j])
        a_lo[j[ev.passes(j, tt, mm)]] = 1.0
    j = np.nonzero(has & (a_lo < 1.0))[0]
    if j.size:

        def passes(s):
            tt, mm = cert.inputs_to_tm(lo[j] + s[:, None] * (target[j] - lo[j]))
            return ev.passes(j, tt, mm)

        a_lo[j] = bisect(passes, filt.params.bisection_steps, a_lo[j], np.ones(j.size))
    u_out[bad] = on_segment(lo, target, a_lo[:, None], model)
    status[bad] = np.where(has, "solved", "infeasible_relaxed")
    slack[bad] = np.where(has, 0.0, w_least - rho)
    return u_out, status, slack


def search_one(filt: RobustQuadrotorFilter, x, xl, u_rl, in_box: bool):
    """:func:`filter_inputs` for one state whose command is not certified, evaluated in plain
    floats (the filter's :class:`PointCertifier`): the same order (the envelope is tested first
    inside each test, so no pre-sorting), the same first certified candidate and bisection. No
    candidate certified: the batch function (refinement, least ``W``)."""
    model = filt.model
    target = np.minimum(np.maximum(u_rl, model.u_min), model.u_max)
    ev = filt.point_certifier
    ev.xl = xl
    _, order = candidate_order(filt, target[None])
    first = int(nearest_certified(ev, order, order.shape[1])[0][0])
    if first < 0:  # outside the certified set
        u, status, slack = filter_inputs(filt, x[None, :], u_rl[None, :], known_bad=True)
        return u[0], str(status[0]), float(slack[0])
    l1, l2, _, _ = ev.cands[first]
    t1, t2 = target.tolist()
    passes = ev.passes
    if not in_box and passes(t1, t2):
        s = 1.0  # the box-projected command itself is certified
    else:

        def on_line(s):
            return passes(l1 + s * (t1 - l1), l2 + s * (t2 - l2))

        s = bisect(on_line, filt.params.bisection_steps, 0.0, 1.0)
    return on_segment(np.array([l1, l2]), target, s, model), "solved", 0.0
