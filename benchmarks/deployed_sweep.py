"""Time the decision of one step of a deployed-loop sweep (``dobcbf verify --latency ...``):
the numpy reference for the whole batch (:func:`dobcbf.robust.filter_inputs` from the boxes; the
unicycle's ``decide``) against the compiled core's batch (:class:`dobcbf.core.CoreBatch`, one C
call for every rollout), on the same measurements in the same process, interleaved step by
step. The plant (:func:`dobcbf.deployed.delayed_batch`) and the policy are timed too: they are
the rest of a sweep's step. Prints per batch step median and p99 in ms, rollout-steps per
second, and the ratio of the medians (p99s); the load average before and after.

    python benchmarks/deployed_sweep.py [--rollouts 1000] [--steps 40]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from dobcbf.core import CoreBatch
from dobcbf.deployed import delayed_batch, measure
from dobcbf.models import Quadrotor2D, Unicycle
from dobcbf.robust import filter_inputs, robust_filter
from dobcbf.unicycle_robust import RobustUnicycleFilter
from dobcbf.verify import batch_policy, unicycle_disturbance
from dobcbf.verify_deployed import _latencies, batch_disturbance, disturbance_members, flip_policy

E = [1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2]
LOOPS = {  # the settings: (model, loop keywords)
    "known-dt": ("quadrotor2d", {"latency": 0.01, "latency_min": 0.01}),
    "window-dt": ("quadrotor2d", {"latency": 0.01, "latency_min": 0.0}),
    "state-error": ("quadrotor2d", {"latency": 0.0, "latency_min": 0.0, "state_error": E}),
    "unicycle-known": ("unicycle", {"latency": 0.2, "latency_min": 0.2}),
}


def bench(loop: str, policy: str, n: int, steps: int, seed: int = 0) -> dict:
    model_name, kw = LOOPS[loop]
    rng = np.random.default_rng(seed)
    se = kw.get("state_error")
    if model_name == "quadrotor2d":
        model = Quadrotor2D()
        ref = robust_filter(model, observer=False, **kw)
        members = disturbance_members(model, None, rng, n)
        start = np.full((n, 2), model.hover_thrust)

        def disturbance(t):
            return lambda j: batch_disturbance(model, members, j, t)

        def reference(y, u_rl, cmds):
            boxes = ref.deployed_boxes(y, cmds[:2])
            return filter_inputs(ref, boxes.centre, u_rl, boxes=boxes)
    else:
        model = Unicycle()
        ref = RobustUnicycleFilter(model, **kw)
        slip = rng.uniform(0.0, 0.4, n)
        start = np.zeros((n, 2))

        def disturbance(t):
            return lambda j: unicycle_disturbance(slip[j])

        def reference(y, u_rl, cmds):
            return ref.decide(y, u_rl, cmds[0])

    batch = CoreBatch(ref, n)
    x = ref.sample_certified(rng, n)
    batch.reset(x)
    lat = _latencies(n, kw["latency"], kw["latency_min"])
    pol = flip_policy(n) if policy == "flip" else batch_policy(model, policy, n, rng)
    cmds = [start, start, start]
    times = {"numpy": [], "c": [], "plant": [], "policy": []}
    worst = 0.0
    for k in range(steps):
        t = k * model.dt
        t0 = time.perf_counter()
        u_rl = pol(t, x)
        t1 = time.perf_counter()
        y = measure(x, se, rng)
        u_r, _, _ = reference(y, u_rl, cmds)
        t2 = time.perf_counter()
        u_c, _, _ = batch.step(y, u_rl)
        t3 = time.perf_counter()
        worst = max(worst, float(np.max(np.abs(u_c - u_r))))
        cmds = [u_r, cmds[0], cmds[1]]
        x, _ = delayed_batch(model, x, cmds, lat, disturbance(t))
        t4 = time.perf_counter()
        for key, dt in zip(("policy", "numpy", "c", "plant"), (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            times[key].append(dt * 1e3)
    return {k: np.array(v) for k, v in times.items()} | {"max_diff": worst}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rollouts", type=int, default=1000)
    p.add_argument("--steps", type=int, default=40, help="steps of the sweep timed (from t = 0)")
    p.add_argument("--loops", nargs="+", choices=sorted(LOOPS), default=list(LOOPS))
    p.add_argument("--policies", nargs="+", default=["random", "outward", "tracking", "flip"])
    args = p.parse_args()
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"{args.rollouts} rollouts x {args.steps} steps; ms per batch step: median p99")
    head = f"{'loop':<15} {'policy':<9} {'numpy':>15} {'core batch':>15} {'plant':>15}"
    print(head + f" {'policy':>15} {'numpy/core':>14} {'core rollout-steps/s':>21} {'max |du|':>9}")
    for loop in args.loops:
        for policy in args.policies:
            if policy == "flip" and LOOPS[loop][0] == "unicycle":
                continue
            r = bench(loop, policy, args.rollouts, args.steps)
            med = {k: np.median(r[k]) for k in ("numpy", "c", "plant", "policy")}
            p99 = {k: np.percentile(r[k], 99) for k in ("numpy", "c", "plant", "policy")}
            cols = [f"{loop:<15} {policy:<9}"]
            cols += [f"{med[k]:7.2f} {p99[k]:7.2f}" for k in ("numpy", "c", "plant", "policy")]
            ratio = f"{med['numpy'] / med['c']:5.1f} ({p99['numpy'] / p99['c']:5.1f})"
            rate = args.rollouts * len(r["c"]) / (np.sum(r["c"]) * 1e-3)
            print(" ".join(cols) + f" {ratio:>14} {rate:>21.0f} {r['max_diff']:9.1e}", flush=True)
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
