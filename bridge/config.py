"""The bridge's configuration: defaults, a TOML file, then CLI overrides; validated in one place.

Every key has a default that follows PX4's conventions on 127.0.0.1, so an empty file works.
Errors name the key and say what was expected (``upstream.address: ...``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

from dobcbf.filter import CONFIGS as FILTER_CONFIGS

from .params import DEFAULT_WRITABLE, check_writable
from .transport import parse_address, parse_bind

MODELS = ("quadrotor2d", "unicycle")
DOWNSTREAM_KINDS = ("can", "mavlink")
ENGINE_KINDS = ("core", "python", "fmu")
ENGINE_CONFIGS = ("default", *FILTER_CONFIGS)  # "default": the model's own (dobcbf.filter)


@dataclass
class BridgeSection:
    system_id: int = 1
    component_id: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    heartbeat_hz: float = 1.0
    # "vehicle": HEARTBEAT as the vehicle (MAV_TYPE of the model, armed while commanding), what
    # MAVSDK and ground stations look for; "onboard": as MAV_TYPE_ONBOARD_CONTROLLER
    heartbeat_as: str = "vehicle"
    # stop when the plant announces the end of its run (HEARTBEAT in MAV_STATE_POWEROFF)
    exit_with_plant: bool = True
    # SCHED_FIFO priority 1..99 for the bridge process (needs CAP_SYS_NICE); 0 leaves it as is
    realtime_priority: int = 0


@dataclass
class UpstreamSection:
    # PX4's onboard link: towards the offboard client (MAVSDK, MAVROS) the bridge is the vehicle,
    # it binds `bind` (14580) and sends to `address` (14540, where the client listens). The old
    # direction (the bridge listens on 14540): address = "udpin:127.0.0.1:14540", bind = "".
    address: str = "udpout:127.0.0.1:14540"
    bind: str = (
        "127.0.0.1:14580"  # local HOST:PORT of a udpout address ("": ephemeral; unused else)
    )
    allowlist: list = field(default_factory=lambda: [[245, 190]])  # MAVSDK's default ids
    # the bridge's component id on this link: towards the offboard client it is the vehicle's
    # autopilot (PX4: 1; MAVSDK targets commands at and accepts COMMAND_ACKs from component 1
    # only); the plant's state is relayed under the same ids. 0: bridge.component_id
    component_id: int = 1
    timeout: float = 0.25  # s without a valid command -> failsafe


@dataclass
class DownstreamSection:
    kind: str = "can"
    mavlink: str = "tcp:127.0.0.1:4560"  # PX4 simulator port: state (and commands in mavlink mode)
    can_interface: str = "remote"
    can_channel: str = "ws://127.0.0.1:54701/"  # python-can-remote's default port
    node_id: int = 10
    wheel_track: float = 0.3  # m, unicycle differential drive
    # quadrotor RawCommand is an ESC throttle: thrust / u_max = (1 - q) s + q s^2 with
    # s = (throttle - idle) / (1 - idle) (PX4's THR_MDL_FAC = q); zero thrust = idle throttle
    thrust_quadratic: float = 1.0
    idle_throttle: float = 0.05


@dataclass
class StateSection:
    timeout: float = 0.1  # s since the last state message -> failsafe
    home: list = field(default_factory=lambda: [47.397742, 8.545594, 488.0])


@dataclass
class TelemetrySection:
    address: str = "udpout:127.0.0.1:14550"  # ground-station port
    bind: str = ""  # local HOST:PORT of a udpout address ("": ephemeral; unused else)
    rate_hz: float = 10.0
    log_interval: float = 5.0  # s between counter lines in the log (0: only at exit)


@dataclass
class EngineSection:
    kind: str = "core"  # the compiled core (dobcbf.core); "python": the numpy reference
    fmu_path: str = ""
    # DobCbfFilter.for_model config (the FMU's "config" parameter): "default" keeps the core's
    # choice (robust for the quadrotor, paper for the unicycle), or "robust", "paper", "nominal"
    config: str = "default"
    # the latency window [latency_min, latency] (s, from a state sample's measurement to its
    # command acting) the filter certifies: "auto" = one state period, at least dt, at most
    # 2 dt, for an engine with a latency model (0 for the others, said in the start-up summary)
    latency: object = "auto"
    latency_min: float = 0.0
    # when a sample's safe command is written: "scheduled" = at the sample's read + L (L =
    # engine.latency, the state period for "auto"), never earlier, the filter certifying
    # [L - release_lead, L + release_jitter] (latency_min unused); "immediate" = as soon as it
    # is computed, certifying [latency_min, latency]. Without a latency model (or latency 0)
    # every command goes out at once
    release: str = "scheduled"
    release_jitter: object = "auto"  # s a write may come after read + L: "auto" = 0.2 L
    release_lead: object = "auto"  # s the latency may fall short of L: "auto" = 0.1 L
    # how long after a state sample the bridge waits for the policy's command before it steps
    # the filter on that sample with the policy's last command: "auto" = latency / 4 (off when
    # latency is 0: then only a command triggers a step), "off", or seconds
    command_wait: object = "auto"
    # extra DobCbfFilter.for_model keywords (python engine), e.g. {recovery = false}
    options: dict = field(default_factory=dict)


@dataclass
class FailsafeSection:
    # "default"/"hold": quadrotor holds position (PD), unicycle stops; "hover", "zero" or a list
    # of inputs: constant (see bridge/failsafe.py)
    safe_command: object = "default"
    # pass the safe command through the filter while the state is fresh
    filter_safe_command: bool = True
    period: float = 0.0  # s between failsafe commands when upstream is silent; 0: the model's dt


@dataclass
class LimitsSection:
    # frames/s per (link, sysid, compid) from sources that are neither the allowlisted policy
    # nor the plant link nor routing.trusted; excess frames are dropped before they are parsed
    unknown_rate_hz: float = 20.0
    unknown_burst: int = 40
    trusted_rate_hz: float = 0.0  # per trusted source; 0: unlimited (priority)
    max_sources: int = 256  # distinct unknown sources tracked; the rest share one bucket


@dataclass
class RoutingSection:
    # forward frames from sources that are not trusted (policy allowlist, plant link, `trusted`)
    forward_unknown: bool = False
    # extra [sysid, compid] sources whose frames are forwarded (compid 0: any component)
    trusted: list = field(default_factory=lambda: [[255, 0]])  # ground stations (MAVProxy, QGC)
    # forward the plant's HEARTBEAT to the offboard client and the GCS (off: the bridge is the
    # one vehicle they see; its HEARTBEAT carries the autopilot's role)
    forward_plant_heartbeat: bool = False


@dataclass
class ParamsSection:
    # parameters a PARAM_SET may change (bridge/params.py); all others are read-only
    writable: list = field(default_factory=lambda: list(DEFAULT_WRITABLE))


@dataclass
class SigningSection:
    key_file: str = ""  # empty: signing off


@dataclass
class BridgeConfig:
    model: str = "quadrotor2d"
    model_dt: float = 0.0  # s; 0 keeps the model's own control period
    bridge: BridgeSection = field(default_factory=BridgeSection)
    upstream: UpstreamSection = field(default_factory=UpstreamSection)
    downstream: DownstreamSection = field(default_factory=DownstreamSection)
    state: StateSection = field(default_factory=StateSection)
    telemetry: TelemetrySection = field(default_factory=TelemetrySection)
    engine: EngineSection = field(default_factory=EngineSection)
    failsafe: FailsafeSection = field(default_factory=FailsafeSection)
    limits: LimitsSection = field(default_factory=LimitsSection)
    routing: RoutingSection = field(default_factory=RoutingSection)
    params: ParamsSection = field(default_factory=ParamsSection)
    signing: SigningSection = field(default_factory=SigningSection)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ----------------------------------------------------------------------------- loading
def _coerce(key: str, value, default):
    """Convert ``value`` to the type of ``default``; ValueError naming ``key`` otherwise."""
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        raise ValueError(f"{key}: expected true or false, got {value!r}")
    if isinstance(default, int):
        if isinstance(value, bool):
            raise ValueError(f"{key}: expected an integer, got {value!r}")
        try:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(value)
        except (TypeError, ValueError):
            raise ValueError(f"{key}: expected an integer, got {value!r}") from None
    if isinstance(default, float):
        if isinstance(value, bool):
            raise ValueError(f"{key}: expected a number, got {value!r}")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{key}: expected a number, got {value!r}") from None
    if isinstance(default, str) and not isinstance(default, bool):
        if not isinstance(value, str):
            raise ValueError(f"{key}: expected a string, got {value!r}")
        return value
    return value  # lists / free-form values are checked by validate()


def _apply(cfg: BridgeConfig, data: dict, origin: str) -> None:
    for top, value in data.items():
        if top in ("model", "model_dt"):
            setattr(cfg, top, _coerce(top, value, getattr(cfg, top)))
            continue
        section = getattr(cfg, top, None)
        if section is None or not dataclasses.is_dataclass(section):
            names = [f.name for f in dataclasses.fields(cfg)]
            raise ValueError(f"{origin}: unknown section [{top}]; known: {', '.join(names)}")
        if not isinstance(value, dict):
            raise ValueError(f"{origin}: [{top}] must be a table of keys")
        types = {f.name: f.type for f in dataclasses.fields(section)}
        for key, v in value.items():
            if key not in types:
                raise ValueError(
                    f"{origin}: unknown key {top}.{key}; known: {', '.join(sorted(types))}"
                )
            if types[key] in ("object", "list", "dict"):  # free-form: checked by validate()
                setattr(section, key, v)
            else:
                setattr(section, key, _coerce(f"{top}.{key}", v, getattr(section, key)))


def load_config(path: str | None = None, overrides: dict | None = None) -> BridgeConfig:
    """Defaults, then the TOML file at ``path``, then ``overrides`` ({"section.key": value})."""
    cfg = BridgeConfig()
    if path:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"config file {str(p)!r} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"config file {str(p)!r} is not valid TOML: {exc}") from None
        _apply(cfg, data, str(p))
    for dotted, value in (overrides or {}).items():
        if dotted in ("model", "model_dt"):
            _apply(cfg, {dotted: value}, "command line")
            continue
        top, _, key = dotted.partition(".")
        _apply(cfg, {top: {key: value}}, "command line")
    validate(cfg)
    return cfg


def parse_override(text: str) -> tuple[str, object]:
    """``section.key=value`` with ``value`` parsed as a TOML value when it is one."""
    if "=" not in text:
        raise ValueError(f"--set {text!r}: expected SECTION.KEY=VALUE")
    key, _, raw = text.partition("=")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip(), value


def _positive(key: str, v: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ValueError(
            f"{key}: expected a {'non-negative' if allow_zero else 'positive'} number, got {v}"
        )


def _id_pair(key: str, pair) -> tuple[int, int]:
    if (
        not isinstance(pair, (list, tuple))
        or len(pair) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in pair)
    ):
        raise ValueError(f"{key}: each entry must be [system_id, component_id], got {pair!r}")
    s, c = pair
    if not (1 <= s <= 255 and 0 <= c <= 255):
        raise ValueError(f"{key}: ids {pair!r} outside system 1..255, component 0..255")
    return s, c


def _auto_or_seconds(key: str, v, words: tuple[str, ...]):
    """One of ``words`` or a non-negative number of seconds (returned as float)."""
    if isinstance(v, str) and v in words:
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0:
        return float(v)
    raise ValueError(f"{key}: expected {' or '.join(map(repr, words))} or seconds >= 0, got {v!r}")


RELEASES = ("scheduled", "immediate")
RELEASE_JITTER = 0.2  # engine.release_jitter = "auto": this share of L
RELEASE_LEAD = 0.1  # engine.release_lead = "auto": this share of L


def release_window(e: EngineSection, latency: float, dt: float, derived: bool) -> tuple:
    """The latency window ``(lo, hi)`` (s) a scheduled release at ``latency`` (L) certifies:
    ``[L - release_lead, L + release_jitter]``. It must lie within ``[0, 2 dt]``: a bad value is
    an error naming its key, except for a ``derived`` L (``engine.latency = "auto"``, which
    follows the measured state rate), whose window is clipped to it."""
    jitter = RELEASE_JITTER * latency if e.release_jitter == "auto" else float(e.release_jitter)
    lead = RELEASE_LEAD * latency if e.release_lead == "auto" else float(e.release_lead)
    lo, hi = latency - lead, latency + jitter
    if derived:
        return round(max(0.0, lo), 9), round(min(2.0 * dt, hi), 9)
    if lo < 0.0:
        raise ValueError(
            f"engine.release_lead: {lead:g} s exceeds engine.latency = {latency:g} s "
            f"(the window's bottom {lo:g} s is below 0)"
        )
    if hi > 2.0 * dt + 1e-12:
        key = "engine.latency" if latency > 2.0 * dt else "engine.release_jitter"
        raise ValueError(
            f"{key}: the certified window's top, latency {latency:g} s + release_jitter "
            f"{jitter:g} s = {hi:g} s, exceeds 2 dt = {2.0 * dt:g} s"
        )
    return round(lo, 9), round(hi, 9)


def validate(cfg: BridgeConfig) -> None:
    if cfg.model not in MODELS:
        raise ValueError(f"model: {cfg.model!r} is not one of {', '.join(MODELS)}")
    _positive("model_dt", cfg.model_dt, allow_zero=True)
    b = cfg.bridge
    if not 1 <= b.system_id <= 255:
        raise ValueError(f"bridge.system_id: {b.system_id} outside 1..255")
    if not 1 <= b.component_id <= 255:
        raise ValueError(f"bridge.component_id: {b.component_id} outside 1..255")
    _positive("bridge.heartbeat_hz", b.heartbeat_hz)
    if b.heartbeat_as not in ("vehicle", "onboard"):
        raise ValueError(f"bridge.heartbeat_as: {b.heartbeat_as!r} is not vehicle or onboard")
    if not 0 <= b.realtime_priority <= 99:
        raise ValueError(f"bridge.realtime_priority: {b.realtime_priority} outside 0..99")
    for key, addr in (
        ("upstream.address", cfg.upstream.address),
        ("downstream.mavlink", cfg.downstream.mavlink),
        ("telemetry.address", cfg.telemetry.address),
    ):
        try:
            parse_address(addr)
        except ValueError as exc:
            raise ValueError(f"{key}: {exc}") from None
    for key, bind in (("upstream.bind", cfg.upstream.bind), ("telemetry.bind", cfg.telemetry.bind)):
        try:
            parse_bind(bind)  # used by udpout addresses only; the other schemes bind their own
        except ValueError as exc:
            raise ValueError(f"{key}: {exc}") from None
    if not isinstance(cfg.upstream.allowlist, list) or not cfg.upstream.allowlist:
        raise ValueError(
            "upstream.allowlist: expected a non-empty list of [system_id, component_id]"
        )
    cfg.upstream.allowlist = [
        list(_id_pair("upstream.allowlist", p)) for p in cfg.upstream.allowlist
    ]
    _positive("upstream.timeout", cfg.upstream.timeout)
    if not 0 <= cfg.upstream.component_id <= 255:
        raise ValueError(f"upstream.component_id: {cfg.upstream.component_id} outside 0..255")
    d = cfg.downstream
    if d.kind not in DOWNSTREAM_KINDS:
        raise ValueError(f"downstream.kind: {d.kind!r} is not one of {', '.join(DOWNSTREAM_KINDS)}")
    if not 1 <= d.node_id <= 127:
        raise ValueError(f"downstream.node_id: {d.node_id} outside the DroneCAN range 1..127")
    _positive("downstream.wheel_track", d.wheel_track)
    if not (math.isfinite(d.thrust_quadratic) and 0.0 <= d.thrust_quadratic <= 1.0):
        raise ValueError(f"downstream.thrust_quadratic: expected 0..1, got {d.thrust_quadratic}")
    if not (math.isfinite(d.idle_throttle) and 0.0 <= d.idle_throttle < 0.5):
        raise ValueError(f"downstream.idle_throttle: expected 0 <= v < 0.5, got {d.idle_throttle}")
    _positive("state.timeout", cfg.state.timeout)
    home = cfg.state.home
    if (
        not isinstance(home, list)
        or len(home) != 3
        or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in home)
        or not -90 <= home[0] <= 90
        or not -180 <= home[1] <= 180
    ):
        raise ValueError(f"state.home: expected [lat_deg, lon_deg, alt_m], got {home!r}")
    _positive("telemetry.rate_hz", cfg.telemetry.rate_hz)
    _positive("telemetry.log_interval", cfg.telemetry.log_interval, allow_zero=True)
    e = cfg.engine
    if e.kind not in ENGINE_KINDS:
        raise ValueError(f"engine.kind: {e.kind!r} is not one of {', '.join(ENGINE_KINDS)}")
    if e.kind == "fmu" and not e.fmu_path:
        raise ValueError("engine.fmu_path: required when engine.kind = 'fmu'")
    if e.config not in ENGINE_CONFIGS:
        raise ValueError(f"engine.config: {e.config!r} is not one of {', '.join(ENGINE_CONFIGS)}")
    f = cfg.failsafe
    sc = f.safe_command
    if not (sc in ("default", "hold", "hover", "zero") or isinstance(sc, list)):
        raise ValueError(
            "failsafe.safe_command: expected default, hold, hover, zero or a list of inputs, "
            f"got {sc!r}"
        )
    if isinstance(sc, list) and not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in sc
    ):
        raise ValueError(f"failsafe.safe_command: entries must be finite numbers, got {sc!r}")
    _positive("failsafe.period", f.period, allow_zero=True)
    e.latency = _auto_or_seconds("engine.latency", e.latency, ("auto",))
    _positive("engine.latency_min", e.latency_min, allow_zero=True)
    if not isinstance(e.latency, str) and e.latency_min > e.latency:
        raise ValueError(
            f"engine.latency_min: {e.latency_min:g} s exceeds engine.latency = {e.latency:g} s"
        )
    e.command_wait = _auto_or_seconds("engine.command_wait", e.command_wait, ("auto", "off"))
    if e.release not in RELEASES:
        raise ValueError(f"engine.release: {e.release!r} is not one of {', '.join(RELEASES)}")
    e.release_jitter = _auto_or_seconds("engine.release_jitter", e.release_jitter, ("auto",))
    e.release_lead = _auto_or_seconds("engine.release_lead", e.release_lead, ("auto",))
    if e.release == "scheduled" and e.latency_min:
        raise ValueError(
            f"engine.latency_min = {e.latency_min:g} s applies to engine.release = 'immediate'; "
            "a scheduled release certifies [latency - release_lead, latency + release_jitter]"
        )
    if not isinstance(e.options, dict) or not all(isinstance(k, str) for k in e.options):
        raise ValueError(f"engine.options: expected a table of filter keywords, got {e.options!r}")
    lim = cfg.limits
    _positive("limits.unknown_rate_hz", lim.unknown_rate_hz, allow_zero=True)
    _positive("limits.trusted_rate_hz", lim.trusted_rate_hz, allow_zero=True)
    if lim.unknown_burst < 1:
        raise ValueError(f"limits.unknown_burst: expected at least 1, got {lim.unknown_burst}")
    if lim.max_sources < 1:
        raise ValueError(f"limits.max_sources: expected at least 1, got {lim.max_sources}")
    if not isinstance(cfg.routing.trusted, list):
        raise ValueError("routing.trusted: expected a list of [system_id, component_id]")
    cfg.routing.trusted = [list(_id_pair("routing.trusted", p)) for p in cfg.routing.trusted]
    cfg.params.writable = check_writable(cfg.params.writable)
    if cfg.signing.key_file and not Path(cfg.signing.key_file).is_file():
        raise ValueError(f"signing.key_file: {cfg.signing.key_file!r} is not a file")


def to_toml(cfg: BridgeConfig) -> str:
    """The effective configuration as TOML text (logged at start, and a template for users)."""

    def fmt(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {fmt(x)}" for k, x in v.items()) + "}"
        return repr(v)

    lines = [f"model = {fmt(cfg.model)}", f"model_dt = {fmt(cfg.model_dt)}"]
    for f in dataclasses.fields(cfg):
        section = getattr(cfg, f.name)
        if not dataclasses.is_dataclass(section):
            continue
        lines.append(f"\n[{f.name}]")
        for sf in dataclasses.fields(section):
            lines.append(f"{sf.name} = {fmt(getattr(section, sf.name))}")
    return "\n".join(lines) + "\n"
