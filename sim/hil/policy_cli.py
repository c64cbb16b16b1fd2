"""``dobcbf-policy``: stream a scripted controller's or a SAC policy's commands over MAVLink."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dobcbf-policy",
        description="Policy stub: reads the vehicle state over MAVLink and streams "
        "HIL_ACTUATOR_CONTROLS at the model's rate (or one per state in --lockstep).",
    )
    p.add_argument("--model", default="quadrotor2d", choices=["quadrotor2d", "unicycle"])
    p.add_argument("--model-dt", type=float, default=0.0, help="control period in s (0: model's)")
    p.add_argument(
        "--controller",
        default="pd-track",
        help="scripted controller: adversarial, pd-track, random (quadrotor also: outward, "
        "flip = one rotor full and the other off, climb = both full)",
    )
    p.add_argument("--sac", metavar="ZIP", help="a saved SAC policy (overrides --controller)")
    p.add_argument(
        "--connect",
        default="udpin:127.0.0.1:14540",
        help="the vehicle link (default udpin:127.0.0.1:14540: listen where PX4's onboard link, "
        "and the bridge, sends, as MAVSDK does; udpout:127.0.0.1:14580 talks to the bridge's "
        "port instead; tcp:127.0.0.1:4560 to the plant directly, without the filter)",
    )
    p.add_argument("--lockstep", action="store_true", help="one command per new state sample")
    p.add_argument("--rate", type=float, default=0.0, help="command rate in Hz (default 1/dt)")
    p.add_argument(
        "--time-scale", type=float, default=1.0, help="as the plant's: wall s per vehicle s"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random controller")
    p.add_argument("--sysid", type=int, default=245, help="MAVLink system id (default 245)")
    p.add_argument("--compid", type=int, default=190, help="MAVLink component id (default 190)")
    p.add_argument("--signing-key", help="MAVLink 2 signing key file")
    p.add_argument("--max-commands", type=int, help="stop after this many commands")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument(
        "--keep-running",
        action="store_true",
        help="keep going when the plant announces the end of its run (default: exit with it)",
    )
    p.add_argument("--summary-file", help="JSON summary at exit")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    for noisy in ("dronecan", "can_remote", "can"):  # their INFO lines say nothing actionable
        logging.getLogger(noisy).setLevel(max(logging.WARNING, logging.getLogger().level))
    try:
        from dobcbf.bridge.mavlink_link import load_signing_key
        from dobcbf.bridge.wire import build_model
        from dobcbf.sim.hil.policy import PolicyRunner, make_controller

        model = build_model(args.model, args.model_dt)
        controller = make_controller(args.controller, model, seed=args.seed, sac_path=args.sac)
        key = load_signing_key(args.signing_key) if args.signing_key else None
        runner = PolicyRunner(
            model,
            controller,
            address=args.connect,
            lockstep=args.lockstep,
            rate=args.rate,
            system_id=args.sysid,
            component_id=args.compid,
            signing_key=key,
            exit_with_plant=not args.keep_running,
            time_scale=args.time_scale,
        )
    except (ValueError, OSError, FileNotFoundError) as exc:
        print(f"dobcbf-policy: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: runner.stop())
    signal.signal(signal.SIGINT, lambda *_: runner.stop())
    source = f"SAC {args.sac}" if args.sac else f"controller {args.controller}"
    print(f"dobcbf-policy: ready: {source} -> {args.connect}", file=sys.stderr, flush=True)
    try:
        runner.run(max_commands=args.max_commands, duration=args.duration)
    finally:
        summary = runner.summary()
        runner.close()
        print(json.dumps(summary))
        if args.summary_file:
            with open(args.summary_file, "w") as fh:
                json.dump(summary, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
