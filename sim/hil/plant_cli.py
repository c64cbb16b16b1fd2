"""``dobcbf-plant``: the emulated vehicle (software hardware-in-the-loop)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys

from dobcbf.bridge.transport import parse_address


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}")
    return v


def _host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    try:
        return host or "127.0.0.1", int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dobcbf-plant",
        description="Emulated vehicle: reads DroneCAN RawCommand (or MAVLink "
        "HIL_ACTUATOR_CONTROLS), integrates the model with its true disturbance, publishes "
        "its state over MAVLink and writes the ground truth to CSV.",
    )
    p.add_argument("--model", default="quadrotor2d", choices=["quadrotor2d", "unicycle"])
    p.add_argument("--model-dt", type=float, default=0.0, help="control period in s (0: model's)")
    p.add_argument("--x0", type=_floats, help="initial state, comma separated (default: model's)")
    p.add_argument(
        "--mavlink",
        default="tcpin:127.0.0.1:4560",
        help="MAVLink simulator port (default tcpin:127.0.0.1:4560, PX4's)",
    )
    p.add_argument(
        "--can",
        default="server",
        choices=["server", "virtual", "off"],
        help="server: serve the CAN bus with python-can-remote (default); off: MAVLink only",
    )
    p.add_argument(
        "--can-server",
        type=_host_port,
        default=("127.0.0.1", 54701),
        help="python-can-remote listen address (default 127.0.0.1:54701)",
    )
    p.add_argument("--can-channel", default="dobcbf-plant", help="virtual bus channel name")
    p.add_argument("--node-id", type=int, default=20, help="DroneCAN node id (default 20)")
    p.add_argument("--lockstep", action="store_true", help="one step per command received")
    p.add_argument("--state-rate", type=float, default=0.0, help="Hz (default: 1/dt)")
    p.add_argument(
        "--state-message", default="odometry", choices=["odometry", "hil_state_quaternion"]
    )
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="real time: wall-clock seconds per vehicle second (default 1; e.g. 4 for a filter "
        "engine too slow for the model's rate: timing stays real, the vehicle's clock slower)",
    )
    p.add_argument("--command-timeout", type=float, default=0.5, help="s before motors stop")
    p.add_argument("--steps", type=_positive_int, help="stop after this many steps (> 0)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--csv", help="ground-truth trajectory CSV (every step, violation column)")
    p.add_argument("--violations-csv", help="CSV of the violating steps only")
    p.add_argument("--summary-file", help="JSON summary (steps, violations, h_min) at exit")
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--compid", type=int, default=1)
    p.add_argument("--signing-key", help="MAVLink 2 signing key file")
    p.add_argument("--wheel-track", type=float, default=0.3, help="unicycle wheel track, m")
    p.add_argument(
        "--thrust-quadratic",
        type=float,
        default=1.0,
        help="ESC thrust curve: quadratic share q of thrust = (1-q) s + q s^2, s the throttle "
        "above idle (default 1: thrust ~ throttle^2; the bridge's downstream.thrust_quadratic)",
    )
    p.add_argument(
        "--idle-throttle",
        type=float,
        default=0.05,
        help="throttle of zero thrust while armed (default 0.05; downstream.idle_throttle)",
    )
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    for noisy in ("dronecan", "can_remote", "can"):  # their INFO lines say nothing actionable
        logging.getLogger(noisy).setLevel(max(logging.WARNING, logging.getLogger().level))
    try:
        parse_address(args.mavlink)
        from dobcbf.bridge.mavlink_link import load_signing_key
        from dobcbf.bridge.wire import build_model
        from dobcbf.sim.hil.plant import Plant

        model = build_model(args.model, args.model_dt)
        key = load_signing_key(args.signing_key) if args.signing_key else None
        plant = Plant(
            model,
            x0=args.x0,
            mavlink_address=args.mavlink,
            can=args.can,
            can_server=args.can_server,
            can_channel=args.can_channel,
            lockstep=args.lockstep,
            state_rate=args.state_rate,
            state_message=args.state_message,
            command_timeout=args.command_timeout,
            csv_path=args.csv,
            violations_csv=args.violations_csv,
            system_id=args.sysid,
            component_id=args.compid,
            node_id=args.node_id,
            signing_key=key,
            wheel_track=args.wheel_track,
            time_scale=args.time_scale,
            thrust_quadratic=args.thrust_quadratic,
            idle_throttle=args.idle_throttle,
        )
    except (ValueError, OSError) as exc:
        print(f"dobcbf-plant: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: plant.stop())
    signal.signal(signal.SIGINT, lambda *_: plant.stop())
    mode = "lockstep" if args.lockstep else "real time"
    print(
        f"dobcbf-plant: ready: {args.model} on {args.mavlink}, CAN {args.can}, {mode}",
        file=sys.stderr,
        flush=True,
    )
    try:
        plant.run(max_steps=args.steps, duration=args.duration)
        if not plant.stopped:
            plant.announce_done()  # the bridge and the policy end with the run
    finally:
        summary = plant.summary()
        plant.close()
        print(json.dumps(summary))
        if args.summary_file:
            with open(args.summary_file, "w") as fh:
                json.dump(summary, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
