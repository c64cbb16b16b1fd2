"""SAC training speed on CPU and the safety filter's share of it.

For each configuration (env, filter, network, train_freq/gradient_steps, n_envs) this times
``repeats`` windows of ``steps`` SAC steps after the warm-up (so gradient steps are included) and
prints steps per second (median over windows) and wall time per 1000 steps (median and p99
over windows), plus the ratio of every filtered configuration to plain SAC (``filter=none``)
with the same levers, measured in the same process. Run it alone on an idle machine:

    OMP_NUM_THREADS=1 python benchmarks/sac_overhead.py --env unicycle --json out.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys

import numpy as np
import torch

from dobcbf.sim.rl.sac_timing import time_steps, warm_model
from dobcbf.sim.rl.train import TrainConfig


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="unicycle", choices=["unicycle", "quadrotor2d"])
    p.add_argument("--filters", default="none,dob-cbf", help="comma list, first is the baseline")
    p.add_argument("--nets", default="256x256,64x64", help="comma list of AxB layer widths")
    p.add_argument("--updates", default="1:1,4:2", help="comma list of train_freq:gradient_steps")
    p.add_argument("--n-envs", default="1", help="comma list of vectorized env counts")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--steps", type=int, default=1000, help="env steps per timed window")
    p.add_argument("--repeats", type=int, default=3, help="timed windows per configuration")
    p.add_argument("--json", help="write the results here as JSON")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    filters = args.filters.split(",")
    nets = [tuple(int(w) for w in n.split("x")) for n in args.nets.split(",")]
    updates = [tuple(int(v) for v in u.split(":")) for u in args.updates.split(",")]
    n_envs = [int(n) for n in args.n_envs.split(",")]
    results = []
    for net, (tf, gs), ne in itertools.product(nets, updates, n_envs):
        models = {}
        for filt in filters:
            cfg = TrainConfig(
                env=args.env,
                filter=filt,
                net_arch=net,
                train_freq=tf,
                gradient_steps=gs,
                n_envs=ne,
                learning_starts=300,
                tensorboard=False,
                progress=False,
                buffer_size=100_000,
                torch_threads=args.threads,
            )
            models[filt] = warm_model(cfg, warmup_steps=600)
        # Windows interleaved across filters, so load from other processes hits all alike.
        windows = {filt: [] for filt in filters}
        for _ in range(args.repeats):
            for filt in filters:
                windows[filt].append(time_steps(models[filt], args.steps))
        base = None
        for filt in filters:
            per_k = [w / args.steps * 1000 for w in windows[filt]]
            med = statistics.median(per_k)
            base = med if base is None else base
            row = {
                "env": args.env,
                "filter": filt,
                "net": "x".join(map(str, net)),
                "train_freq": tf,
                "gradient_steps": gs,
                "n_envs": ne,
                "threads": args.threads,
                "steps_per_s": 1000 / med,
                "s_per_1000_median": med,
                "s_per_1000_p99": float(np.percentile(per_k, 99)),
                "ratio_to_" + filters[0]: med / base,
            }
            results.append(row)
            print(
                f"{args.env:11s} {filt:11s} net={row['net']:8s} train_freq={tf} "
                f"grad_steps={gs} n_envs={ne}: {row['steps_per_s']:6.1f} steps/s, "
                f"{med:.2f} s/1000 steps (p99 {row['s_per_1000_p99']:.2f}), "
                f"x{row['ratio_to_' + filters[0]]:.3f} vs {filters[0]}",
                flush=True,
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
