"""``dobcbf verify``: a vectorised closed-loop sweep of a safety filter configuration.

Thousands of rollouts from random certified initial states, each under its own random member of
the disturbance class, driven by a policy (``random``, ``outward``, ``tracking``). The plant is
integrated for the whole batch at once (RK4, numpy); the robust quadrotor filter decides for the
whole batch at once too (:func:`dobcbf.robust.filter_inputs`, the function its ``step`` calls),
the paper and nominal configurations step one :class:`~dobcbf.filter.DobCbfFilter` per rollout
(nominal: the same barriers without any disturbance estimate, for contrast). A few rollouts
(``--timing-rollouts``) always go through the per-instance ``step`` to time it (and, for the robust
filter, to check that ``step`` and the batch agree). Prints and writes (JSON + PNG) violations,
the worst barrier value, the intervention rate, the filter time per step and, for the tracking
policy, the tracking error. ``--check-barrier`` adds the gridded validity check.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from dobcbf.barriers import paper_barriers
from dobcbf.controllers import (
    QuadrotorOutward,
    QuadrotorPdTracker,
    UnicycleAdversarial,
    UnicycleGoalSeeker,
    quadrotor_reference,
)
from dobcbf.filter import CONFIGS as FILTER_CONFIGS
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step
from dobcbf.robust import DisturbanceClass, RobustQuadrotorFilter, filter_inputs
from dobcbf.verify_deployed import BACKENDS, OUT_OF_CLASS

MODELS = ("quadrotor2d", "unicycle")
POLICIES = ("random", "outward", "tracking")
CONFIGS = FILTER_CONFIGS  # dobcbf.filter's registry; nominal: the same CBF without an estimate
UNICYCLE_SLIP_MAX = 0.4  # loss-of-traction class of the unicycle: slip in [0, 0.4]
UNICYCLE_CERT_EVERY = 10  # steps between checks of whether a unicycle rollout left its start set


# ---- disturbance class members, batched --------------------------------------------------------
def quadrotor_disturbance(model: Quadrotor2D, members: dict):
    """``d(x, u)`` of a batch whose row ``b`` has its own thrust loss, drag and wind."""
    lam, drag, wind = members["thrust_loss"], members["drag"], members["wind"]
    k = model.arm / model.inertia

    def d(x, u):
        out = np.zeros_like(x)
        loss = -lam * (u[..., 0] + u[..., 1]) / model.mass
        th, vx, vz = x[..., 2], x[..., 3], x[..., 4]
        out[..., 3] = -np.sin(th) * loss - drag * vx * np.abs(vx) + wind[:, 0]
        out[..., 4] = np.cos(th) * loss - drag * vz * np.abs(vz) + wind[:, 1]
        out[..., 5] = -lam * (u[..., 1] - u[..., 0]) * k
        return out

    return d


def unicycle_disturbance(slip: np.ndarray):
    """``d(x, u)`` of a batch of unicycles, row ``b`` with loss of traction ``slip[b]``."""

    def d(x, u):
        th = x[..., 2]
        dm = -slip * np.cos(th)
        return np.stack([dm * np.cos(th), dm * np.sin(th), np.zeros_like(th)], -1)

    return d


# ---- initial states ----------------------------------------------------------------------------
def initial_states(model, rng: np.random.Generator, size: int, robust=None) -> np.ndarray:
    """Random certified initial states: for the quadrotor inside the robust certified set
    (which lies inside the paper's ``h >= 0``, so both configurations start from the same
    states); for the unicycle poses in the arena inside the filter's
    :meth:`~dobcbf.filter.DobCbfFilter.certified_set` (the first step's QP is feasible) with
    every barrier ``h >= 0.05`` (a 0.05 buffer for the 0.2 s sampling: the rows constrain the
    continuous-time derivative only). The unicycle's robust configuration is its paper one, so
    both start from the same states."""
    if isinstance(model, Quadrotor2D):
        from dobcbf.robust import sample_certified_states

        cert = robust.cert if robust is not None else RobustQuadrotorFilter(model).cert
        return sample_certified_states(cert, rng, size)
    filt = DobCbfFilter.for_model(model, config="paper")
    out: list[np.ndarray] = []
    while len(out) < size:
        n = 4 * (size - len(out)) + 16
        xs = np.column_stack(
            [
                rng.uniform(model.x_min[0], model.x_max[0], n) * 0.9,
                rng.uniform(model.x_min[1], model.x_max[1], n) * 0.9,
                rng.uniform(-math.pi, math.pi, n),
            ]
        )
        h = np.min(np.stack([b.h(xs) for b in filt.barriers], -1), -1)
        for x in xs[h >= 0.05]:  # the cheap test first, the QP only on what passes it
            if len(out) < size and filt.certified_set(x):
                out.append(x)
    return np.array(out)


# ---- policies ----------------------------------------------------------------------------------
def batch_policy(model, name: str, size: int, rng: np.random.Generator):
    """``policy(t, X) -> U`` for a batch. ``random``: uniform in the input box; ``outward``:
    the scripted adversary (quadrotor: tilt outwards and climb; unicycle: at the nearest
    obstacle); ``tracking``: the quadrotor's PD tracker of the paper's reference, the
    unicycle's goal seeker."""
    if name == "random":
        return lambda t, X: rng.uniform(model.u_min, model.u_max, (len(X), model.m))
    quad = isinstance(model, Quadrotor2D)
    if name == "outward":
        ctrl = QuadrotorOutward(model) if quad else UnicycleAdversarial(model)
    elif name == "tracking":
        ctrl = QuadrotorPdTracker(model) if quad else UnicycleGoalSeeker(model)
    else:
        raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")
    return lambda t, X: np.array([ctrl(t, x) for x in X])


def safe_values(model, X: np.ndarray) -> np.ndarray:
    """The safe-set value the sweep counts violations of (< 0: outside): the keep-in disc
    ``0.5 (r^2 - |p|^2)`` (quadrotor), the paper's barriers with margin (unicycle)."""
    if isinstance(model, Quadrotor2D):
        r = model.safe_radius
        return 0.5 * (r * r - X[:, 0] ** 2 - X[:, 1] ** 2)
    return np.min(np.stack([b.h(X) for b in paper_barriers(model)], -1), -1)


# ---- the sweep ---------------------------------------------------------------------------------
def run_sweep(
    model_name: str,
    config: str,
    policy: str,
    samples: int,
    steps: int | None = None,
    seed: int = 0,
    timing_rollouts: int = 20,
    chunk: int = 2500,
    keep_worst: int = 5,
    progress: bool = True,
) -> dict:
    """One closed-loop sweep; returns the summary dict (plus ``worst_paths`` for the figure)."""
    if model_name not in MODELS:
        raise ValueError(f"unknown model {model_name!r}; choose one of {', '.join(MODELS)}")
    if config not in CONFIGS:
        raise ValueError(f"unknown config {config!r}; choose one of {', '.join(CONFIGS)}")
    if int(samples) < 1:
        raise ValueError(f"samples must be >= 1, got {samples!r}")
    quad = model_name == "quadrotor2d"
    model = Quadrotor2D() if quad else Unicycle()
    steps = (400 if quad else 400) if steps is None else int(steps)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps!r}")
    rng = np.random.default_rng(seed)
    B = int(samples)
    # the batch decision (filter_inputs) reads the reference's internals: backend="python"
    robust = (
        DobCbfFilter.for_model(model, config=config, backend="python")
        if quad and config == "robust"
        else None
    )
    if not quad and config == "robust":  # the unicycle's certificate has its own set
        X = DobCbfFilter.for_model(model, config="robust").sample_certified(rng, B)
    else:
        X = initial_states(model, rng, B, robust)
    if quad:
        dclass = DisturbanceClass() if robust is None else robust.params.disturbance
        members = dclass.sample(rng, B)
        dist = quadrotor_disturbance(model, members)
        dist_desc = {
            "thrust_loss": [0.0, dclass.thrust_loss_max],
            "drag": [0.0, dclass.drag_max],
            "wind_abs_max": list(dclass.wind_max),
        }
    else:
        members = {"slip": rng.uniform(0.0, UNICYCLE_SLIP_MAX, B)}
        dist = unicycle_disturbance(members["slip"])
        dist_desc = {"slip": [0.0, UNICYCLE_SLIP_MAX]}
    pol = batch_policy(model, policy, B, rng)
    K = min(int(timing_rollouts), B)
    per_instance = robust is None  # paper, nominal: one filter object per rollout
    n_inst = B if per_instance else K

    def make():
        return DobCbfFilter.for_model(model, config=config)

    filters = [make() for _ in range(n_inst)]
    for i, f in enumerate(filters):
        f.reset(X[i])
    worst_h = safe_values(model, X)
    min_h = worst_h.copy()
    interventions = np.zeros(B)
    active_steps = np.zeros(B)
    modification = np.zeros(B)
    infeasible = np.zeros(B, int)
    first_infeasible = 0
    infeasible_h, infeasible_slack = math.inf, 0.0  # where relaxed steps happened, how badly
    track_err = np.zeros(B)
    certified_left = np.zeros(B, bool)
    checker = None if quad else DobCbfFilter.for_model(model, config=config)
    active = np.ones(B, bool)
    paths = np.zeros((steps + 1, B, 2), np.float32)
    paths[0] = X[:, :2]
    step_us, mismatch = [], 0.0
    t0 = time.perf_counter()
    it = range(steps)
    if progress:
        from dobcbf.progress import progress as bar  # plain lines when piped

        it = bar(it, desc=f"{model_name} {config} {policy}", unit="step", leave=False)
    for k in it:
        t = k * model.dt
        U_rl = pol(t, X)
        U = U_rl.copy()
        status = np.full(B, "unchanged", dtype=object)
        slack = np.zeros(B)  # the relaxation each per-instance step needed (0: feasible)
        if robust is not None:
            idx = np.nonzero(active)[0]
            for s in range(0, len(idx), chunk):
                j = idx[s : s + chunk]
                U[j], status[j], _ = filter_inputs(robust, X[j], U_rl[j])
        for i in range(n_inst):
            if not active[i]:
                continue
            u_i, info = filters[i].step(X[i], U_rl[i])
            step_us.append(info["step_us"])
            if robust is not None:
                mismatch = max(mismatch, float(np.max(np.abs(u_i - U[i]))))
            U[i], status[i], slack[i] = u_i, info["status"], info["slack"]
        active_steps += active
        interventions += (status != "unchanged") & active
        relaxed = (status == "infeasible_relaxed") & active
        infeasible += relaxed
        if k == 0:
            first_infeasible = int(np.sum(relaxed))
        if np.any(relaxed):
            infeasible_h = min(infeasible_h, float(np.min(safe_values(model, X[relaxed]))))
            infeasible_slack = max(infeasible_slack, float(np.max(slack[relaxed])))
        modification += np.linalg.norm(U - U_rl, axis=1) * active
        Xn = simulate_step(model, X, U, disturbance=dist)
        X = np.where(active[:, None], Xn, X)
        h = safe_values(model, X)
        min_h = np.minimum(min_h, h)
        if quad:
            p_ref, _, _ = quadrotor_reference((k + 1) * model.dt)
            track_err += np.hypot(X[:, 0] - p_ref[0], X[:, 1] - p_ref[1]) * active
            if robust is not None:
                certified_left |= ~robust.cert.contains(X)
        elif (k + 1) % UNICYCLE_CERT_EVERY == 0:
            # The unicycle's certified set is a start condition, not an invariant: record how
            # many rollouts are found outside it (checked every few steps: one QP per state).
            for i in np.nonzero(active & ~certified_left)[0]:
                certified_left[i] = not checker.certified_set(X[i])
        # A rollout that has left the safe set counts as violated: stop integrating it (saves
        # time and avoids overflow); its worst h is the value at its first violating step.
        active &= np.all(np.isfinite(X), 1) & (min_h >= 0.0)
        paths[k + 1] = X[:, :2]
    seconds = time.perf_counter() - t0
    violated = min_h < 0.0
    order = np.argsort(min_h)[:keep_worst]
    su = np.array(step_us) if step_us else np.array([np.nan])
    summary = {
        "model": model_name,
        "config": config,
        "policy": policy,
        "rollouts": B,
        "steps": steps,
        "seed": seed,
        "disturbance_class": dist_desc,
        "violations": int(np.sum(violated)),
        "violation_rate": float(np.mean(violated)),
        "worst_h": float(np.min(min_h)),
        # rates over the steps actually run (a violating rollout stops at its first violation)
        "intervention_rate": float(np.sum(interventions) / np.sum(active_steps)),
        "mean_modification": float(np.sum(modification) / np.sum(active_steps)),
        "infeasible_steps": int(np.sum(infeasible)),
        # relaxed QPs: how many rollouts, how many at their first step (the certified set's
        # premise), the lowest safe value and the largest relaxation seen at one
        "infeasible_rollouts": int(np.sum(infeasible > 0)),
        "first_step_infeasible": first_infeasible,
        "infeasible_min_h": infeasible_h if math.isfinite(infeasible_h) else None,
        "infeasible_max_slack": infeasible_slack if per_instance else None,
        "filter_step_us_median": float(np.median(su)),
        "filter_step_us_p99": float(np.percentile(su, 99)),
        "timed_steps": int(len(step_us)),
        "sweep_seconds": seconds,
    }
    if quad:
        summary["tracking_error_mean_m"] = float(np.sum(track_err) / np.sum(active_steps))
        if robust is not None:
            summary["left_certified_set"] = int(np.sum(certified_left))
            summary["step_vs_batch_max_diff"] = mismatch
    else:
        summary["left_certified_set"] = int(np.sum(certified_left))
        summary["certified_checked_every_steps"] = UNICYCLE_CERT_EVERY
    summary["worst_paths"] = paths[:, order, :].transpose(1, 0, 2).tolist()
    summary["worst_h_of_paths"] = min_h[order].tolist()
    return summary


# ---- output ------------------------------------------------------------------------------------
def format_row(s: dict) -> str:
    extra = ""
    if "tracking_error_mean_m" in s and s["policy"] == "tracking":
        extra = f"  track err {s['tracking_error_mean_m']:.3f} m"
    return (
        f"{s['model']:<11} {s['config']:<6} {s['policy']:<8} {s['rollouts']:>6} rollouts  "
        f"violations {s['violations']:>5} ({100 * s['violation_rate']:5.1f}%)  "
        f"worst h {s['worst_h']:+.4f}  interventions {100 * s['intervention_rate']:5.1f}%  "
        f"step {s['filter_step_us_median']:.0f}/{s['filter_step_us_p99']:.0f} us (med/p99)"
        f"{extra}"
    )


def plot_worst(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = sorted({r["config"] for r in results}, key=CONFIGS.index)
    policies = sorted({r["policy"] for r in results}, key=POLICIES.index)
    fig, axes = plt.subplots(
        len(configs),
        len(policies),
        squeeze=False,
        figsize=(4.2 * len(policies), 4.0 * len(configs)),
    )
    for r in results:
        ax = axes[configs.index(r["config"])][policies.index(r["policy"])]
        if r["model"] == "quadrotor2d":
            model = Quadrotor2D()
            th = np.linspace(0, 2 * math.pi, 200)
            ax.plot(
                model.safe_radius * np.cos(th),
                model.safe_radius * np.sin(th),
                "k-",
                lw=1.5,
                label="safe disc",
            )
            if r["config"] == "robust":
                rb = RobustQuadrotorFilter(model).cert
                a = np.append(rb.phi, rb.phi[0]) + math.pi / rb.params.facets
                rr = rb.rho / math.cos(math.pi / rb.params.facets)
                ax.plot(rr * np.cos(a), rr * np.sin(a), "g--", lw=1, label="certified polygon")
            lim = 1.6 * model.safe_radius
        else:
            model = Unicycle()
            for ox, oy, orad in model.obstacles:
                ax.add_patch(plt.Circle((ox, oy), orad, color="0.6"))
                ax.add_patch(plt.Circle((ox, oy), 1.2 * orad, fill=False, ls="--", color="k"))
            lim = 3.2
        for pth, h in zip(r["worst_paths"], r["worst_h_of_paths"]):
            pth = np.asarray(pth)
            ax.plot(pth[:, 0], pth[:, 1], lw=1, label=f"h_min={h:+.3f}")
            ax.plot(pth[0, 0], pth[0, 1], "o", ms=3, color="k")
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_title(f"{r['config']} / {r['policy']}: {r['violations']} of {r['rollouts']} left")
        ax.legend(fontsize=6, loc="lower right")
    fig.suptitle(f"dobcbf verify: the {len(results[0]['worst_paths'])} worst rollouts per cell")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def register(sub) -> None:
    p = sub.add_parser(
        "verify",
        help="vectorised closed-loop sweep of a filter configuration (violations, timing)",
        description=__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--model", choices=MODELS, default="quadrotor2d")
    p.add_argument("--samples", type=int, default=1000, help="rollouts per config and policy")
    p.add_argument(
        "--policy",
        choices=(*POLICIES, "flip", "all"),
        default="all",
        help="flip: one rotor full, the other off (deployed-loop sweeps only)",
    )
    p.add_argument("--config", choices=(*CONFIGS, "all"), default="all")
    p.add_argument("--steps", type=int, default=400, help="steps per rollout")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--timing-rollouts",
        type=int,
        default=20,
        help="rollouts run through the per-instance step() and timed",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/verify"),
        help="output directory (runs/ is gitignored)",
    )
    p.add_argument(
        "--check-barrier",
        action="store_true",
        help="also run the gridded validity check of the certificate",
    )
    p.add_argument(
        "--grid", choices=("coarse", "fine"), default="fine", help="resolution of --check-barrier"
    )
    p.add_argument(
        "--layer-samples",
        type=int,
        default=0,
        help="--check-barrier also at this many random layer states",
    )
    p.add_argument("--no-sweep", action="store_true", help="only --check-barrier")
    p.add_argument("--merge", action="store_true", help="combine the per-run summaries in --out")
    g = p.add_argument_group(
        "the loop as deployed (robust quadrotor)",
        "any of these runs dobcbf.verify_deployed: each rollout has its own constant latency in "
        "[--latency-min, --latency] (both ends included), measurements off by up to "
        "--state-error, and a class member or a named --disturbance outside the class",
    )
    g.add_argument(
        "--latency",
        type=float,
        default=argparse.SUPPRESS,
        help="s from measurement to the command acting, at most 2 dt (0.02)",
    )
    g.add_argument(
        "--latency-min",
        type=float,
        default=0.0,
        help="s, the least latency the loop can have (= --latency: a known delay)",
    )
    g.add_argument(
        "--state-error",
        type=_floats,
        default=argparse.SUPPRESS,
        help="per-state bound on |measured - true|: six comma-separated numbers",
    )
    g.add_argument(
        "--slew-rate",
        type=_slew_rates,
        default=argparse.SUPPRESS,
        metavar="R",
        help="N/s: the rotors follow each command at most this fast (one rate, or one per rotor "
        "comma-separated). OUTSIDE the filter's claim (it does not model a slew limit): measures "
        "how the guarantee fails there",
    )
    g.add_argument(
        "--disturbance",
        choices=sorted(OUT_OF_CLASS),
        default=argparse.SUPPRESS,
        help="a named disturbance outside the class (with and without recovery)",
    )
    g.add_argument(
        "--adversarial",
        type=int,
        default=0,
        metavar="N",
        help="also search N command sequences (cross-entropy) for the worst case",
    )
    g.add_argument(
        "--backend",
        choices=BACKENDS,
        default="c",
        help="who decides: the compiled core (one call per step for the whole batch) or the "
        "numpy reference (the same decisions, slower)",
    )
    p.set_defaults(func=_main)


def _floats(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None
    if len(vals) != 6:
        raise argparse.ArgumentTypeError(f"expected six numbers (one per state), got {len(vals)}")
    return vals


def _slew_rates(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a slew rate in N/s or one per rotor, comma-separated, got {text!r}"
        ) from None
    if len(vals) not in (1, 2) or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(
            f"expected one or two (one per rotor) finite rates > 0 in N/s, got {text!r}"
        )
    return vals


GRIDS = {
    "coarse": {"directions": 12, "speeds": 5, "attitudes": 5, "rates": 5},
    "fine": {"directions": 24, "speeds": 9, "attitudes": 7, "rates": 7},
}


def merge_summaries(out: Path, model: str) -> Path:
    """Combine the ``summary-<model>-<config>-<policy>.json`` runs in ``out`` into
    ``summary-<model>.json`` and ``worst-<model>.png``."""
    runs, validity = {}, None
    for f in sorted(out.glob(f"summary-{model}-*.json")):
        data = json.loads(f.read_text())
        for r in data["results"]:
            runs[(r["config"], r["policy"])] = r
        validity = data.get("validity", validity)
    if not runs:
        raise FileNotFoundError(f"no summary-{model}-*.json in {out}")
    rows = [
        runs[k] for k in sorted(runs, key=lambda k: (CONFIGS.index(k[0]), POLICIES.index(k[1])))
    ]
    plot_worst(rows, out / f"worst-{model}.png")
    merged = {"model": model, "results": rows}
    if validity is not None:
        merged["validity"] = validity
    path = out / f"summary-{model}.json"
    path.write_text(json.dumps(merged, indent=1) + "\n")
    for r in rows:
        print(format_row(r))
    return path


def _deployed_main(args) -> int:
    """The deployed-loop sweeps (:mod:`dobcbf.verify_deployed`)."""
    from dobcbf.verify_deployed import adversarial_search, format_deployed_row, run_deployed_sweep

    if args.model != "quadrotor2d":
        if args.disturbance or args.adversarial or args.slew_rate:
            raise ValueError("--disturbance, --adversarial and --slew-rate apply to the quadrotor")
        return _deployed_unicycle_main(args)
    if args.slew_rate and (args.adversarial or args.check_barrier):
        raise ValueError(
            "--slew-rate runs the random and scripted sweeps only: the adversarial search and "
            "--check-barrier work on the filter's certificate, which does not model a slew limit"
        )
    if args.config not in ("robust", "all"):
        raise ValueError("the deployed-loop sweeps run the robust configuration (--config robust)")
    latency = 0.0 if args.latency is None else args.latency
    loop = {"latency": latency, "latency_min": args.latency_min, "state_error": args.state_error}
    args.out.mkdir(parents=True, exist_ok=True)
    policies = (*POLICIES, "flip") if args.policy == "all" else (args.policy,)
    out = {"model": args.model, "loop": {**loop, "slew_rate": args.slew_rate}, "results": []}
    if args.check_barrier:  # the deployed certificate's own check (boxes, bound, existence)
        from dobcbf.validity import check_deployed_validity, format_deployed_report

        if args.disturbance:
            raise ValueError("--check-barrier checks the declared class; drop --disturbance")
        filt = DobCbfFilter.for_model(Quadrotor2D(), config="robust", backend="python", **loop)
        if not filt.deployed:
            raise ValueError(
                "--check-barrier of the deployed loop needs --latency or --state-error"
            )
        rep = check_deployed_validity(filt, np.random.default_rng(args.seed))
        print(format_deployed_report(rep))
        out["validity"] = rep.summary()
    if args.no_sweep and not args.check_barrier:
        raise ValueError("--no-sweep needs --check-barrier")
    for policy in () if args.no_sweep else policies:
        for rec in (False, True) if args.disturbance else (True,):
            s = run_deployed_sweep(
                policy,
                args.samples,
                args.steps,
                args.seed,
                disturbance=args.disturbance,
                recovery=rec,
                backend=args.backend,
                slew_rate=args.slew_rate,
                **loop,
            )
            print(format_deployed_row(s), flush=True)
            out["results"].append(s)
    if args.adversarial:
        adv = adversarial_search(
            args.adversarial, seed=args.seed, steps=args.steps, backend=args.backend, **loop
        )
        print(
            f"adversarial search: {adv['sequences']} sequences, {adv['violations']} violating, "
            f"worst h {adv['worst_h']:+.4f}, relaxed steps {adv['relaxed_steps']}"
        )
        out["adversarial"] = adv
    tag = f"deployed-l{latency:g}-lmin{args.latency_min:g}"
    tag += "-err" if args.state_error else ""
    tag += f"-slew{'x'.join(f'{v:g}' for v in args.slew_rate)}" if args.slew_rate else ""
    tag += f"-{args.disturbance}" if args.disturbance else ""
    path = args.out / f"summary-{args.model}-{tag}-{args.policy}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


def _deployed_unicycle_main(args) -> int:
    from dobcbf.verify_deployed import format_deployed_row, run_deployed_unicycle

    latency = 0.0 if args.latency is None else args.latency
    args.out.mkdir(parents=True, exist_ok=True)
    out = {"model": args.model, "results": []}
    for policy in POLICIES if args.policy == "all" else (args.policy,):
        s = run_deployed_unicycle(
            policy,
            args.samples,
            args.steps,
            args.seed,
            latency,
            args.latency_min,
            args.state_error,
            backend=args.backend,
        )
        print(format_deployed_row(s), flush=True)
        out["results"].append(s)
    tag = f"deployed-l{latency:g}-lmin{args.latency_min:g}" + ("-err" if args.state_error else "")
    path = args.out / f"summary-unicycle-{tag}-{args.policy}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


def _main(args) -> int:
    for name in ("latency", "state_error", "disturbance", "slew_rate"):  # no default in --help
        if not hasattr(args, name):
            setattr(args, name, None)
    if args.policy == "flip" and args.latency is None and args.state_error is None:
        args.latency = 0.0  # the flip policy is a deployed-loop sweep
    deployed = args.latency is not None or args.state_error is not None
    deployed = deployed or args.slew_rate is not None
    if (deployed or args.disturbance or args.adversarial) and not args.merge:
        return _deployed_main(args)
    if args.merge:
        path = merge_summaries(args.out, args.model)
        print(f"wrote {path} and {args.out / f'worst-{args.model}.png'}")
        return 0
    if args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    if args.layer_samples < 0:
        raise ValueError(f"--layer-samples must be >= 0, got {args.layer_samples}")
    if args.no_sweep and not args.check_barrier:
        raise ValueError("--no-sweep needs --check-barrier")
    args.out.mkdir(parents=True, exist_ok=True)
    out = {"model": args.model, "results": []}
    if args.check_barrier:
        if args.model != "quadrotor2d":
            raise ValueError("--check-barrier applies to the robust quadrotor certificate only")
        from dobcbf.validity import check_validity, format_report, random_boundary_layer

        filt = DobCbfFilter.for_model(Quadrotor2D(), config="robust", backend="python")
        rep = check_validity(filt, progress=True, **GRIDS[args.grid])
        print(format_report(rep))
        out["validity"] = {"grid": args.grid, **GRIDS[args.grid], **rep.summary()}
        if args.layer_samples > 0:
            xs = random_boundary_layer(filt, np.random.default_rng(args.seed), args.layer_samples)
            rnd = check_validity(filt, states=xs, progress=True)
            print("random layer: " + format_report(rnd))
            out["validity"]["random_layer"] = {
                "drawn": args.layer_samples,
                "seed": args.seed,
                **rnd.summary(),
            }
    if not args.no_sweep:
        configs = CONFIGS if args.config == "all" else (args.config,)
        policies = POLICIES if args.policy == "all" else (args.policy,)
        sweep = (args.samples, args.steps, args.seed, args.timing_rollouts)
        for config in configs:
            for policy in policies:
                s = run_sweep(args.model, config, policy, *sweep)
                print(format_row(s), flush=True)
                out["results"].append(s)
    tag = f"{args.model}-{args.config}-{args.policy}"
    if not args.no_sweep:
        plot_worst(out["results"], args.out / f"worst-{tag}.png")
    json_path = args.out / f"summary-{tag}.json"
    json_path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {json_path}")
    return 0
