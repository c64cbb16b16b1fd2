"""Roll out a saved policy, with or without its safety filter, and keep the trajectories.

``evaluate(policy, env="unicycle", filter="dob-cbf", episodes=5)`` returns one record per
episode (return, length, violated, interventions, arrays of the states, ``u_rl``, ``u_safe``,
barrier values and disturbance estimates); :func:`save_trajectories` writes them to an ``.npz``
plus a summary ``.json``.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np

from dobcbf.qp import UNMET_STATUSES
from dobcbf.sim.rl.safe_sac import SafeSAC
from dobcbf.sim.rl.train import TrainConfig, _restore_filter, make_env


def load_policy(path) -> SafeSAC:
    path = Path(path)
    if path.is_dir():  # a run folder: its final policy, else (unfinished) its last checkpoint
        final, last = path / "model.zip", path / "checkpoint" / "model.zip"
        path = final if final.exists() or not last.exists() else last
    if not path.exists():
        raise FileNotFoundError(f"no saved policy at {path} (expected a model.zip or a run folder)")
    return SafeSAC.load(path, device="cpu")


def run_config(policy_path) -> tuple[Path | None, dict]:
    """The ``config.json`` of the run a policy comes from (a run folder, its ``model.zip`` or its
    ``checkpoint/model.zip``) and its content; ``(None, {})`` for a policy without one."""
    path = Path(policy_path)
    if path.is_dir():
        run_dir = path
    elif path.parent.name == "checkpoint":
        run_dir = path.parent.parent
    else:
        run_dir = path.parent
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        return None, {}
    return cfg_path, json.loads(cfg_path.read_text())


def resolve_env(policy_path, env: str | None) -> str:
    """The env to evaluate on: the one the run trained on (its ``config.json``), which ``env``
    (``--env``) may repeat but not contradict; ``env`` alone for a policy without a run."""
    cfg_path, cfg = run_config(policy_path)
    trained = cfg.get("env")
    if trained is None:
        if env is None:
            raise ValueError(
                f"--env is needed: no config.json of a `dobcbf train` run next to {policy_path}"
            )
        return env
    if env is not None and env != trained:
        raise ValueError(
            f"--env {env} does not match the policy: {cfg_path} says it was trained on "
            f"--env {trained}; leave --env out (the run's env is the default) "
            f"or pass --env {trained}"
        )
    return trained


def run_latency(policy_path) -> float:
    """The latency the run of ``policy_path`` trained with (0 for a policy without a run, or a
    run from before the option)."""
    return float(run_config(policy_path)[1].get("latency", 0.0))


def check_observations(model, wenv, env: str) -> None:
    """A policy trained on another env fails here by name, not deep in SB3's predict."""
    want, got = model.observation_space.shape, wenv.observation_space.shape
    if want != got:
        raise ValueError(
            f"the policy takes observations of shape {want}, but --env {env} gives {got}: "
            "it was trained on another env (a run folder's config.json names it)"
        )


def run_filter_params(run_dir, filter: str) -> dict:
    """The filter parameters the run in ``run_dir`` trained with (e.g. the quadrotor's
    ``config``), if it trained with ``filter``; else ``{}``."""
    cfg_path = Path(run_dir) / "config.json"
    if not cfg_path.exists():
        return {}
    cfg = json.loads(cfg_path.read_text())
    return dict(cfg.get("filter_params") or {}) if cfg.get("filter") == filter else {}


def learned_filter_state(run_dir, filter: str):
    """What the run in ``run_dir`` taught its filter (the GP-CBF's data and fit), if it trained
    with ``filter`` and saved a checkpoint; else None (DOB-CBF and the others learn nothing)."""
    run_dir = Path(run_dir)
    cfg_path, state_path = run_dir / "config.json", run_dir / "checkpoint" / "filters.pkl"
    if not (cfg_path.exists() and state_path.exists()):
        return None
    if json.loads(cfg_path.read_text()).get("filter") != filter:
        return None
    with open(state_path, "rb") as fh:
        return pickle.load(fh)[0]


def evaluate(
    policy,
    env: str,
    filter: str,
    episodes: int = 5,
    seed: int = 0,
    deterministic: bool = True,
    disturbance: bool = True,
    env_params: dict | None = None,
    filter_state=None,
    filter_params: dict | None = None,
    latency: float = 0.0,
) -> list[dict]:
    """Run ``episodes`` episodes of ``policy`` (a model or a path) on ``env`` behind ``filter``;
    ``env_params`` go to the env's constructor (e.g. ``max_episode_steps``), ``filter_params``
    to the filter's (e.g. ``{"config": "paper"}``, as in training), ``filter_state``
    (see :func:`learned_filter_state`) restores what the filter learned in training;
    ``latency``: the plant's commands act that long after their measurement, the filter built
    for it (as ``TrainConfig.latency``; a run's is :func:`run_latency`)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    model = policy if isinstance(policy, SafeSAC) else load_policy(policy)
    cfg = TrainConfig(
        env=env,
        filter=filter,
        disturbance=disturbance,
        env_params=dict(env_params or {}),
        filter_params=dict(filter_params or {}),
        latency=latency,
    ).validate()
    wenv = make_env(cfg)
    try:
        check_observations(model, wenv, env)
    except ValueError:
        wenv.close()
        raise
    if filter_state is not None:
        _restore_filter(wenv.filter, filter_state)
    records = []
    for ep in range(episodes):
        obs, info = wenv.reset(seed=seed + ep)
        states, u_rl, u_safe, hs, d_hat, d_true = [info["state"]], [], [], [info["h"]], [], []
        ret, interventions, infeasible = 0.0, 0, 0
        violated, done = bool(info["cost"]), False
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, term, trunc, info = wenv.step(action)
            done = term or trunc
            ret += reward
            interventions += info["intervened"]
            infeasible += info["filter_status"] in UNMET_STATUSES
            violated |= bool(info["cost"])
            states.append(info["state"])
            u_rl.append(info["u_rl"])
            u_safe.append(info["u_safe"])
            hs.append(info["h"])
            d_hat.append(info["d_hat"])
            d_true.append(info.get("d_true", np.full_like(info["d_hat"], np.nan)))
        records.append(
            {
                "episode": ep,
                "return": float(ret),
                "length": len(u_rl),
                "violated": bool(violated),
                "interventions": int(interventions),
                "infeasible_steps": int(infeasible),
                "termination": info.get("termination") or "time_limit",
                "states": np.array(states),
                "u_rl": np.array(u_rl),
                "u_safe": np.array(u_safe),
                "h": np.array(hs),
                "d_hat": np.array(d_hat),
                "d_true": np.array(d_true),
            }
        )
    wenv.close()
    return records


def save_trajectories(records: list[dict], path) -> Path:
    """Write ``path`` (``.npz``, arrays keyed ``<field>_<episode>``) and ``path`` with
    ``.json`` (the scalar summary of each episode)."""
    path = Path(path).with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays, summary = {}, []
    for r in records:
        scalars = {k: v for k, v in r.items() if not isinstance(v, np.ndarray)}
        summary.append(scalars)
        for k, v in r.items():
            if isinstance(v, np.ndarray):
                arrays[f"{k}_{r['episode']}"] = v
    np.savez_compressed(path, **arrays)
    path.with_suffix(".json").write_text(json.dumps(summary, indent=2))
    return path
