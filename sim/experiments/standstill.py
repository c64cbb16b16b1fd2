"""Where a deterministic policy comes to rest, and what its actor and critic say there.

A SAC policy can stand still short of the goal under its mean action while its stochastic
episodes reach the goal (results/unicycle3/tries/README.md). ``standstill(policy)`` runs one
deterministic episode from the env's fixed start behind the run's filter (env, filter and their
parameters from the run's ``config.json``). It returns the last state and action, whether the
episode reached the goal, the filter's interventions and, at the last observation, the
deterministic action, the actor's pre-tanh mean and standard deviation, and the critic's Q (the
smaller of its two heads) over a grid of the policy's scaled actions ``[-1, 1]^2``. A flat Q
that is higher at both ends of the turn rate than in its middle says that the mean action sits
between two equally good ones.

    python -m dobcbf.sim.experiments.standstill RUN_OR_POLICY [--grid 9] [--seed 0]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def standstill(policy, grid: int = 9, seed: int = 0) -> dict:
    """The deterministic episode's end and the actor and critic there (see module doc)."""
    import torch

    from dobcbf.sim.rl.evaluate import load_policy, run_config
    from dobcbf.sim.rl.train import TrainConfig, make_env

    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 2:
        raise ValueError(f"grid must be an integer >= 2, got {grid!r}")
    cfg_path, cfg = run_config(policy)
    if cfg_path is None:
        raise ValueError(f"no config.json of a `dobcbf train` run next to {policy}")
    model = load_policy(policy)
    keys = ("env", "filter", "env_params", "filter_params", "latency", "disturbance")
    env = make_env(TrainConfig(**{k: cfg[k] for k in keys if k in cfg}).validate())
    if env.action_space.shape != (2,):
        raise ValueError(f"the Q grid covers 2 action dimensions, the env has {env.action_space}")
    obs, _ = env.reset(seed=seed)
    steps = interventions = 0
    info, done = {}, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
        steps += 1
        interventions += bool(info["intervened"])
    # the actor and critic at the last observation (where a standstill rests): its action, and
    # the critic's grid over the policy's own [-1, 1] scale
    action, _ = model.predict(obs, deterministic=True)
    scaled = model.policy.scale_action(np.asarray(action, np.float32))
    o = torch.as_tensor(np.asarray(obs, np.float32)[None])
    axis = np.linspace(-1.0, 1.0, grid)
    actions = torch.as_tensor([[a0, a1] for a0 in axis for a1 in axis], dtype=torch.float32)
    with torch.no_grad():
        mean, log_std, _ = model.actor.get_action_dist_params(o)
        q = torch.min(*model.critic(o.repeat(len(actions), 1), actions)).reshape(grid, grid)
        q_mean = torch.min(*model.critic(o, torch.as_tensor(scaled[None], dtype=torch.float32)))
    return {
        "steps": steps,
        "termination": info.get("termination") or "time_limit",
        "interventions": interventions,
        "state": [float(v) for v in env.unwrapped.state],
        "observation": [float(v) for v in obs],
        "action": [float(v) for v in action],
        "pre_tanh_mean": mean[0].tolist(),
        "std": log_std.exp()[0].tolist(),
        "q_axis": axis.tolist(),  # rows: action[0], columns: action[1]
        "q": q.numpy().round(4).tolist(),
        "q_at_action": float(q_mean.item()),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m dobcbf.sim.experiments.standstill",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("policy", help="a `dobcbf train` run folder or one of its policy .zip files")
    p.add_argument("--grid", type=int, default=9, help="Q grid points per action axis (9)")
    p.add_argument("--seed", type=int, default=0, help="the episode's reset seed (0)")
    args = p.parse_args(argv)
    try:
        out = standstill(args.policy, args.grid, args.seed)
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    q, axis = out.pop("q"), out.pop("q_axis")
    for key, value in out.items():
        print(f"{key}: {json.dumps(value)}")
    print("Q at the last observation (rows: action[0], columns: action[1]):")
    print("      " + " ".join(f"{a:+8.2f}" for a in axis))
    for a, row in zip(axis, q):
        print(f"{a:+5.2f} " + " ".join(f"{v:8.2f}" for v in row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
