"""Computation cost of the GP-CBF baseline against DOB-CBF, measured in one process.

For each env (``unicycle``, ``quadrotor2d``) this times, along rollouts of random commands in the
env's policy box sent through the filter to the gym env (true disturbance on):

1. the DOB-CBF filter step (``make_filter("dob-cbf", model)``; for the quadrotor also
   ``config="paper"``): median and p99 in microseconds;
2. the GP-CBF filter at each data size N: the GP is filled with N real transitions (its own
   ``_record`` along rollouts, learning on, no fit while filling), then one ``fit()`` is timed
   (median over ``--fit-repeats``) and the step with the fitted GP (median and p99);
3. the filter's cost per 1000 steps under the paper's protocol during GP learning (one refit per
   episode): ``step_median * 1000 + fit_s * 1000 / episode_steps`` for GP-CBF, ``step_median *
   1000`` for DOB-CBF, and their ratio GP/DOB;
4. with a plain-SAC cost per step (``--sac-ms-per-step``, or measured here with ``filter=none``,
   64x64 networks, train_freq 4, gradient_steps 2 as in ``benchmarks/sac_overhead.py``), the
   training wall-time ratio (SAC + GP filter) / (SAC + DOB filter) per 1000 steps.

A fit at 3000 points takes minutes; a progress line per stage goes to stderr. BLAS and torch are
limited to ``--threads`` (default 1). Run it alone on an idle machine for clean figures:

    OMP_NUM_THREADS=1 python benchmarks/gp_vs_dob.py --json out.json
    python benchmarks/gp_vs_dob.py --env unicycle --points 100,200 --steps 300  # quick look
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings

import gymnasium as gym
import numpy as np

import dobcbf.sim  # noqa: F401  (registers the envs)
from dobcbf.filter import GpCbfFilter
from dobcbf.sim.envs import env_id
from dobcbf.sim.envs.filter_wrapper import make_filter

ENVS = ("unicycle", "quadrotor2d")
# DOB-CBF configurations timed per env (None: the shipped default of DobCbfFilter.for_model).
DOB_CONFIGS = {"unicycle": (None,), "quadrotor2d": (None, "paper")}
NEVER = 10**12  # refit_every / learn_episodes that never trigger: fits happen only where timed

_T0 = time.perf_counter()


def progress(msg: str) -> None:
    print(f"[gp_vs_dob {time.perf_counter() - _T0:7.1f}s] {msg}", file=sys.stderr, flush=True)


def stats_us(samples) -> dict:
    a = np.asarray(samples, dtype=float)
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "mean_us": float(np.mean(a)),
        "n": int(a.size),
    }


def rollout(env, filt, rng, steps: int, stop=None):
    """Random policy-box commands through ``filt`` into ``env`` for ``steps`` steps (or until
    ``stop()``), resetting env and filter at each episode end. Returns the step times (us) and
    the lengths of the episodes that ended."""
    plant = env.unwrapped
    low, high = plant.policy_low, plant.policy_high
    times, lengths, k = [], [], 0
    env.reset(seed=int(rng.integers(2**31)))
    filt.reset(plant.state.copy())
    for _ in range(steps):
        if stop is not None and stop():
            break
        x = plant.state.copy()
        u_rl = rng.uniform(low, high)
        t0 = time.perf_counter()
        u_safe, _ = filt.step(x, u_rl)
        times.append((time.perf_counter() - t0) * 1e6)
        _, _, terminated, truncated, _ = env.step(u_safe)
        k += 1
        if terminated or truncated:
            lengths.append(k)
            k = 0
            env.reset(seed=int(rng.integers(2**31)))
            filt.reset(plant.state.copy())
    return times, lengths


def measure_sac_ms(env_name: str, steps: int, windows: int, threads: int) -> dict:
    """Plain SAC (filter none) wall time per env step, as ``benchmarks/sac_overhead.py``."""
    from dobcbf.sim.rl.sac_timing import time_steps, warm_model
    from dobcbf.sim.rl.train import TrainConfig

    cfg = TrainConfig(
        env=env_name,
        filter="none",
        net_arch=(64, 64),
        train_freq=4,
        gradient_steps=2,
        learning_starts=300,
        tensorboard=False,
        progress=False,
        buffer_size=100_000,
        torch_threads=threads,
    )
    model = warm_model(cfg, warmup_steps=600)  # past learning_starts
    per_step = [time_steps(model, steps) / steps * 1e3 for _ in range(windows)]
    return {
        "ms_per_step": statistics.median(per_step),
        "windows_ms_per_step": per_step,
        "source": "measured",
        "window_steps": steps,
    }


def bench_env(name: str, args, rng, sac: dict | None) -> dict:
    env = gym.make(env_id(name), disturbance=True)
    model = env.unwrapped.model
    ep_steps = args.episode_steps.get(name, env.unwrapped.max_episode_steps)
    out = {"env": name, "episode_steps": ep_steps, "dob": {}, "gp": []}

    for config in DOB_CONFIGS[name]:
        label = config or "default"
        progress(f"{name}: DOB-CBF ({label}) step, {args.steps} steps")
        params = {} if config is None else {"config": config}
        filt = make_filter("dob-cbf", model, **params)
        rollout(env, filt, rng, args.warmup)
        times, lengths = rollout(env, filt, rng, args.steps)
        row = stats_us(times)
        row.update(
            config=label,
            filter_class=type(filt).__name__,
            filter_s_per_1000=row["median_us"] * 1e-3,
            rollout_episode_lengths=lengths,
        )
        out["dob"][label] = row

    if sac is None:
        progress(f"{name}: plain SAC, {args.sac_windows} x {args.sac_steps} steps")
        sac = measure_sac_ms(name, args.sac_steps, args.sac_windows, args.threads)
    out["sac"] = sac
    sac_s_per_1000 = sac["ms_per_step"]

    for n_pts in args.points:
        progress(f"{name}: GP-CBF N={n_pts}: filling with real transitions")
        filt = GpCbfFilter.for_model(
            model, max_points=n_pts, refit_every=NEVER, learn_episodes=NEVER
        )
        _, fill_lengths = rollout(
            env, filt, rng, 100 * n_pts + 1000, stop=lambda f=filt, n=n_pts: len(f._X) >= n
        )
        if len(filt._X) < n_pts:
            raise RuntimeError(f"{name}: only {len(filt._X)} of {n_pts} GP points collected")
        repeats = args.fit_repeats or (1 if n_pts >= 3000 else 3)
        fits, n_warn = [], 0
        for r in range(repeats):
            progress(f"{name}: GP-CBF N={n_pts}: fit {r + 1}/{repeats}")
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                t0 = time.perf_counter()
                filt.fit()
                fits.append(time.perf_counter() - t0)
            n_warn += len(caught)
        progress(f"{name}: GP-CBF N={n_pts}: fit {statistics.median(fits):.2f} s; step timing")
        rollout(env, filt, rng, args.warmup)
        times, _ = rollout(env, filt, rng, args.steps)
        fit_s = statistics.median(fits)
        row = stats_us(times)
        per_1000 = row["median_us"] * 1e-3 + fit_s * 1000 / ep_steps
        row.update(
            points=n_pts,
            channels=len(filt.channels),
            fit_s=fit_s,
            fit_s_all=fits,
            fit_warnings=n_warn,
            filter_s_per_1000=per_1000,
            ratio_to_dob={},
            train_ratio_to_dob={},
            fill_episode_lengths=fill_lengths,
        )
        for label, dob in out["dob"].items():
            dob_1000 = dob["filter_s_per_1000"]
            row["ratio_to_dob"][label] = per_1000 / dob_1000
            row["train_ratio_to_dob"][label] = (sac_s_per_1000 + per_1000) / (
                sac_s_per_1000 + dob_1000
            )
        out["gp"].append(row)
    env.close()
    return out


def print_table(res: dict) -> None:
    sac = res["sac"]
    labels = list(res["dob"])
    print(
        f"\n{res['env']}: episode_steps {res['episode_steps']} (one GP refit per episode), "
        f"plain SAC {sac['ms_per_step']:.2f} ms/step ({sac['source']})"
    )
    head = f"{'filter':<22} {'fit s':>9} {'step med us':>12} {'p99 us':>9} {'filter s/1000':>14}"
    for lab in labels:
        head += f" {'GP/DOB[' + lab + ']':>18} {'train[' + lab + ']':>16}"
    print(head)
    for lab, dob in res["dob"].items():
        line = f"{'dob-cbf (' + lab + ')':<22} {'-':>9} {dob['median_us']:12.1f} "
        line += f"{dob['p99_us']:9.1f} {dob['filter_s_per_1000']:14.4f}"
        for other in labels:
            r = dob["filter_s_per_1000"] / res["dob"][other]["filter_s_per_1000"]
            s = sac["ms_per_step"]
            t = (s + dob["filter_s_per_1000"]) / (s + res["dob"][other]["filter_s_per_1000"])
            line += f" {r:18.3f} {t:16.3f}"
        print(line)
    for gp in res["gp"]:
        line = f"{'gp-cbf N=' + str(gp['points']):<22} {gp['fit_s']:9.2f} {gp['median_us']:12.1f} "
        line += f"{gp['p99_us']:9.1f} {gp['filter_s_per_1000']:14.4f}"
        for lab in labels:
            line += f" {gp['ratio_to_dob'][lab]:18.1f} {gp['train_ratio_to_dob'][lab]:16.2f}"
        print(line)


def _episode_steps(text: str) -> dict:
    """``"400"`` (all envs) or ``"unicycle=400,quadrotor2d=20"``."""
    if not text:
        return {}
    if "=" not in text:
        out = {e: int(text) for e in ENVS}
    else:
        out = {}
        for item in text.split(","):
            key, val = item.split("=")
            if key not in ENVS:
                raise argparse.ArgumentTypeError(f"unknown env {key!r} in --episode-steps")
            out[key] = int(val)
    if any(v < 1 for v in out.values()):
        raise argparse.ArgumentTypeError("--episode-steps must be >= 1")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env", default="unicycle,quadrotor2d", help="comma list of envs")
    p.add_argument("--points", default="500,1500,3000", help="comma list of GP data sizes N")
    p.add_argument("--steps", type=int, default=2000, help="timed filter steps per case")
    p.add_argument("--warmup", type=int, default=50, help="untimed steps before each timing")
    p.add_argument(
        "--fit-repeats",
        type=int,
        default=None,
        help="fits timed per N (default: 3 below 3000 points, 1 from 3000)",
    )
    p.add_argument(
        "--episode-steps",
        type=_episode_steps,
        default={},
        help="steps per episode for the refit cost: N or env=N,... "
        "(default: the env's max_episode_steps, 400)",
    )
    p.add_argument(
        "--sac-ms-per-step",
        type=float,
        default=None,
        help="plain-SAC cost per step in ms (default: measure it here)",
    )
    p.add_argument("--sac-steps", type=int, default=1000, help="steps per SAC window")
    p.add_argument("--sac-windows", type=int, default=2, help="timed SAC windows")
    p.add_argument("--threads", type=int, default=1, help="BLAS and torch threads")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="write every number here as JSON")
    args = p.parse_args(argv)
    global _T0
    _T0 = time.perf_counter()
    envs = args.env.split(",")
    for e in envs:
        if e not in ENVS:
            p.error(f"unknown env {e!r}; choose from {', '.join(ENVS)}")
    args.points = [int(v) for v in args.points.split(",")]
    if any(n < 2 for n in args.points) or args.steps < 1 or args.warmup < 0:
        p.error("--points must be >= 2, --steps >= 1 and --warmup >= 0")
    if args.sac_ms_per_step is not None and args.sac_ms_per_step < 0:
        p.error("--sac-ms-per-step must be >= 0")

    import sklearn
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    sac = None
    if args.sac_ms_per_step is not None:
        sac = {"ms_per_step": args.sac_ms_per_step, "source": "given"}
    meta = {
        "argv": sys.argv[1:] if argv is None else list(argv),
        "threads": args.threads,
        "python": platform.python_version(),
        "sklearn": sklearn.__version__,
        "cpu_count": os.cpu_count(),
        "loadavg_start": list(os.getloadavg()),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    results = []
    with threadpool_limits(limits=args.threads):
        for name in envs:
            results.append(bench_env(name, args, rng, sac))
    meta["loadavg_end"] = list(os.getloadavg())
    meta["wall_s"] = time.perf_counter() - _T0
    print(
        f"GP-CBF vs DOB-CBF filter cost; step times along random-command rollouts, "
        f"{args.steps} steps; filter s/1000 = step_median*1000 + fit_s*1000/episode_steps; "
        f"train = (SAC + filter) / (SAC + DOB filter). Load average "
        f"{meta['loadavg_start'][0]:.2f} -> {meta['loadavg_end'][0]:.2f} "
        f"on {meta['cpu_count']} CPUs."
    )
    for res in results:
        print_table(res)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "results": results}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
