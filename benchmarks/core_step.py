"""Time ``DobCbfFilter.for_model(Quadrotor2D()).step`` (the compiled core, ``dobcbf.core``)
against a bare piqp solve, in the ideal loop and with ``latency = 0.01`` s (one step).

For each command source, a closed loop of the filter ``for_model`` returns (default: the
robust quadrotor, the quadrotor's default configuration); each ``step`` is timed from Python
(the whole call: checks, ctypes, the C step, building ``info``), split into steps that pass
the command unchanged and steps that intervene. Interleaved with it, in the same process, one
bare piqp solve (dense, set-up + solve) of a 2-variable QP: the box and one row, drawn at
random so that it binds, as in ``benchmarks/filter_step.py``. With ``--separate`` the filter's
loop runs alone (only the plant step between calls, as in a user's loop) and the piqp solves
after it, in the same process: the interleaved solve evicts the filter's code and data from the
caches between calls. Targets (issue 16): median at most 4x the piqp solve, also when
intervening, and at most 10 us.

    python benchmarks/core_step.py [--steps 4000] [--config robust|paper|nominal]
                                   [--latency 0.0 0.01] [--backend c|python] [--separate]
                                   [--binding extension|ctypes]

``--binding ctypes`` steps the compiled core through its ctypes path instead of the
``dobcbf._stepper`` extension (what the library did before it), for the ratio between the two.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import piqp

from dobcbf.controllers import QuadrotorOutward, QuadrotorPdTracker, RandomCommand
from dobcbf.deployed import delayed_step
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, simulate_step


def piqp_solver() -> piqp.DenseSolver:
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    return solver


def bare_piqp_us(solver, rng) -> float:
    """One set-up + solve of min 1/2 |u - u_ref|^2 s.t. a.u + b >= 0, 0 <= u <= 2."""
    u_ref = rng.uniform(0.0, 2.0, 2)
    a = rng.normal(size=2)
    b = -float(a @ u_ref) - 0.1  # u_ref violates the row by 0.1: the row binds
    P = np.asfortranarray(np.eye(2))
    G = np.asfortranarray(-a[None, :])
    t0 = time.perf_counter()
    h_l, h_u, lo, hi = np.full(1, -np.inf), np.array([b]), np.zeros(2), np.full(2, 2.0)
    solver.setup(P, -u_ref, None, None, G, h_l, h_u, lo, hi)
    solver.solve()
    return (time.perf_counter() - t0) * 1e6


def bench(
    controller,
    steps: int,
    config: str,
    latency: float = 0.0,
    backend="c",
    seed: int = 0,
    separate: bool = False,
    binding: str = "extension",
):
    model = Quadrotor2D()
    kw = {"latency": latency, "latency_min": latency} if latency else {}
    filt = DobCbfFilter.for_model(model, config, backend=backend, **kw)
    if filt.backend != backend:
        raise SystemExit(f"for_model built the {filt.backend} backend: {filt.core_refused}")
    if backend == "c" and binding == "ctypes":
        filt._fast = None  # CoreFilter.step then takes its ctypes path
    elif backend == "c" and filt._fast is None:
        raise SystemExit("dobcbf._stepper is not built: reinstall the package (pip install -e .)")
    solver, rng = piqp_solver(), np.random.default_rng(seed)
    x0 = np.array([0.05, 0.1, 0.0, 0.3, -0.2, 0.5])  # moving, as in the run
    x = x0.copy()
    filt.reset(x)
    passed, intervened, piqp_us = [], [], []
    cmds = [np.full(2, model.hover_thrust)] * 3
    for k in range(steps):
        u_rl = controller(k * model.dt, x)
        t0 = time.perf_counter()
        u, info = filt.step(x, u_rl)
        us = (time.perf_counter() - t0) * 1e6
        (passed if info["status"] == "unchanged" else intervened).append(us)
        if not separate:
            piqp_us.append(bare_piqp_us(solver, rng))
        cmds = [u, cmds[0], cmds[1]]
        if latency:
            x = delayed_step(model, x[None], [c[None] for c in cmds], latency)[0]
        else:
            x = simulate_step(model, x, u)
        if not np.all(np.isfinite(x)) or np.any(np.abs(x[:2]) > 3.0):
            x = x0.copy()
            filt.reset(x)
            cmds = [np.full(2, model.hover_thrust)] * 3
    if separate:
        piqp_us = [bare_piqp_us(solver, rng) for _ in range(steps)]
    return np.array(passed), np.array(intervened), np.array(piqp_us)


def _fmt(a: np.ndarray) -> str:
    if a.size == 0:
        return f"{'-':>7} {'-':>7} {0:>6}"
    return f"{np.median(a):7.2f} {np.percentile(a, 99):7.2f} {a.size:6d}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--config", default="robust", choices=("robust", "paper", "nominal"))
    p.add_argument(
        "--latency",
        type=float,
        nargs="+",
        default=[0.0, 0.01],
        help="loops to time: 0 (ideal) and/or a latency = latency_min in s",
    )
    p.add_argument("--backend", default="c", choices=("c", "python"))
    p.add_argument(
        "--separate",
        action="store_true",
        help="time the filter's loop alone, then the piqp solves (default: interleaved)",
    )
    p.add_argument(
        "--binding",
        default="extension",
        choices=("extension", "ctypes"),
        help="--backend c: step through the dobcbf._stepper extension (default) or ctypes",
    )
    args = p.parse_args()
    if args.latency != [0.0] and args.config != "robust":
        p.error("--latency applies to --config robust (the certificate of the deployed loop)")
    model = Quadrotor2D()
    cases = {
        "tracking": QuadrotorPdTracker(model),
        "outward": QuadrotorOutward(model),
        "random": RandomCommand(model, seed=0),
    }
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(
        f"for_model(Quadrotor2D(), {args.config!r}, backend={args.backend!r}).step "
        + (f"({args.binding}) " if args.backend == "c" else "")
        + "vs a bare "
        "piqp solve, us: median p99 count; ratios of medians (p99s); "
        + ("loops timed apart" if args.separate else "interleaved")
    )
    head = f"{'latency':<7} {'commands':<9} {'all':>22} {'unchanged':>22} {'intervening':>22}"
    print(head + f" {'piqp':>16} {'all/piqp':>13} {'interv/piqp':>13}")
    for latency in args.latency:
        for name, ctrl in cases.items():
            passed, interv, pq = bench(
                ctrl,
                args.steps,
                args.config,
                latency,
                args.backend,
                separate=args.separate,
                binding=args.binding,
            )
            both = np.concatenate([passed, interv])
            pm, p99 = np.median(pq), np.percentile(pq, 99)
            ratio = f"{np.median(both) / pm:5.2f} ({np.percentile(both, 99) / p99:5.2f})"
            ratio_i = (
                f"{np.median(interv) / pm:5.2f} ({np.percentile(interv, 99) / p99:5.2f})"
                if interv.size
                else "-"
            )
            cols = [f"{latency:<7g} {name:<9}", f"{_fmt(both):>22}", f"{_fmt(passed):>22}"]
            cols += [f"{_fmt(interv):>22}", f"{pm:7.2f} {p99:8.2f}", f"{ratio:>13}"]
            print(" ".join(cols) + f" {ratio_i:>13}")
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
