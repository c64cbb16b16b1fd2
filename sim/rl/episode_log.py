"""Per-episode bookkeeping of a training run: the CSV, the progress bar and TensorBoard scalars.

One row per finished episode: return, length, whether the state left the safe set at least once
(``violated``), how often the filter changed the command, in how many steps its QP could not meet
every barrier row and the least-violation input was applied (``infeasible_steps``), the mean
``||u_safe - u_rl||``, the share of steps whose proposal sat at a corner of the policy's box
(``rl_at_corner``: every component within 2 % of the box's span from a bound, the sign of
proposals drifting away from what the filter lets through), the mean disturbance-estimation error
(absolute, and relative to ``||d||`` capped at 1 as in the paper's Figure 3) when the true
disturbance is known, and the wall time.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from dobcbf.qp import UNMET_STATUSES

CSV_COLUMNS = [
    "episode",
    "return",
    "length",
    "violated",
    "violation_steps",
    "interventions",
    "infeasible_steps",
    "mean_du",
    "rl_at_corner",
    "est_error",
    "est_error_rel",
    "termination",
    "total_steps",
    "episode_wall_s",
    "filter_ms",
    "wall_time_s",
]


# Fraction of the policy box's span within which a proposal counts as at its bound.
CORNER_TOLERANCE = 0.02


class _EpisodeAccumulator:
    def __init__(self, policy_low=None, policy_high=None):
        self.policy_low = policy_low
        self.policy_high = policy_high
        self.at_corner = 0
        self.infeasible = 0
        self.ret = 0.0
        self.length = 0
        self.cost_steps = 0
        self.interventions = 0
        self.du = 0.0
        self.err = 0.0
        self.err_rel = 0.0
        self.err_n = 0
        self.filter_us = 0.0
        self.t0 = time.perf_counter()

    def add(self, reward: float, info: dict) -> None:
        self.ret += reward
        self.length += 1
        self.cost_steps += int(info.get("cost", 0.0) > 0)
        self.interventions += int(bool(info.get("intervened", False)))
        self.infeasible += int(info.get("filter_status") in UNMET_STATUSES)
        if "u_safe" in info and "u_rl" in info:
            self.du += float(np.linalg.norm(info["u_safe"] - info["u_rl"]))
        if "u_rl" in info and self.policy_low is not None:
            self.at_corner += int(_at_corner(info["u_rl"], self.policy_low, self.policy_high))
        self.filter_us += float(info.get("filter_us", 0.0))
        if "est_error" in info:
            self.err += info["est_error"]
            d_norm = float(np.linalg.norm(info["d_true"]))
            self.err_rel += min(1.0, info["est_error"] / d_norm) if d_norm > 1e-9 else 0.0
            self.err_n += 1


def _at_corner(u_rl, low, high) -> bool:
    tol = CORNER_TOLERANCE * (high - low)
    u = np.asarray(u_rl, dtype=float)
    return bool(np.all((u - low <= tol) | (high - u <= tol)))


def _csv_header(path: Path) -> list[str] | None:
    """The header of an existing, non-empty CSV (None otherwise)."""
    if not path.exists() or path.stat().st_size == 0:
        return None
    with open(path, newline="") as fh:
        return next(csv.reader(fh), None)


def read_episodes(path: Path) -> list[dict]:
    """The rows of an episodes CSV with numbers parsed."""
    rows = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            parsed = {}
            for key, value in row.items():
                if key == "termination":
                    parsed[key] = value
                else:
                    parsed[key] = float(value) if value != "" else math.nan
            rows.append(parsed)
    return rows


class EpisodeLogger(BaseCallback):
    """Writes the per-episode CSV, drives the progress bar and stops training after
    ``target_episodes`` episodes. ``on_episode_end(n)`` is called after each episode (used for
    checkpoints). ``start_episode``/``start_wall`` continue a resumed run's counters."""

    def __init__(
        self,
        csv_path: Path,
        target_episodes: int,
        progress: bool = True,
        start_episode: int = 0,
        start_wall: float = 0.0,
        on_episode_end=None,
    ):
        super().__init__()
        self.csv_path = Path(csv_path)
        self.target = target_episodes
        self.episodes = start_episode
        self.violations = sum(int(r["violated"]) for r in self._existing_rows())
        self.start_wall = start_wall
        self.progress = progress
        self.on_episode_end = on_episode_end
        self.bar = None
        self._acc: list[_EpisodeAccumulator] = []
        self._t0 = 0.0
        self._fh = None
        self._writer = None
        self.last_return = math.nan

    def _existing_rows(self) -> list[dict]:
        return read_episodes(self.csv_path) if self.csv_path.exists() else []

    @property
    def wall_time(self) -> float:
        return self.start_wall + (time.perf_counter() - self._t0)

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        space = self.training_env.action_space
        self._box = (np.asarray(space.low, dtype=float), np.asarray(space.high, dtype=float))
        self._acc = [self._new_accumulator() for _ in range(self.training_env.num_envs)]
        # A run resumed from an older version keeps its CSV's columns, so the file stays one table.
        header = _csv_header(self.csv_path)
        self._fh = open(self.csv_path, "a", newline="")
        self._writer = csv.DictWriter(
            self._fh, fieldnames=header or CSV_COLUMNS, extrasaction="ignore"
        )
        if header is None:
            self._writer.writeheader()
        if self.progress:
            from dobcbf.progress import progress  # a bar on a terminal, plain lines in a log

            self.bar = progress(total=self.target, initial=self.episodes, unit="ep", desc="train")

    def _new_accumulator(self) -> _EpisodeAccumulator:
        return _EpisodeAccumulator(*self._box)

    def _on_step(self) -> bool:
        infos, rewards, dones = self.locals["infos"], self.locals["rewards"], self.locals["dones"]
        for i, (info, reward, done) in enumerate(zip(infos, rewards, dones)):
            acc = self._acc[i]
            acc.add(float(reward), info)
            if done and self.episodes < self.target:
                self._finish(acc, info)
                self._acc[i] = self._new_accumulator()
        return self.episodes < self.target

    def _finish(self, acc: _EpisodeAccumulator, info: dict) -> None:
        self.episodes += 1
        violated = int(acc.cost_steps > 0)
        self.violations += violated
        row = {
            "episode": self.episodes,
            "return": acc.ret,
            "length": acc.length,
            "violated": violated,
            "violation_steps": acc.cost_steps,
            "interventions": acc.interventions,
            "infeasible_steps": acc.infeasible,
            "mean_du": acc.du / max(acc.length, 1),
            "rl_at_corner": acc.at_corner / max(acc.length, 1),
            "est_error": acc.err / acc.err_n if acc.err_n else "",
            "est_error_rel": acc.err_rel / acc.err_n if acc.err_n else "",
            "termination": info.get("termination") or "time_limit",
            "total_steps": self.num_timesteps,
            "episode_wall_s": time.perf_counter() - acc.t0,
            "filter_ms": acc.filter_us / 1000.0,
            "wall_time_s": self.wall_time,
        }
        self._writer.writerow(row)
        self._fh.flush()
        self.last_return = acc.ret
        self.logger.record("episode/return", acc.ret)
        self.logger.record("episode/violated", violated)
        self.logger.record("episode/interventions", acc.interventions)
        self.logger.record("episode/mean_du", row["mean_du"])
        self.logger.record("episode/rl_at_corner", row["rl_at_corner"])
        if acc.err_n:
            self.logger.record("episode/est_error", row["est_error"])
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(ret=f"{acc.ret:.2f}", violations=self.violations)
        if self.on_episode_end is not None:
            self.on_episode_end(self.episodes)

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self._fh is not None:
            self._fh.close()
            self._fh = None
