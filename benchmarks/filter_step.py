"""Time one ``DobCbfFilter.step`` (observer update + rows + QP) for each shipped model.

Commands come from closed-loop runs that make the filter intervene, so both the fast path
(command already safe, no QP) and the QP path are timed; the split is printed. Baseline in the
same process: one bare piqp solve of the same QP, so the ratio shows the filter's own overhead.

    python benchmarks/filter_step.py [--steps 4000] [--config paper]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import piqp

from dobcbf.controllers import QuadrotorPdTracker, RandomCommand, UnicycleAdversarial
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step


def _stats(samples_us):
    a = np.asarray(samples_us)
    return np.median(a), np.percentile(a, 99), len(a)


def bench(model, controller, x0, steps, config):
    filt = DobCbfFilter.for_model(model, config=config)
    x = x0.copy()
    filt.reset(x)
    total, qp_path, fast_path, piqp_us = [], [], [], []
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    for k in range(steps):
        u_rl = controller(k * model.dt, x)
        t0 = time.perf_counter()
        u, info = filt.step(x, u_rl)
        dt = (time.perf_counter() - t0) * 1e6
        total.append(dt)
        (fast_path if info["status"] == "unchanged" else qp_path).append(dt)
        A, b = info["rows"]
        t1 = time.perf_counter()
        G, h_l = np.asfortranarray(-A), np.full(len(b), -np.inf)
        P = np.asfortranarray(filt.P)
        solver.setup(P, -filt.P @ u_rl, None, None, G, h_l, b, model.u_min, model.u_max)
        solver.solve()
        piqp_us.append((time.perf_counter() - t1) * 1e6)
        x = simulate_step(model, x, u)
        if not np.all(np.isfinite(x)) or np.any(np.abs(x[:2]) > 10):
            x = x0.copy()
            filt.reset(x)
    return total, qp_path, fast_path, piqp_us


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--config", default="paper")
    args = p.parse_args()
    quad, uni = Quadrotor2D(), Unicycle()
    x_quad, x_uni = np.array([0, 0.1, 0, 0, 0, 0.0]), np.array([-2.5, -2.5, 0.0])
    cases = [
        ("quadrotor2d (PD tracking)", quad, QuadrotorPdTracker(quad), x_quad),
        ("unicycle, 5 obstacles (random commands)", uni, RandomCommand(uni, 0), x_uni),
        ("unicycle, 5 obstacles (adversarial)", uni, UnicycleAdversarial(uni), x_uni),
    ]
    print(f"DobCbfFilter.step, config={args.config}, {args.steps} steps per case (microseconds)")
    print(
        f"{'case':<42} {'median':>7} {'p99':>7}  {'QP path med/p99 (n)':>22}  "
        f"{'fast path med (n)':>18}  {'bare piqp med':>13}  {'step/piqp':>9}"
    )
    for label, model, ctrl, x0 in cases:
        total, qp_path, fast, piqp_us = bench(model, ctrl, x0, args.steps, args.config)
        med, p99, _ = _stats(total)
        qm, qp99, qn = _stats(qp_path) if qp_path else (float("nan"),) * 2 + (0,)
        fm, _, fn = _stats(fast) if fast else (float("nan"), 0, 0)
        pm = np.median(piqp_us)
        print(
            f"{label:<42} {med:7.1f} {p99:7.1f}  {qm:8.1f}/{qp99:6.1f} ({qn:5d})  "
            f"{fm:10.1f} ({fn:5d})  {pm:13.1f}  {med / pm:9.2f}"
        )


if __name__ == "__main__":
    main()
