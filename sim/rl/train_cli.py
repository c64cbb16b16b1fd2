"""``dobcbf train``: one SAC run with a safety filter in the loop."""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

from dobcbf.filter import CONFIGS
from dobcbf.sim.envs import ENV_IDS
from dobcbf.sim.envs.filter_wrapper import FILTER_CHOICES


def net_arch(text: str) -> tuple[int, ...]:
    """``256x256`` -> ``(256, 256)``."""
    try:
        widths = tuple(int(w) for w in text.lower().split("x"))
    except ValueError:
        widths = ()
    if not widths or any(w < 1 for w in widths):
        raise argparse.ArgumentTypeError(f"--net must look like 256x256, got {text!r}")
    return widths


def check_ent_coef(value) -> str | float:
    """``ent_coef`` as stable-baselines3's SAC takes it: ``"auto"``, ``"auto_X"`` or ``X``, with
    ``X`` a finite number > 0 (a number given as text is read as one)."""
    text = str(value).strip()
    if text == "auto":
        return "auto"
    learned = text.startswith("auto_")
    try:
        number = float(text[len("auto_") :] if learned else text)
    except ValueError:
        number = math.nan
    if not 0.0 < number < math.inf:
        raise ValueError(
            f"ent_coef must be 'auto', 'auto_X' or a number X > 0 (X finite), got {value!r}"
        )
    return f"auto_{number!r}" if learned else number


def ent_coef_argument(text: str) -> str | float:
    """``--ent-coef``: :func:`check_ent_coef` with argparse's error."""
    try:
        return check_ent_coef(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).replace("ent_coef", "--ent-coef", 1)) from None


def add_sac_arguments(p: argparse.ArgumentParser) -> None:
    """The SAC and speed-lever options shared by ``train`` and ``reproduce``."""
    g = p.add_argument_group("SAC (defaults: the draft code's settings)")
    g.add_argument("--net", type=net_arch, default=(256, 256), help="hidden layers (256x256)")
    g.add_argument("--train-freq", type=int, default=1, help="env steps between updates (1)")
    g.add_argument("--gradient-steps", type=int, default=1, help="gradient steps per update (1)")
    g.add_argument("--learning-starts", type=int, default=5000, help="random warm-up steps")
    g.add_argument("--batch-size", type=int, default=256)
    g.add_argument("--n-envs", type=int, default=1, help="vectorized envs (1)")
    g.add_argument("--threads", type=int, default=1, help="torch threads per run (1)")
    g.add_argument(
        "--ent-coef",
        type=ent_coef_argument,
        default="auto",
        metavar="auto|auto_X|X",
        help="SAC's entropy coefficient: auto (stable-baselines3's default, learned from 1.0), "
        "auto_X (learned from X) or a fixed X > 0",
    )
    g.add_argument(
        "--intervention-penalty",
        type=float,
        default=0.0,
        metavar="BETA",
        help="also store each proposal the filter replaced, its reward lowered by "
        "BETA * ||a_rl - a_safe||^2 (0: the paper's Algorithm 1, applied actions only)",
    )


def latency_seconds(text: str) -> float:
    """``--latency``: a number of seconds >= 0 (the env checks its upper end, 2 dt)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value >= 0.0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"--latency must be seconds >= 0, got {text!r}")
    return value


LATENCY_HELP = (
    "seconds from a measurement to its command acting on the plant (0 to 2 dt; default 0, "
    "the ideal loop). The plant is the delayed loop of dobcbf.deployed (the previous command "
    "acts until then) and the filter is built for it (latency = latency_min = L): "
    "dob-cbf --config robust and none only. A Jacobi co-simulation master: L = dt"
)


def env_kwarg(text: str) -> tuple[str, object]:
    """``KEY:VALUE`` of ``--env-kwargs`` (rl-baselines3-zoo's form); the value read as JSON
    (a number, true/false, a list) or else kept as a string."""
    key, sep, value = text.partition(":")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(
            f"expected KEY:VALUE (e.g. distance:geodesic), got {text!r}"
        )
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


def add_env_kwargs_argument(p: argparse.ArgumentParser) -> None:
    """``--env-kwargs`` of ``train`` and ``reproduce``: keywords of the env's constructor."""
    p.add_argument(
        "--env-kwargs",
        type=env_kwarg,
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="keywords for the env's constructor, e.g. distance:geodesic (the unicycle's "
        "progress around the obstacles, docs/rl.md)",
    )


def add_latency_argument(p: argparse.ArgumentParser) -> None:
    """``--latency`` of ``train`` and ``reproduce``."""
    p.add_argument("--latency", type=latency_seconds, default=0.0, metavar="L", help=LATENCY_HELP)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train SAC with a safety filter in the loop",
        description="Train SAC on a benchmark env with the chosen safety filter between policy "
        "and plant; the replay buffer stores the applied (filtered) action. Writes "
        "episodes.csv, checkpoints, model.zip and TensorBoard logs to --out; running again "
        "with the same --out resumes from the last checkpoint.",
    )
    p.add_argument("--env", required=True, choices=sorted(ENV_IDS), help="benchmark system")
    p.add_argument("--filter", default="dob-cbf", choices=FILTER_CHOICES, help="safety filter")
    p.add_argument(
        "--config",
        choices=CONFIGS,
        help="DobCbfFilter configuration of --filter dob-cbf (default: the model's, robust for "
        "the quadrotor and paper for the unicycle)",
    )
    p.add_argument("--episodes", type=int, default=200, help="training episodes (200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="run folder (resumed if it holds a checkpoint)")
    p.add_argument("--fresh", action="store_true", help="delete --out first instead of resuming")
    p.add_argument("--checkpoint-every", type=int, default=25, help="episodes between checkpoints")
    p.add_argument("--max-episode-steps", type=int, help="episode length (env default: 400)")
    p.add_argument(
        "--no-disturbance", action="store_true", help="plant without its true disturbance"
    )
    add_latency_argument(p)
    add_env_kwargs_argument(p)
    p.add_argument(
        "--gp-max-points",
        type=int,
        metavar="N",
        help="--filter gp-cbf: the GP's data cap (default: the filter's, 3000; --protocol fast "
        "runs use 500; each refit is O(N^3), docs/rl.md)",
    )
    p.add_argument("--init-policy", help="model.zip to start from (e.g. a pre-trained policy)")
    p.add_argument("--no-tensorboard", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_sac_arguments(p)
    p.set_defaults(func=run)


def config_from_args(args, out: str, **overrides):
    from dobcbf.sim.rl.train import TrainConfig

    env_params = dict(getattr(args, "env_kwargs", None) or [])
    if getattr(args, "max_episode_steps", None):
        env_params["max_episode_steps"] = args.max_episode_steps
    kw = dict(
        env=args.env,
        filter=args.filter,
        episodes=args.episodes,
        seed=args.seed,
        out=out,
        net_arch=args.net,
        learning_starts=args.learning_starts,
        train_freq=args.train_freq,
        gradient_steps=args.gradient_steps,
        batch_size=args.batch_size,
        n_envs=args.n_envs,
        torch_threads=args.threads,
        intervention_penalty=args.intervention_penalty,
        ent_coef=args.ent_coef,
        latency=getattr(args, "latency", 0.0),
        env_params=env_params,
    )
    config = getattr(args, "config", None)
    if config:
        if args.filter != "dob-cbf":
            raise ValueError(f"--config applies to --filter dob-cbf, not {args.filter!r}")
        kw["filter_params"] = {"config": config}
    cap = getattr(args, "gp_max_points", None)
    if cap is not None:
        if args.filter != "gp-cbf":
            raise ValueError(f"--gp-max-points applies to --filter gp-cbf, not {args.filter!r}")
        if cap < 1:
            raise ValueError(f"--gp-max-points must be an integer >= 1, got {cap}")
        kw["filter_params"] = {"max_points": cap}
    kw.update(overrides)
    return TrainConfig(**kw).validate()


def run(args) -> int:
    from dobcbf.sim.rl.train import train

    if args.fresh and Path(args.out).exists():
        shutil.rmtree(args.out)
    cfg = config_from_args(
        args,
        args.out,
        checkpoint_every=args.checkpoint_every,
        disturbance=not args.no_disturbance,
        init_policy=args.init_policy,
        tensorboard=not args.no_tensorboard,
        progress=not args.no_progress,
    )
    res = train(cfg)
    print(
        f"{res.episodes} episodes, {res.total_steps} steps in {res.wall_time_s:.0f} s; "
        f"episodes: {res.csv}; policy: {res.model}"
    )
    return 0
