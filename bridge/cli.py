"""``dobcbf-bridge``: the inline safety-filter process between a policy and the actuators."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys

from .config import load_config, parse_override

# flag -> config key; every address and timeout is both
_FLAGS = [
    ("--model", "model", str, "quadrotor2d or unicycle (default quadrotor2d)"),
    ("--model-dt", "model_dt", float, "control period in s; 0 keeps the model's (default 0)"),
    ("--upstream", "upstream.address", str, "policy link (default udpout:127.0.0.1:14540)"),
    ("--upstream-bind", "upstream.bind", str, "local port of a udpout policy link (14580)"),
    ("--plant", "downstream.mavlink", str, "plant MAVLink link (default tcp:127.0.0.1:4560)"),
    ("--downstream", "downstream.kind", str, "actuator output: can or mavlink (default can)"),
    ("--can-interface", "downstream.can_interface", str, "python-can interface (default remote)"),
    (
        "--can-channel",
        "downstream.can_channel",
        str,
        "python-can channel (default ws://127.0.0.1:54701/)",
    ),
    ("--node-id", "downstream.node_id", int, "DroneCAN node id (default 10)"),
    ("--gcs", "telemetry.address", str, "telemetry link (default udpout:127.0.0.1:14550)"),
    ("--telemetry-rate", "telemetry.rate_hz", float, "NAMED_VALUE_FLOAT rate in Hz (default 10)"),
    ("--sysid", "bridge.system_id", int, "own MAVLink system id (default 1)"),
    ("--compid", "bridge.component_id", int, "own MAVLink component id (default 191)"),
    ("--state-timeout", "state.timeout", float, "s before the state is stale (default 0.1)"),
    ("--upstream-timeout", "upstream.timeout", float, "s of policy silence (default 0.25)"),
    ("--engine", "engine.kind", str, "filter engine: core (default), python or fmu"),
    ("--fmu", "engine.fmu_path", str, "FMU file for --engine fmu"),
    ("--signing-key", "signing.key_file", str, "MAVLink 2 signing key file (32 bytes or hex)"),
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dobcbf-bridge",
        description="DOB-CBF safety filter between a policy (MAVLink) and the actuators "
        "(DroneCAN or MAVLink). Settings: defaults < --config TOML < flags < --set.",
    )
    p.add_argument("--config", metavar="TOML", help="configuration file (see examples/)")
    for flag, _key, typ, text in _FLAGS:
        p.add_argument(flag, type=typ, default=None, help=text)
    p.add_argument(
        "--allow",
        action="append",
        metavar="SYSID:COMPID",
        help="command source to accept (repeatable; replaces upstream.allowlist; default 245:190)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override any config key, e.g. --set failsafe.safe_command=[0.0,0.0]",
    )
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--stats-file", help="write counters and latency percentiles as JSON at exit")
    p.add_argument("--print-config", action="store_true", help="print the effective config, exit")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def _allow(items: list[str]) -> list[list[int]]:
    out = []
    for item in items:
        try:
            s, c = item.split(":")
            out.append([int(s), int(c)])
        except ValueError:
            raise ValueError(f"--allow {item!r}: expected SYSID:COMPID, e.g. 245:190") from None
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    for noisy in ("dronecan", "can_remote", "can"):  # their INFO lines say nothing actionable
        logging.getLogger(noisy).setLevel(max(logging.WARNING, logging.getLogger().level))
    try:
        overrides = {}
        for flag, key, _typ, _text in _FLAGS:
            value = getattr(args, flag.lstrip("-").replace("-", "_"))
            if value is not None:
                overrides[key] = value
        if args.allow:
            overrides["upstream.allowlist"] = _allow(args.allow)
        for item in args.set:
            k, v = parse_override(item)
            overrides[k] = v
        cfg = load_config(args.config, overrides)
        if args.print_config:
            from .config import to_toml

            print(to_toml(cfg), end="")
            return 0
        from .runtime import Bridge

        bridge = Bridge(cfg)
    except (ValueError, FileNotFoundError, OSError, ConnectionError) as exc:
        print(f"dobcbf-bridge: error: {exc}", file=sys.stderr)
        return 2

    def _stop(_sig, _frm):
        bridge.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        bridge.run(args.duration)
    except OSError as exc:
        print(f"dobcbf-bridge: error: {exc}", file=sys.stderr)
        return 2
    finally:
        summary = bridge.summary()
        logging.getLogger("dobcbf.bridge").info("exit counters %s", json.dumps(summary))
        if args.stats_file:
            with open(args.stats_file, "w") as fh:
                json.dump(summary, fh, indent=1)
        bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
