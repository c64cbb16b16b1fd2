"""Numbers behind the paper's tables and figures, computed from the runs' episode CSVs.

Every function takes ``{seed: rows}`` (rows as read by
:func:`dobcbf.sim.rl.episode_log.read_episodes`) for one method and returns plain floats/lists,
so ``results.json`` holds exactly what the figures and tables show.
"""

from __future__ import annotations

import math

import numpy as np

from dobcbf.sim.rl.train import violation_rates

# The paper's Tables 1-2 (per block, in %).
PAPER_TABLES = {
    "unicycle": {
        "DOB-CBF": [0.0, 0.0, 0.0, 0.0],
        "GP-CBF": [12.0, 6.0, 2.0, 0.0],
    },
    "quadrotor2d": {
        "DOB-CBF": [15.8, 2.6, 0.2, 0.0],
        "GP-CBF": [91.4, 79.6, 59.8, 40.4],
        "GP-CBF (w/ pre-training)": [30.8, 22.8, 20.0, 7.8],
    },
}
PAPER_CLAIMS = {
    "unicycle": "DOB-CBF converges within 60 episodes, GP-CBF needs 90 or more.",
    "quadrotor2d": "DOB-CBF converges within 2000 episodes (GP-CBF not in 6000); DOB estimation "
    "error below 5% from the start; GP-CBF at least about 3x slower per 1000 steps.",
}


def violation_table(runs: dict[int, list[dict]], block: int) -> dict:
    """Per block: violation rate in %, the mean over the seeds that finished that block (= the
    pooled rate, blocks being equal), how many seeds that is, and the per-seed rates."""
    per_seed = {s: [100 * v for v in violation_rates(rows, block)] for s, rows in runs.items()}
    n_blocks = max((len(v) for v in per_seed.values()), default=0)
    mean, seeds = [], []
    for b in range(n_blocks):
        vals = [v[b] for v in per_seed.values() if len(v) > b]
        mean.append(float(np.mean(vals)))
        seeds.append(len(vals))
    return {
        "block": block,
        "mean_pct": mean,
        "seeds_per_block": seeds,
        "per_seed_pct": per_seed,
        "violating_episodes": int(sum(sum(r["violated"] for r in rows) for rows in runs.values())),
        "episodes": int(sum(len(rows) for rows in runs.values())),
    }


def filter_activity(runs: dict[int, list[dict]], block: int) -> dict:
    """Per block, pooled over seeds and weighted by steps: the share of steps the filter changed
    the command, the share whose QP could not meet every barrier row, and the share whose
    proposal sat at a corner of the policy box. A CSV written before a column existed gives
    None for it."""
    keys = {
        "interventions_pct": "interventions",
        "infeasible_pct": "infeasible_steps",
        "rl_at_corner_pct": "rl_at_corner",
    }
    n_blocks = max((math.ceil(len(rows) / block) for rows in runs.values()), default=0)
    out = {name: [] for name in keys}
    for b in range(n_blocks):
        rows = [r for rs in runs.values() for r in rs[b * block : (b + 1) * block]]
        steps = sum(r["length"] for r in rows)
        for name, col in keys.items():
            if steps == 0 or any(not np.isfinite(r.get(col, math.nan)) for r in rows):
                out[name].append(None)
                continue
            # rl_at_corner is a share of the episode's steps, the others are step counts
            total = sum(r[col] * (r["length"] if col == "rl_at_corner" else 1) for r in rows)
            out[name].append(float(100 * total / steps))
    return {"block": block, **out}


def final_behaviour(runs: dict[int, list[dict]], last: int = 20) -> dict:
    """Mean return and how episodes ended over each seed's last ``last`` episodes (a converged
    return says nothing about *what* was learned: e.g. the unicycle may learn to stand still)."""
    rets, ends = [], {}
    for rows in runs.values():
        tail = rows[-last:]
        rets.append(float(np.mean([r["return"] for r in tail])))
        for r in tail:
            ends[r["termination"]] = ends.get(r["termination"], 0) + 1
    return {"last_episodes": last, "mean_return": float(np.mean(rets)), "endings": ends}


def return_curves(runs: dict[int, list[dict]]) -> dict:
    """Episode returns: mean and std per episode over the seeds that reached it."""
    n = max(len(rows) for rows in runs.values())
    mean, std, seeds = [], [], []
    for e in range(n):
        vals = [rows[e]["return"] for rows in runs.values() if len(rows) > e]
        mean.append(float(np.mean(vals)))
        std.append(float(np.std(vals)))
        seeds.append(len(vals))
    return {"episodes": n, "mean": mean, "std": std, "seeds_per_episode": seeds}


def convergence_episode(returns: list[float], window: int = 10, level: float = 0.9) -> int | None:
    """First episode (1-based) from which the ``window``-episode moving average of the return
    stays at or above ``level`` of the way from the first window's mean to the final plateau
    (mean of the last ``window`` episodes). ``None`` if the run is too short, never rises, or is
    still rising at its end (last window more than 10 % of the rise above the one before)."""
    r = np.asarray(returns, dtype=float)
    if len(r) < 3 * window:
        return None
    ma = np.convolve(r, np.ones(window) / window, mode="valid")
    start, final = ma[0], ma[-1]
    if final <= start:
        return None
    if final - ma[-1 - window] > 0.1 * (final - start):
        return None  # no plateau yet
    thresh = start + level * (final - start)
    above = ma >= thresh
    for i in range(len(ma)):
        if above[i:].all():
            return i + window
    return None


def convergence(runs: dict[int, list[dict]], window: int = 10) -> dict:
    eps = {
        seed: convergence_episode([r["return"] for r in rows], window)
        for seed, rows in runs.items()
    }
    known = [e for e in eps.values() if e is not None]
    rule = f"moving average over {window} episodes stays >= 90% of the rise to the final plateau"
    return {
        "per_seed": eps,
        "max": max(known) if known else None,
        "mean": float(np.mean(known)) if known else None,
        "rule": rule,
    }


def at_step_marks(runs: dict[int, list[dict]], key: str, marks: int = 6) -> dict:
    """``key`` of the episode containing each of ``marks`` evenly spaced training steps: mean,
    std, min and max over seeds (the error bars and boxes of the paper's Figure 3)."""
    total = min(rows[-1]["total_steps"] for rows in runs.values())
    steps = [int(total * (i + 1) / marks) for i in range(marks)]
    out = {"steps": steps, "mean": [], "std": [], "min": [], "max": []}
    for s in steps:
        vals = []
        for rows in runs.values():
            row = next((r for r in rows if r["total_steps"] >= s), rows[-1])
            v = row[key]
            if v is not None and not (isinstance(v, float) and math.isnan(v)):
                vals.append(float(v))
        for name, fn in (("mean", np.mean), ("std", np.std), ("min", np.min), ("max", np.max)):
            out[name].append(float(fn(vals)) if vals else None)
    return out


def time_per_1000(runs: dict[int, list[dict]], marks: int = 6) -> dict:
    """Wall seconds per 1000 training steps around ``marks`` points of training, mean over seeds,
    and overall (total wall time / total steps)."""
    for rows in runs.values():
        for r in rows:
            r["s_per_1000"] = 1000.0 * r["episode_wall_s"] / max(r["length"], 1)
    curve = at_step_marks(runs, "s_per_1000", marks)
    overall = [
        1000.0 * rows[-1]["wall_time_s"] / max(rows[-1]["total_steps"], 1) for rows in runs.values()
    ]
    filt = [
        1000.0 * sum(r["filter_ms"] for r in rows) / 1000.0 / max(rows[-1]["total_steps"], 1)
        for rows in runs.values()
    ]
    return {
        "curve": curve,
        "overall_mean": float(np.mean(overall)),
        "filter_share_s_per_1000": float(np.mean(filt)),
    }


def eval_estimation_errors(model, rec: dict) -> dict:
    """Relative estimation error along one evaluation episode, against the disturbance acting
    over the step (``d(x_k, u_k)``, what the QP row needs) and against the one the observer could
    have seen (``d(x_k, u_{k-1})``): they differ when ``d`` depends on the input (the quadrotor's
    thrust loss), which the piecewise-constant estimate can only follow one step late."""
    ch = list(model.disturbance_channels)
    xs, us, dh = rec["states"], rec["u_safe"], rec["d_hat"]

    def rel(d_hat, d):
        n = np.linalg.norm(d[ch])
        return min(1.0, float(np.linalg.norm(d_hat[ch] - d[ch]) / n)) if n > 1e-9 else 0.0

    now = [rel(dh[k], np.asarray(model.true_disturbance(xs[k], us[k]))) for k in range(len(us))]
    lag = [
        rel(dh[k], np.asarray(model.true_disturbance(xs[k], us[k - 1]))) for k in range(1, len(us))
    ]
    return {
        "vs_d_now": float(np.mean(now)) if now else None,
        "vs_d_previous_input": float(np.mean(lag)) if lag else None,
    }
