"""``dobcbf verify`` in the loop as deployed: the robust quadrotor filter under latency,
measurement error and disturbances outside its class, with random, scripted and adversarial
command sequences.

A sweep runs a batch of rollouts from random states of the (shrunken) certified set. Each
rollout has its own constant latency, spread over ``[latency_min, latency]`` with both ends
included, its own class member (or a named out-of-class disturbance) and, with ``state_error``,
measurements off by up to the bound (at the bound's edge half the time). The decisions come from
the compiled core (``backend="c"``, default: one :class:`~dobcbf.core.CoreBatch` instance per
rollout, one C call per step for the whole batch) or the numpy reference (``backend="python"``:
in class :func:`dobcbf.robust.filter_inputs` for the whole batch at once, out of class one filter
per rollout); the plant is :func:`dobcbf.deployed.delayed_batch` either way. In class the filter
runs without its observer (the certified decision alone, which never reads it); out of class
with it, because the class monitor lives in each rollout's observer.

``slew_rate`` (N/s per rotor) puts the sweep *outside* the filter's claim: the plant's actuators
follow each command at most that fast (:func:`dobcbf.deployed.slewed_batch`, the ramp integrated
within the step), and the filter is told what acted in place of each command it returned
(``set_applied``; the Python path passes it as the pending command): the actuators' mean over
the period that command drives them (from ``latency`` after its measurement, one ``dt`` long;
the rate limiter is deterministic, so this is exact when the command is returned). No filter
models the limit (``DobCbfFilter.for_model`` refuses ``slew_rate``): such a sweep measures how
the guarantee fails there, and its summary says so (``"claim": "outside: slew_rate not
modelled"``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from dobcbf.controllers import quadrotor_reference
from dobcbf.core import CoreBatch
from dobcbf.deployed import (
    check_slew_rate,
    delayed_batch,
    measure,
    slew_mean,
    slew_toward,
    slewed_batch,
)
from dobcbf.models import Quadrotor2D, simulate_step
from dobcbf.robust import DisturbanceClass, filter_inputs, robust_filter

# Named disturbances outside the declared class (loss <= 25 %, drag <= 0.3, |wind| <= 1 m/s^2).
OUT_OF_CLASS = {
    "loss45": "45 % thrust loss on both rotors",
    "loss60": "60 % thrust loss on both rotors",
    "wind2": "2 m/s^2 of wind, random direction",
    "gust5": "5 m/s^2 outward gust for 0.3 s, starting at a random time in the first 2 s",
    "rotor25": "25 % thrust loss on one rotor (thrust and moment)",
}
LATENCY_LEVELS = 5  # distinct latencies per sweep, both ends of the window included
BACKENDS = ("c", "python")  # who decides: the compiled core (batched) or the numpy reference


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")


def flip_policy(n: int):
    """One rotor full, the other off, the side alternating by rollout: the fastest tumble."""
    u = np.zeros((n, 2))
    u[::2, 0] = 2.0
    u[1::2, 1] = 2.0
    return lambda t, x: u.copy()


def disturbance_members(model: Quadrotor2D, name: str | None, rng, n: int) -> dict:
    """Per-rollout parameters: a random class member, or the named out-of-class case."""
    dc = DisturbanceClass()
    m = dc.sample(rng, n)
    m.update(rotor=np.zeros(n), gust=np.zeros(n), gust_start=np.full(n, np.inf))
    if name is None:
        return m
    if name not in OUT_OF_CLASS:
        raise ValueError(f"unknown disturbance {name!r}; choose one of {', '.join(OUT_OF_CLASS)}")
    if name.startswith("loss"):
        m["thrust_loss"][:] = int(name[4:]) / 100.0
    elif name == "wind2":
        ang = rng.uniform(0, 2 * math.pi, n)
        m["wind"] = 2.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    elif name == "gust5":
        m["gust"][:] = 5.0
        m["gust_start"] = rng.uniform(0.0, 2.0, n)
    elif name == "rotor25":
        m["thrust_loss"][:] = 0.0
        m["rotor"][:] = 0.25
    return m


def batch_disturbance(model: Quadrotor2D, m: dict, rows, t: float):
    """``d(x, u)`` of rollouts ``rows`` at time ``t``: thrust loss, one-rotor loss (rotor 1),
    drag, wind, and an outward gust while it blows."""
    lam, rot, drag, wind = (
        m["thrust_loss"][rows],
        m["rotor"][rows],
        m["drag"][rows],
        m["wind"][rows],
    )
    gust = np.where(
        (t >= m["gust_start"][rows]) & (t < m["gust_start"][rows] + 0.3), m["gust"][rows], 0.0
    )
    k = model.arm / model.inertia

    def d(x, u):
        out = np.zeros_like(x)
        l1, l2 = (lam + rot) * u[..., 0], lam * u[..., 1]
        loss = -(l1 + l2) / model.mass
        th, vx, vz = x[..., 2], x[..., 3], x[..., 4]
        r = np.maximum(np.hypot(x[..., 0], x[..., 1]), 1e-9)
        out[..., 3] = (
            -np.sin(th) * loss - drag * vx * np.abs(vx) + wind[:, 0] + gust * x[..., 0] / r
        )
        out[..., 4] = np.cos(th) * loss - drag * vz * np.abs(vz) + wind[:, 1] + gust * x[..., 1] / r
        out[..., 5] = -(l2 - l1) * k
        return out

    return d


def deployed_claim(disturbance: str | None, slew_rate=None) -> str:
    """Whether a sweep's loop is inside the robust filter's claim (``"inside"``: latency,
    state error and disturbance as the filter was told) or outside it, and why."""
    outside = []
    if disturbance in OUT_OF_CLASS:
        outside.append("disturbance outside the class")
    if slew_rate is not None:
        outside.append("slew_rate not modelled")
    return "outside: " + ", ".join(outside) if outside else "inside"


def _set_applied_batch(batch: CoreBatch, u: np.ndarray) -> None:
    """Every instance's ``set_applied`` (:meth:`dobcbf.core.CoreFilter.set_applied`, the core's
    ``dobcbf_core_set_applied``): row ``i`` of ``u`` acted in place of instance ``i``'s last
    returned command. ``CoreBatch`` has no method for it, so this calls the core per handle."""
    import ctypes

    buf = (ctypes.c_double * u.shape[1])()
    for i, h in enumerate(batch._handles):
        buf[:] = u[i].tolist()
        if batch._lib.dobcbf_core_set_applied(h, ctypes.addressof(buf)) != 0:
            raise RuntimeError(f"set_applied of rollout {i} failed (not stepped since reset?)")


def _latencies(n, latency, latency_min):
    levels = np.linspace(latency_min, latency, LATENCY_LEVELS if latency > latency_min else 1)
    return levels[np.arange(n) % len(levels)]


def run_deployed_sweep(
    policy: str,
    samples: int,
    steps: int = 400,
    seed: int = 0,
    latency: float = 0.0,
    latency_min: float = 0.0,
    state_error=None,
    disturbance: str | None = None,
    recovery: bool = True,
    progress: bool = True,
    backend: str = "c",
    slew_rate=None,
) -> dict:
    """One sweep of the robust quadrotor filter in the deployed loop; returns its summary.
    ``backend``: who decides, ``"c"`` (the compiled core, batched) or ``"python"`` (numpy).
    ``slew_rate`` (N/s, one for both rotors or one each): actuators that follow the command at
    most that fast, outside the filter's claim (see the module's docstring)."""
    from dobcbf.verify import batch_policy

    _check_backend(backend)
    model, rng, n = Quadrotor2D(), np.random.default_rng(seed), int(samples)
    if n < 1 or steps < 1:
        raise ValueError(f"samples and steps must be >= 1, got {samples!r}, {steps!r}")
    slew = check_slew_rate(slew_rate, model.m)
    loop = {"latency": latency, "latency_min": latency_min, "state_error": state_error}
    per_instance = disturbance is not None  # the class monitor needs each rollout's observer
    if slew is not None and per_instance and backend == "python":
        raise ValueError(
            "slew_rate with a named disturbance needs backend='c': the Python filter "
            "(RobustQuadrotorFilter) has no set_applied to be told what the actuators did"
        )
    filt = robust_filter(model, recovery=recovery, observer=per_instance, **loop)
    batch = CoreBatch(filt, n) if backend == "c" else None
    x = (batch.filter if batch is not None else filt).sample_certified(rng, n)
    members = disturbance_members(model, disturbance, rng, n)
    lat = _latencies(n, latency, latency_min)
    pol = flip_policy(n) if policy == "flip" else batch_policy(model, policy, n, rng)
    filters = []
    if batch is not None:
        batch.reset(x)
    elif per_instance:
        for i in range(n):
            f = robust_filter(model, recovery=recovery, **loop)
            f.reset(x[i])
            filters.append(f)
    hover = np.full((n, 2), model.hover_thrust)
    cmds = [hover, hover, hover]  # returned commands, newest first
    told = [hover, hover]  # what the filter knows acted, newest first (with slew: set_applied)
    actuator = hover.copy()  # the actuators' state (slew: where they are on their ramp)
    window_start = hover.copy()  # ... when the next returned command starts driving them
    lag_max = 0.0  # the largest |command - what acted in its place|
    r = model.safe_radius
    min_h = 0.5 * (r * r - x[:, 0] ** 2 - x[:, 1] ** 2)
    first_flag = np.full(n, np.inf)
    violation_time = np.full(n, np.inf)
    counts = {"changed": 0, "relaxed": 0, "out_of_class": 0, "left_S_at_switch": 0}
    track, active_steps = 0.0, 0
    t0 = time.perf_counter()
    it = range(steps)
    if progress:
        from dobcbf.progress import progress as progress_bar

        it = progress_bar(it, desc=f"deployed {policy}", unit="step")
    for k in it:
        t = k * model.dt
        u_rl = pol(t, x)
        xm = measure(x, state_error, rng)
        if batch is not None:
            u, status, _ = batch.step(xm, u_rl)
            if per_instance:
                first_flag = np.where(~batch.in_class & ~np.isfinite(first_flag), t, first_flag)
        elif per_instance:
            u = np.empty_like(u_rl)
            status = np.empty(n, object)
            for i, f in enumerate(filters):
                u[i], info = f.step(xm[i], u_rl[i])
                status[i] = info["status"]
                if not info["disturbance_in_class"] and not math.isfinite(first_flag[i]):
                    first_flag[i] = t
        elif filt.deployed:
            boxes = filt.deployed_boxes(xm, told)
            u, status, _ = filter_inputs(filt, boxes.centre, u_rl, boxes=boxes)
        else:
            u, status, _ = filter_inputs(filt, xm, u_rl)
        counts["changed"] += int(np.sum(status != "unchanged"))
        counts["relaxed"] += int(np.sum(status == "infeasible_relaxed"))
        counts["out_of_class"] += int(np.sum(status == "out_of_class"))
        cmds = [u, cmds[0], cmds[1]]
        told = [u, told[0]]
        if slew is not None:  # u drives the actuators for dt, from where the last one left them
            acted = slew_mean(window_start, u, slew, model.dt)
            window_start = slew_toward(window_start, u, slew, model.dt)
            lag_max = max(lag_max, float(np.max(np.abs(u - acted))))
            told[0] = acted
            if batch is not None:
                _set_applied_batch(batch, acted)

        def dist(j, t=t):
            return batch_disturbance(model, members, j, t)

        if slew is None:
            x, at_switch = delayed_batch(model, x, cmds, lat, dist)
        else:
            x, at_switch, actuator, _ = slewed_batch(model, x, actuator, cmds, lat, slew, dist)
        counts["left_S_at_switch"] += int(np.sum(~filt.cert.contains(at_switch)))
        h = 0.5 * (r * r - x[:, 0] ** 2 - x[:, 1] ** 2)
        violation_time = np.where((h < 0) & ~np.isfinite(violation_time), t, violation_time)
        min_h = np.minimum(min_h, h)
        if policy == "tracking":
            p_ref, _, _ = quadrotor_reference(t + model.dt)
            track += float(np.sum(np.hypot(x[:, 0] - p_ref[0], x[:, 1] - p_ref[1])))
        active_steps += n
    violated = min_h < 0
    summary = {
        "model": "quadrotor2d",
        "config": "robust",
        "policy": policy,
        "rollouts": n,
        "steps": steps,
        "seed": seed,
        "latency": [latency_min, latency],
        "state_error": None if state_error is None else list(map(float, state_error)),
        "disturbance": disturbance or "class (random member)",
        "recovery": recovery,
        "backend": backend,
        "slew_rate": None if slew is None else slew.tolist(),
        "claim": deployed_claim(disturbance, slew_rate),
        "violations": int(np.sum(violated)),
        "worst_h": float(np.min(min_h)),
        "intervention_rate": counts["changed"] / active_steps,
        "relaxed_steps": counts["relaxed"],
        "out_of_class_steps": counts["out_of_class"],
        "left_certified_set_at_switch": counts["left_S_at_switch"],
        "sweep_seconds": time.perf_counter() - t0,
    }
    if policy == "tracking":
        summary["tracking_error_mean_m"] = track / active_steps
    if slew is not None:
        summary["actuator_lag_max"] = lag_max
    if per_instance:
        flagged = np.isfinite(first_flag)
        summary["flagged_rollouts"] = int(np.sum(flagged))
        summary["flag_time_median_s"] = (
            float(np.median(first_flag[flagged])) if flagged.any() else None
        )
        before = np.isfinite(violation_time) & (first_flag <= violation_time)
        summary["violations_flagged_first"] = int(np.sum(before))
    return summary


def run_deployed_unicycle(
    policy: str,
    samples: int,
    steps: int = 400,
    seed: int = 0,
    latency: float = 0.0,
    latency_min: float = 0.0,
    state_error=None,
    progress: bool = True,
    backend: str = "c",
) -> dict:
    """The robust unicycle filter in the delayed (and noisy) loop: violations of the margin discs
    at every measurement, and ``W`` where each command starts acting (the certified set's claim:
    it never goes negative). ``backend`` as :func:`run_deployed_sweep`."""
    from dobcbf.models import Unicycle
    from dobcbf.unicycle_robust import RobustUnicycleFilter
    from dobcbf.verify import UNICYCLE_SLIP_MAX, batch_policy, unicycle_disturbance

    _check_backend(backend)
    model, rng, n = Unicycle(), np.random.default_rng(seed), int(samples)
    if n < 1 or steps < 1:
        raise ValueError(f"samples and steps must be >= 1, got {samples!r}, {steps!r}")
    filt = RobustUnicycleFilter(
        model, latency=latency, latency_min=latency_min, state_error=state_error
    )
    batch = CoreBatch(filt, n) if backend == "c" else None
    x = (batch.filter if batch is not None else filt).sample_certified(rng, n)
    if batch is not None:
        batch.reset(x)  # the pending command: (0, 0), as cmds below
    slip = rng.uniform(0.0, UNICYCLE_SLIP_MAX, n)
    slip[: n // 4], slip[n // 4 : n // 2] = UNICYCLE_SLIP_MAX, 0.0  # the class's edges
    lat = _latencies(n, latency, latency_min)
    pol = batch_policy(model, policy, n, rng)
    zero = np.zeros((n, 2))
    cmds = [zero, zero, zero]
    min_clear, min_w = filt.clearance(x[:, :2]), np.inf
    changed = relaxed = 0
    t0 = time.perf_counter()
    it = range(steps)
    if progress:
        from dobcbf.progress import progress as progress_bar

        it = progress_bar(it, desc=f"deployed unicycle {policy}", unit="step")
    for k in it:
        u_rl = pol(k * model.dt, x)
        xm = measure(x, state_error, rng)
        if batch is not None:
            u, status, _ = batch.step(xm, u_rl)
        else:
            u, status, _ = filt.decide(xm, u_rl, cmds[0])
        changed += int(np.sum(status != "unchanged"))
        relaxed += int(np.sum(status == "infeasible_relaxed"))
        cmds = [u, cmds[0], cmds[1]]
        x, at_switch = delayed_batch(model, x, cmds, lat, lambda j: unicycle_disturbance(slip[j]))
        min_w = min(min_w, float(np.min(filt.value(at_switch))))
        min_clear = np.minimum(min_clear, filt.clearance(x[:, :2]))
    return {
        "model": "unicycle",
        "config": "robust",
        "policy": policy,
        "rollouts": n,
        "steps": steps,
        "seed": seed,
        "latency": [latency_min, latency],
        "state_error": None if state_error is None else list(map(float, state_error)),
        "disturbance": f"slip in [0, {UNICYCLE_SLIP_MAX}]",
        "recovery": False,
        "backend": backend,
        "claim": deployed_claim(None),
        "violations": int(np.sum(min_clear < 0)),
        "worst_h": float(np.min(min_clear)),
        "min_W_at_switch": min_w,
        "left_certified_set_at_switch": int(min_w < 0),
        "intervention_rate": changed / (n * steps),
        "relaxed_steps": relaxed,
        "sweep_seconds": time.perf_counter() - t0,
    }


def format_deployed_row(s: dict) -> str:
    lat = s["latency"]
    extra = (
        f"  track err {s['tracking_error_mean_m']:.3f} m" if "tracking_error_mean_m" in s else ""
    )
    flags = ""
    if "min_W_at_switch" in s:
        flags = f"  min W at a switch {s['min_W_at_switch']:+.4f}"
    if "flagged_rollouts" in s:
        ft = s["flag_time_median_s"]
        flags = f"  flagged {s['flagged_rollouts']}/{s['rollouts']}" + (
            f" (median {ft:.2f} s)" if ft is not None else ""
        )
    slew = ""
    if s.get("slew_rate") is not None:
        slew = f"  slew {_rates(s['slew_rate'])} N/s"
    why = s.get("claim", "inside").removeprefix("outside: ")
    claim = "" if why == "inside" else f"  OUTSIDE the filter's claim ({why})"
    left = s.get("left_certified_set_at_switch")
    left = "" if left is None or "min_W_at_switch" in s else f"  {left} switches outside S"
    return (
        f"{s['policy']:9s} latency [{lat[0]:.3f}, {lat[1]:.3f}] s{slew}  {s['disturbance']:22s} "
        f"recovery {'on ' if s['recovery'] else 'off'}  violations {s['violations']}/"
        f"{s['rollouts']}  worst h {s['worst_h']:+.4f}  interventions "
        f"{100 * s['intervention_rate']:.1f} %  relaxed {s['relaxed_steps']}{left}{flags}{extra}"
        f"{claim}"
    )


def _rates(rates) -> str:
    """A slew rate per input as written: one number when they are equal."""
    return f"{rates[0]:g}" if len(set(rates)) == 1 else ",".join(f"{v:g}" for v in rates)


def adversarial_search(
    sequences: int = 2000,
    generations: int = 5,
    segments: int = 8,
    steps: int = 400,
    seed: int = 0,
    latency: float = 0.0,
    latency_min: float = 0.0,
    state_error=None,
    progress: bool = True,
    backend: str = "c",
) -> dict:
    """Cross-entropy search over piecewise-constant rotor commands (``segments`` pieces over the
    rollout) for the sequence that brings the vehicle closest to leaving, against the filter in
    the deployed loop. At every step the disturbance is the worst of the class's extreme members
    for that step (loss 0 or max, drag 0 or max, wind at the box's outward corner: the member whose
    successor has the largest ``W``), a stronger adversary than any constant member (the
    certificate bounds every step over the whole class, so it covers a member that changes).
    Returns the worst found. ``backend`` as :func:`run_deployed_sweep`."""
    _check_backend(backend)
    model, rng = Quadrotor2D(), np.random.default_rng(seed)
    loop = {"latency": latency, "latency_min": latency_min, "state_error": state_error}
    filt = robust_filter(model, observer=False, **loop)
    dc = filt.params.disturbance
    # the member pushing outward hardest: loss 0 or max, drag 0 or max, wind at the corner of
    # the box pointing away from the centre (chosen per rollout and step)
    extremes = [(lam, c) for lam in (0.0, dc.thrust_loss_max) for c in (0.0, dc.drag_max)]
    pop = max(int(sequences) // int(generations), 8)
    mean, std = np.full(2 * segments, 1.0), np.full(2 * segments, 0.8)
    worst = {"h": math.inf}
    batch = CoreBatch(filt, pop) if backend == "c" else None
    # fixed starts: the search is over commands
    x0 = (batch.filter if batch is not None else filt).sample_certified(rng, pop)
    lat = _latencies(pop, latency, latency_min)
    gens = range(int(generations))
    if progress:
        from dobcbf.progress import progress as progress_bar

        gens = progress_bar(gens, desc="adversarial search", unit="generation")
    total, violations, relaxed = 0, 0, 0
    for _ in gens:
        genes = np.clip(mean + std * rng.standard_normal((pop, 2 * segments)), 0.0, 2.0)
        h_min, rel = _rollout_worst_member(
            model, filt, batch, x0, genes, segments, steps, lat, extremes, state_error, rng
        )
        total += pop
        violations += int(np.sum(h_min < 0))
        relaxed += rel
        i = int(np.argmin(h_min))
        if h_min[i] < worst["h"]:
            worst = {
                "h": float(h_min[i]),
                "commands": genes[i].reshape(segments, 2).tolist(),
                "x0": x0[i].tolist(),
            }
        elite = genes[np.argsort(h_min)[: max(pop // 10, 2)]]
        mean, std = elite.mean(0), np.maximum(elite.std(0), 0.05)
    return {
        "sequences": total,
        "violations": violations,
        "worst_h": worst["h"],
        "relaxed_steps": relaxed,
        "latency": [latency_min, latency],
        "state_error": None if state_error is None else list(map(float, state_error)),
        "backend": backend,
        "worst": worst,
    }


def _rollout_worst_member(
    model, filt, batch, x0, genes, segments, steps, lat, extremes, state_error, rng
):
    n, x = len(x0), x0.copy()
    if batch is not None:
        batch.reset(x0)  # hover held, as cmds below
    hover = np.full((n, 2), model.hover_thrust)
    cmds = [hover, hover, hover]
    r = model.safe_radius
    h_min = 0.5 * (r * r - x[:, 0] ** 2 - x[:, 1] ** 2)
    seg_len = max(steps // segments, 1)
    relaxed = 0
    for k in range(steps):
        s = min(k // seg_len, segments - 1)
        u_rl = genes[:, 2 * s : 2 * s + 2]
        xm = measure(x, state_error, rng)
        if batch is not None:
            u, status, _ = batch.step(xm, u_rl)
        elif filt.deployed:
            boxes = filt.deployed_boxes(xm, cmds[:2])
            u, status, _ = filter_inputs(filt, boxes.centre, u_rl, boxes=boxes)
        else:
            u, status, _ = filter_inputs(filt, xm, u_rl)
        relaxed += int(np.sum(status == "infeasible_relaxed"))
        cmds = [u, cmds[0], cmds[1]]
        best, best_w = x, np.full(n, -np.inf)
        wind = np.sign(x[:, :2]) * np.asarray(filt.params.disturbance.wind_max)
        for lam, c in extremes:
            m = {
                "thrust_loss": np.full(n, lam),
                "drag": np.full(n, c),
                "wind": wind,
                "rotor": np.zeros(n),
                "gust": np.zeros(n),
                "gust_start": np.full(n, np.inf),
            }
            nxt, _ = delayed_batch(
                model, x, cmds, lat, lambda j, m=m: batch_disturbance(model, m, j, 0.0)
            )
            w = filt.cert.value(nxt)
            pick = w > best_w
            best = np.where(pick[:, None], nxt, best)
            best_w = np.where(pick, w, best_w)
        x = best
        h_min = np.minimum(h_min, 0.5 * (r * r - x[:, 0] ** 2 - x[:, 1] ** 2))
    return h_min, relaxed


__all__ = ["OUT_OF_CLASS", "adversarial_search", "run_deployed_sweep", "simulate_step"]


def deployed_tables(folder) -> str:
    """Markdown tables of every deployed-loop summary under ``folder`` (the committed results'
    README is this function's output: ``python -m dobcbf.verify_deployed FOLDER``)."""
    import json
    from pathlib import Path

    rows, adv = [], []
    for f in sorted(Path(folder).rglob("summary-*deployed*.json")):
        data = json.loads(f.read_text())
        if "adversarial" in data:  # its one-rollout sweep is only the search's preamble
            adv.append(data["adversarial"])
        else:
            rows += data.get("results", [])
    head = (
        "| model | policy | latency [min, max] s | state error | slew N/s | disturbance | "
        "recovery | claim | rollouts | violations | worst h | interventions | relaxed steps | "
        "other |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        other = []
        if "tracking_error_mean_m" in r:
            other.append(f"track err {r['tracking_error_mean_m']:.3f} m")
        if "min_W_at_switch" in r:
            other.append(f"min W at a switch {r['min_W_at_switch']:+.4f}")
        if r.get("flagged_rollouts") is not None:
            ft = r.get("flag_time_median_s")
            other.append(
                f"flagged {r['flagged_rollouts']}/{r['rollouts']}"
                + (f", median {ft:.2f} s" if ft is not None else "")
            )
        if r.get("left_certified_set_at_switch") and "min_W_at_switch" not in r:
            other.append(f"{r['left_certified_set_at_switch']} switches outside S")
        if r.get("actuator_lag_max") is not None:
            other.append(f"command - applied up to {r['actuator_lag_max']:.2f} N")
        err = "yes" if r.get("state_error") else "-"
        slew = "-" if r.get("slew_rate") is None else _rates(r["slew_rate"])
        claim = r.get("claim") or deployed_claim(r["disturbance"], r.get("slew_rate"))
        lat = r["latency"]
        lines.append(
            f"| {r['model']} | {r['policy']} | [{lat[0]:g}, {lat[1]:g}] | {err} | {slew} | "
            f"{r['disturbance']} | {'on' if r.get('recovery') else 'off'} | {claim} | "
            f"{r['rollouts']} | "
            f"{r['violations']} | {r['worst_h']:+.4f} | {100 * r['intervention_rate']:.1f} % | "
            f"{r['relaxed_steps']} | {'; '.join(other)} |"
        )
    if adv:
        lines += [
            "",
            "| adversarial search | sequences | violating | worst h | relaxed steps |",
            "|---|---|---|---|---|",
        ]
        for a in adv:
            lat = a["latency"]
            err = ", state error" if a.get("state_error") else ""
            lines.append(
                f"| latency [{lat[0]:g}, {lat[1]:g}] s{err} | {a['sequences']} | "
                f"{a['violations']} | {a['worst_h']:+.4f} | {a['relaxed_steps']} |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    print(deployed_tables(sys.argv[1] if len(sys.argv) > 1 else "results/deployed"), end="")
