"""``dobcbf eval``: roll out a saved policy with and without its safety filter."""

from __future__ import annotations

from pathlib import Path

from dobcbf.filter import CONFIGS
from dobcbf.sim.envs import ENV_IDS
from dobcbf.sim.envs.filter_wrapper import FILTER_CHOICES
from dobcbf.sim.rl.train_cli import LATENCY_HELP, latency_seconds


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eval",
        help="evaluate a saved policy, with and without the filter",
        description="Roll out a trained policy (model.zip or a run folder) behind each of the "
        "given filters and write trajectories (.npz) and a summary (.json) per filter.",
    )
    p.add_argument("policy", help="model.zip or a run folder of `dobcbf train`")
    p.add_argument(
        "--env",
        choices=sorted(ENV_IDS),
        help="the env to roll out on (default: the one in the run's config.json; "
        "needed for a model.zip outside a run folder)",
    )
    p.add_argument(
        "--filters",
        default="dob-cbf,none",
        help=f"comma list of {', '.join(FILTER_CHOICES)} (default: dob-cbf,none)",
    )
    p.add_argument(
        "--config",
        choices=CONFIGS,
        help="DobCbfFilter configuration of dob-cbf (default: the run folder's, else the "
        "model's default: robust for the quadrotor, paper for the unicycle)",
    )
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=1000, help="first reset seed")
    p.add_argument("--stochastic", action="store_true", help="sample actions (default: mean)")
    p.add_argument("--no-disturbance", action="store_true")
    p.add_argument(
        "--latency",
        type=latency_seconds,
        metavar="L",
        help=LATENCY_HELP.replace("default 0", "default: the run's config.json, else 0"),
    )
    p.add_argument("--out", required=True, help="folder for the trajectories")
    p.set_defaults(func=run)


def run(args) -> int:
    from dobcbf.sim.rl.evaluate import (
        evaluate,
        learned_filter_state,
        load_policy,
        resolve_env,
        run_filter_params,
        run_latency,
        save_trajectories,
    )

    filters = [f.strip() for f in args.filters.split(",") if f.strip()]
    bad = [f for f in filters if f not in FILTER_CHOICES]
    if bad or not filters:
        raise ValueError(f"unknown filter(s) {bad}; choose from {', '.join(FILTER_CHOICES)}")
    model = load_policy(args.policy)
    env = resolve_env(args.policy, args.env)
    run_dir = Path(args.policy) if Path(args.policy).is_dir() else None
    latency = args.latency
    if latency is None:  # the loop the run trained in
        latency = run_latency(args.policy)
    print(f"latency {latency:g} s" + (" (the ideal loop)" if latency == 0.0 else ""))
    for filt in filters:
        # a run folder's filter: the parameters it trained with and (GP-CBF) what it learned
        state = learned_filter_state(run_dir, filt) if run_dir else None
        params = run_filter_params(run_dir, filt) if run_dir else {}
        if args.config and filt == "dob-cbf":
            params["config"] = args.config
        records = evaluate(
            model,
            env,
            filt,
            args.episodes,
            args.seed,
            not args.stochastic,
            not args.no_disturbance,
            filter_state=state,
            filter_params=params,
            latency=latency,
        )
        path = save_trajectories(records, Path(args.out) / f"trajectories_{filt}")
        rets = [r["return"] for r in records]
        viol = sum(r["violated"] for r in records)
        unmet = sum(r["infeasible_steps"] for r in records)
        print(
            f"{filt:11s}: return {sum(rets) / len(rets):.2f} (mean of {len(rets)}), "
            f"{viol}/{len(records)} episodes violated, {unmet} infeasible QP steps; {path}"
        )
    return 0
