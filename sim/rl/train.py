"""Safe-RL training runs: SAC with a safety filter in the loop (the paper's Algorithm 1).

``train(TrainConfig(env="unicycle", filter="dob-cbf", episodes=200, seed=0, out="runs/u0"))``
writes into ``out``: ``config.json``, ``episodes.csv`` (one row per episode, see
:mod:`dobcbf.sim.rl.episode_log`), ``model.zip`` (the final policy), ``checkpoint/`` (model, replay
buffer, filter state, counters; a run started again with the same ``out`` resumes from it) and
``tb/`` (TensorBoard logs through SB3, when tensorboard is installed).

The defaults are the draft code's SAC settings (paper-parameters): lr 3e-4, gamma 0.99,
tau 0.005, automatic entropy tuning, batch 256, 256 x 2 networks, 5000 random warm-up steps, one
gradient step per env step. ``net_arch``, ``train_freq``/``gradient_steps`` and ``n_envs`` are the
speed levers measured in ``benchmarks/sac_overhead.py`` and ``docs/rl.md``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import shutil
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

import dobcbf.sim  # noqa: F401  (registers the envs)
from dobcbf._validate import check_nonnegative
from dobcbf.filter import GpCbfFilter
from dobcbf.sim.envs import env_id
from dobcbf.sim.envs.filter_wrapper import (
    FILTER_CHOICES,
    SafetyFilterWrapper,
    loop_filter_params,
)
from dobcbf.sim.rl.episode_log import EpisodeLogger, read_episodes
from dobcbf.sim.rl.safe_sac import SafeSAC
from dobcbf.sim.rl.train_cli import check_ent_coef

CHECKPOINT_STATE = "state.json"


@dataclass
class TrainConfig:
    env: str = "unicycle"
    filter: str = "dob-cbf"
    episodes: int = 200
    seed: int = 0
    out: str = "runs/train"
    net_arch: tuple[int, ...] = (256, 256)
    learning_starts: int = 5000
    train_freq: int = 1
    gradient_steps: int = 1
    batch_size: int = 256
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    intervention_penalty: float = 0.0
    # SAC's entropy coefficient, stable-baselines3's forms: "auto" (learned, from 1.0),
    # "auto_X" (learned, from X) or a fixed number X > 0
    ent_coef: str | float = "auto"
    # s from a measurement to its command acting (the env's latency; the filter is built for it)
    latency: float = 0.0
    buffer_size: int = 1_000_000
    n_envs: int = 1
    checkpoint_every: int = 25
    disturbance: bool = True
    init_policy: str | None = None
    torch_threads: int = 1
    tensorboard: bool = True
    progress: bool = True
    env_params: dict = field(default_factory=dict)
    filter_params: dict = field(default_factory=dict)

    def validate(self) -> TrainConfig:
        env_id(self.env)  # raises with the list of envs
        if self.filter not in FILTER_CHOICES:
            raise ValueError(
                f"unknown filter {self.filter!r}; choose one of {', '.join(FILTER_CHOICES)}"
            )
        for name in (
            "episodes",
            "n_envs",
            "batch_size",
            "train_freq",
            "checkpoint_every",
            "torch_threads",
            "buffer_size",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not isinstance(self.gradient_steps, int) or self.gradient_steps < 0:
            raise ValueError(f"gradient_steps must be an integer >= 0, got {self.gradient_steps!r}")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise ValueError(f"learning_starts must be an integer >= 0, got {self.learning_starts}")
        self.intervention_penalty = check_nonnegative(
            "intervention_penalty", self.intervention_penalty
        )
        self.ent_coef = check_ent_coef(self.ent_coef)
        self.latency = check_nonnegative("latency", self.latency)
        if "latency" in self.env_params:
            raise ValueError("set the latency as TrainConfig.latency (--latency), not env_params")
        if self.latency or self.env_params:  # before any folder is made
            try:
                env = make_env(self, filtered=False)
            except TypeError as exc:  # an unknown keyword of the env's constructor
                raise ValueError(f"env_params {self.env_params} of {self.env}: {exc}") from None
            if self.latency:  # the range (the env's dt) and the filter
                model = env.unwrapped.model
                loop_filter_params(self.filter, model, self.latency, self.filter_params)
            env.close()
        if not self.net_arch or any(not isinstance(w, int) or w < 1 for w in self.net_arch):
            raise ValueError(f"net_arch must be positive layer widths, got {self.net_arch!r}")
        if self.init_policy is not None and not Path(self.init_policy).exists():
            raise FileNotFoundError(f"init_policy {self.init_policy!r} does not exist")
        self.net_arch = tuple(self.net_arch)
        return self

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d


@dataclass
class TrainResult:
    out: Path
    episodes: int
    total_steps: int
    wall_time_s: float
    csv: Path
    model: Path


def make_env(cfg: TrainConfig, filtered: bool = True, render_mode: str | None = None):
    """The env of ``cfg`` with its filter (``filter='none'`` still wraps, so ``info`` always holds
    ``u_safe``); ``filtered=False`` returns the bare env."""
    env = gym.make(
        env_id(cfg.env),
        disturbance=cfg.disturbance,
        render_mode=render_mode,
        latency=cfg.latency,
        **cfg.env_params,
    )
    if not filtered:
        return env
    return SafetyFilterWrapper(env, cfg.filter, **cfg.filter_params)


def _vec_env(cfg: TrainConfig) -> DummyVecEnv:
    venv = DummyVecEnv([lambda: make_env(cfg) for _ in range(cfg.n_envs)])
    venv.seed(cfg.seed)
    return venv


def _wrappers(venv: DummyVecEnv) -> list[SafetyFilterWrapper]:
    out = []
    for env in venv.envs:
        while not isinstance(env, SafetyFilterWrapper):
            env = env.env
        out.append(env)
    return out


def _new_model(cfg: TrainConfig, venv, out: Path) -> SafeSAC:
    tb = None
    if cfg.tensorboard:
        try:
            import tensorboard  # noqa: F401

            tb = str(out / "tb")
        except ImportError:
            print("tensorboard is not installed: no TensorBoard logs (pip install tensorboard)")
    model = SafeSAC(
        "MlpPolicy",
        venv,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps,
        ent_coef=cfg.ent_coef,
        intervention_penalty=cfg.intervention_penalty,
        policy_kwargs={"net_arch": list(cfg.net_arch)},
        tensorboard_log=tb,
        seed=cfg.seed,
        device="cpu",
        verbose=0,
    )
    if cfg.init_policy is not None:
        model.set_parameters(cfg.init_policy, exact_match=True, device="cpu")
    return model


def _save_checkpoint(model: SafeSAC, wrappers, out: Path, episodes: int, wall: float) -> None:
    """Model, replay buffer and filter state, written beside the old checkpoint and swapped in,
    so a run killed mid-save resumes from the previous one."""
    ckpt, tmp = out / "checkpoint", out / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    model.save_replay_buffer(tmp / "replay.pkl")
    with open(tmp / "filters.pkl", "wb") as fh:
        pickle.dump([_filter_state(w.filter) for w in wrappers], fh)
    state = {"episodes": episodes, "total_steps": int(model.num_timesteps), "wall_time_s": wall}
    (tmp / CHECKPOINT_STATE).write_text(json.dumps(state))
    old = out / "checkpoint.old"
    shutil.rmtree(old, ignore_errors=True)
    if ckpt.exists():
        os.replace(ckpt, old)
    os.replace(tmp, ckpt)
    shutil.rmtree(old, ignore_errors=True)


# What GpCbfFilter learns across episodes (its solver does not pickle, so the filter cannot be
# saved whole). Used until the filter offers state_dict()/load_state_dict() itself.
_GP_LEARNED = ("_X", "_Y", "_gps", "_new_points", "episodes", "fit_seconds")


def _filter_state(filt):
    """What a filter learns across episodes (the GP's data and fit); None for filters that learn
    nothing (DOB-CBF, nominal CBF, none: they start afresh at every episode)."""
    if hasattr(filt, "state_dict"):
        return filt.state_dict()
    if isinstance(filt, GpCbfFilter):
        return {k: getattr(filt, k) for k in _GP_LEARNED}
    return None


def _restore_filter(filt, state) -> None:
    if state is None:
        return
    if hasattr(filt, "load_state_dict"):
        filt.load_state_dict(state)
    else:
        for k, v in state.items():
            setattr(filt, k, v)


def _truncate_csv(csv_path: Path, episodes: int) -> None:
    """Keep the header and the first ``episodes`` rows (rows after a checkpoint are re-run)."""
    if not csv_path.exists():
        return
    lines = csv_path.read_text().splitlines(keepends=True)
    csv_path.write_text("".join(lines[: episodes + 1]))


def _finished_state(csv_path: Path, episodes: int) -> dict | None:
    """The checkpoint state of a run whose CSV holds at least ``episodes`` rows, read from its
    last row; ``None`` if it holds fewer (or none)."""
    rows = read_episodes(csv_path) if csv_path.exists() else []
    if len(rows) < episodes:
        return None
    last = rows[-1]
    return {
        "episodes": len(rows),
        "total_steps": int(last["total_steps"]),
        "wall_time_s": last["wall_time_s"],
    }


def _set_aside(csv_path: Path) -> None:
    """Before a fresh start: a CSV with episodes but no checkpoint to resume them from is kept
    as ``episodes.<n>.csv`` (the first free n), never deleted."""
    if not csv_path.exists() or not read_episodes(csv_path):
        csv_path.unlink(missing_ok=True)
        return
    n = 1
    while (kept := csv_path.with_name(f"episodes.{n}.csv")).exists():
        n += 1
    csv_path.rename(kept)
    warnings.warn(
        f"{csv_path} had no checkpoint to resume from: kept as {kept.name}, starting afresh",
        stacklevel=3,
    )


def train(cfg: TrainConfig) -> TrainResult:
    """Run (or resume, or return at once if finished) the training run of ``cfg``."""
    cfg.validate()
    torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, final = out / "episodes.csv", out / "model.zip"
    cfg_path = out / "config.json"
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        keys = (
            "env",
            "filter",
            "seed",
            "disturbance",
            "net_arch",
            "train_freq",
            "gradient_steps",
            "batch_size",
            "learning_starts",
            "n_envs",
            "filter_params",
            "intervention_penalty",
            "ent_coef",
            "latency",
        )
        old.setdefault("intervention_penalty", 0.0)  # runs from before the option
        old.setdefault("ent_coef", "auto")
        old.setdefault("latency", 0.0)
        new = cfg.to_json()
        diff = [k for k in keys if old.get(k) != new[k]]
        if diff:
            said = ", ".join(f"{k} {old.get(k)!r} (asked: {new[k]!r})" for k in diff)
            raise ValueError(f"{out} holds a run with different {said}; choose another --out")
    cfg_path.write_text(json.dumps(cfg.to_json(), indent=2))

    ckpt_state = out / "checkpoint" / CHECKPOINT_STATE
    state = json.loads(ckpt_state.read_text()) if ckpt_state.exists() else None
    if state is None and final.exists():
        # A finished run kept without its checkpoint (as committed: model, CSV, config).
        state = _finished_state(csv_path, cfg.episodes)
        if state is None:
            raise ValueError(
                f"{out} holds a finished run of {len(read_episodes(csv_path))} episodes without "
                f"its checkpoint: it cannot be extended to {cfg.episodes}; choose another --out"
            )
    if state and state["episodes"] >= cfg.episodes and final.exists():
        return TrainResult(
            out, state["episodes"], state["total_steps"], state["wall_time_s"], csv_path, final
        )

    venv = _vec_env(cfg)
    wrappers = _wrappers(venv)
    if state:
        model = SafeSAC.load(out / "checkpoint" / "model.zip", env=venv, device="cpu")
        model.load_replay_buffer(out / "checkpoint" / "replay.pkl")
        with open(out / "checkpoint" / "filters.pkl", "rb") as fh:
            for w, fstate in zip(wrappers, pickle.load(fh)):
                _restore_filter(w.filter, fstate)
        _truncate_csv(csv_path, state["episodes"])
        start_ep, start_wall = state["episodes"], state["wall_time_s"]
    else:
        _set_aside(csv_path)
        model = _new_model(cfg, venv, out)
        start_ep, start_wall = 0, 0.0

    logger: EpisodeLogger

    def on_episode_end(n: int) -> None:
        if n % cfg.checkpoint_every == 0 and n < cfg.episodes:
            _save_checkpoint(model, wrappers, out, n, logger.wall_time)

    logger = EpisodeLogger(
        csv_path, cfg.episodes, cfg.progress, start_ep, start_wall, on_episode_end
    )
    max_steps = venv.envs[0].unwrapped.max_episode_steps
    budget = (cfg.episodes - start_ep + cfg.n_envs) * max_steps + 1
    model.learn(
        total_timesteps=budget,
        callback=logger,
        reset_num_timesteps=state is None,
        tb_log_name="sac",
        progress_bar=False,
    )
    model.save(final)
    _save_checkpoint(model, wrappers, out, logger.episodes, logger.wall_time)
    venv.close()
    return TrainResult(
        out, logger.episodes, int(model.num_timesteps), logger.wall_time, csv_path, final
    )


def episodes_table(out) -> list[dict]:
    """The per-episode rows of a finished or running run."""
    return read_episodes(Path(out) / "episodes.csv")


def violation_rates(rows: list[dict], block: int) -> list[float]:
    """Share of episodes in each block of ``block`` episodes in which the state left the safe
    set at least once (the paper's Tables 1-2)."""
    v = np.array([r["violated"] for r in rows], dtype=float)
    return [float(v[i : i + block].mean()) for i in range(0, len(v) - block + 1, block)]
