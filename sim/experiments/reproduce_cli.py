"""``dobcbf reproduce``: regenerate the paper's Tables 1-2 and Figures 2-4."""

from __future__ import annotations

from dataclasses import replace

from dobcbf.sim.rl.train_cli import add_env_kwargs_argument, add_latency_argument, add_sac_arguments

SYSTEMS = ("unicycle", "quadrotor2d")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="rerun the paper's experiments and write tables, figures and a report",
        description="Train every (method, seed) of the paper's protocol for each system "
        "(unicycle: 5 seeds x 200 episodes, DOB-CBF and GP-CBF; quadrotor: 5 seeds x 2000 "
        "episodes, DOB-CBF, GP-CBF and GP-CBF with a policy pre-trained on the nominal model), "
        "then write table_unicycle.md / table_quadrotor.md, PNG figures, results.json and "
        "report.md to --out. "
        "Runs resume from their checkpoints; --analyse-only rebuilds the outputs from them.",
    )
    p.add_argument("--out", required=True, help="output folder (results; runs too unless --runs)")
    p.add_argument(
        "--runs",
        help="folder of the runs (<runs>/<system>/<method>/seed<N>; default --out), e.g. a "
        "committed results/.../episodes folder to rebuild its tables with --analyse-only",
    )
    p.add_argument("--systems", default="unicycle,quadrotor2d", help="comma list of systems")
    p.add_argument(
        "--protocol",
        choices=("fast", "paper"),
        default="paper",
        help="SAC settings of every run: fast = 64x64 networks, train_freq 4, gradient_steps 2, "
        "GP-CBF capped at 500 points (the committed tables); paper = 256x256, one update per "
        "step, 3000 GP points (the draft code's; default). --net, --train-freq, "
        "--gradient-steps and --gp-max-points override single settings",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="smoke run of the whole pipeline: 2 seeds x 4 episodes of 30 steps, 32x32 "
        "networks (about 80 s on two cores; its numbers are no result)",
    )
    p.add_argument("--seeds", type=int, help="override the number of seeds")
    p.add_argument("--episodes", type=int, help="override the episodes per run (blocks: 1/4)")
    p.add_argument("--methods", help="comma list of filters/labels to run (default: all)")
    p.add_argument("--workers", type=int, default=2, help="parallel runs (local pool; default 2)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", help="Ray cluster address (with --backend ray)")
    p.add_argument(
        "--gp-max-points",
        type=int,
        help="GP-CBF data cap (default: the protocol's, fast 500, paper 3000; each refit is "
        "O(points^3), see docs/rl.md)",
    )
    p.add_argument("--analyse-only", action="store_true", help="no training, outputs only")
    p.add_argument("--note", action="append", default=[], help="a line for report.md's notes")
    p.add_argument("--no-progress", action="store_true")
    add_latency_argument(p)
    add_env_kwargs_argument(p)
    add_sac_arguments(p)
    # the preset's settings unless given: these options default to None here
    for action in p._actions:
        if action.dest in PRESET_OPTIONS and action.default is not None:
            action.default = None
            action.help = (action.help or "").split(" (")[0] + " (default: the --protocol's)"
    p.set_defaults(func=run)


# CLI option dest -> preset setting
PRESET_OPTIONS = {
    "net": "net_arch",
    "train_freq": "train_freq",
    "gradient_steps": "gradient_steps",
    "gp_max_points": "gp_max_points",
}


def check_latency_methods(protocols, latency: float) -> None:
    """Refuse, before any run starts, a ``--latency`` that a protocol's method cannot run in
    (its filter does not model latency), naming the method and the ``--methods`` way out."""
    from dobcbf.sim.envs.filter_wrapper import loop_filter_params
    from dobcbf.sim.rl.train import TrainConfig, make_env

    for p in protocols:
        cfg = TrainConfig(env=p.system, env_params=dict(p.env_params), latency=latency)
        env = make_env(cfg, filtered=False)
        model = env.unwrapped.model
        env.close()
        for m in p.methods:
            try:
                loop_filter_params(m.filter, model, latency, m.filter_params(p))
            except ValueError as exc:
                raise ValueError(
                    f"--latency {latency:g}: method {m.label!r} of {p.system}: {exc}; "
                    "leave it out with --methods"
                ) from None


def run(args) -> int:
    from dobcbf.sim.experiments.protocol import PAPER, preset_settings, quick, resized
    from dobcbf.sim.experiments.reproduce import reproduce

    systems = [s.strip() for s in args.systems.split(",") if s.strip()]
    bad = [s for s in systems if s not in SYSTEMS]
    if bad or not systems:
        raise ValueError(f"unknown system(s) {bad}; choose from {', '.join(SYSTEMS)}")
    methods = [m.strip() for m in args.methods.split(",")] if args.methods else None
    overrides = {key: getattr(args, dest, None) for dest, key in PRESET_OPTIONS.items()}
    settings, preset = preset_settings(args.protocol, overrides)
    protocols = []
    for system in systems:
        p = quick(PAPER[system]) if args.quick else replace(PAPER[system], preset=preset)
        p = resized(p, args.seeds, args.episodes, methods)
        cap = settings["gp_max_points"]
        gp = {"max_points": cap} if cap != 3000 else {}  # 3000: the filter's own default
        env_params = {**p.env_params, **dict(args.env_kwargs)}
        protocols.append(
            replace(p, filter_params={"gp-cbf": gp} if gp else {}, env_params=env_params)
        )
    base = {
        "net_arch": settings["net_arch"],
        "train_freq": settings["train_freq"],
        "gradient_steps": settings["gradient_steps"],
        "learning_starts": args.learning_starts,
        "batch_size": args.batch_size,
        "n_envs": args.n_envs,
        "torch_threads": args.threads,
        "intervention_penalty": args.intervention_penalty,
        "ent_coef": args.ent_coef,
        "latency": args.latency,
        "tensorboard": False,
    }
    if args.latency:
        check_latency_methods(protocols, args.latency)
    results = reproduce(
        args.out,
        protocols,
        base,
        args.workers,
        args.backend,
        args.address,
        train_runs=not args.analyse_only,
        progress=not args.no_progress,
        notes=args.note,
        runs=args.runs,
    )
    for system, res in results.items():
        print(f"{system} ({res['protocol']}):")
        for label, m in res["methods"].items():
            rates = ", ".join(f"{v:.1f}%" for v in m["violations"]["mean_pct"])
            print(f"  {label:26s} violation rate per block: {rates}")
    print(f"report: {args.out}/report.md")
    return 0
