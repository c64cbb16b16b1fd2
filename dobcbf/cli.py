"""The ``dobcbf`` command: one entry point, one sub-command per job.

Each sub-command lives in its own module, which exposes ``register(subparsers)``; the module is
imported only when listed here, so ``dobcbf --help`` stays fast and the math has no CLI imports.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (sub-command module, in the order shown by --help)
SUBCOMMANDS = [
    "dobcbf.demo",
    "dobcbf.sim.rl.train_cli",
    "dobcbf.sim.rl.eval_cli",
    "dobcbf.sim.experiments.reproduce_cli",
    "dobcbf.fmu_build",
    "dobcbf.verify",
]


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dobcbf",
        description="DOB-CBF safety filter for reinforcement-learning controllers.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in SUBCOMMANDS:
        if only is None or module_name == only:
            importlib.import_module(module_name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # `dobcbf fmu ...` needs CMake and fmpy only: the other modules import piqp, torch, ...
    parser = build_parser("dobcbf.fmu_build" if argv[:1] == ["fmu"] else None)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"dobcbf {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
