"""``dobcbf reproduce``: regenerate the paper's Tables 1-2 and Figures 2-4."""

from __future__ import annotations

from dataclasses import replace

from dobcbf.sim.train_cli import add_sac_arguments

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
    p.add_argument("--out", required=True, help="output folder (runs and results)")
    p.add_argument("--systems", default="unicycle,quadrotor2d", help="comma list of systems")
    p.add_argument("--quick", action="store_true", help="tiny smoke protocol (seconds)")
    p.add_argument("--seeds", type=int, help="override the number of seeds")
    p.add_argument("--episodes", type=int, help="override the episodes per run (blocks: 1/4)")
    p.add_argument("--methods", help="comma list of filters/labels to run (default: all)")
    p.add_argument("--workers", type=int, default=2, help="parallel runs (local pool; default 2)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", help="Ray cluster address (with --backend ray)")
    p.add_argument(
        "--gp-max-points",
        type=int,
        default=3000,
        help="GP-CBF data cap (paper: 3000; each refit is O(points^3), see docs/rl.md)",
    )
    p.add_argument("--analyse-only", action="store_true", help="no training, outputs only")
    p.add_argument("--note", action="append", default=[], help="a line for report.md's notes")
    p.add_argument("--no-progress", action="store_true")
    add_sac_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from dobcbf.sim.reproduce import reproduce
    from dobcbf.sim.reproduce_protocol import PAPER, quick, resized

    systems = [s.strip() for s in args.systems.split(",") if s.strip()]
    bad = [s for s in systems if s not in SYSTEMS]
    if bad or not systems:
        raise ValueError(f"unknown system(s) {bad}; choose from {', '.join(SYSTEMS)}")
    methods = [m.strip() for m in args.methods.split(",")] if args.methods else None
    protocols = []
    for system in systems:
        p = quick(PAPER[system]) if args.quick else PAPER[system]
        p = resized(p, args.seeds, args.episodes, methods)
        gp = {"max_points": args.gp_max_points} if args.gp_max_points != 3000 else {}
        protocols.append(replace(p, filter_params={"gp-cbf": gp} if gp else {}))
    base = {
        "net_arch": args.net,
        "train_freq": args.train_freq,
        "gradient_steps": args.gradient_steps,
        "learning_starts": args.learning_starts,
        "batch_size": args.batch_size,
        "n_envs": args.n_envs,
        "torch_threads": args.threads,
        "intervention_penalty": args.intervention_penalty,
        "tensorboard": False,
    }
    results = reproduce(args.out, protocols, base, args.workers, args.backend, args.address,
                        train_runs=not args.analyse_only, progress=not args.no_progress,
                        notes=args.note)  # fmt: skip
    for system, res in results.items():
        print(f"{system} ({res['protocol']}):")
        for label, m in res["methods"].items():
            rates = ", ".join(f"{v:.1f}%" for v in m["violations"]["mean_pct"])
            print(f"  {label:26s} violation rate per block: {rates}")
    print(f"report: {args.out}/report.md")
    return 0
