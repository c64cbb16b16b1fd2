"""The bridge process: one single-threaded loop between policy, filter engine and actuators.

Per policy command (``HIL_ACTUATOR_CONTROLS`` from the upstream link, from an allowlisted id):
decode -> engine.step(latest state, u_rl) -> write u_safe downstream (DroneCAN RawCommand or
MAVLink HIL_ACTUATOR_CONTROLS). Everything it does not filter it forwards unchanged by the
MAVLink routing rules. Failsafes replace the command when the state is stale, the policy silent
or the command invalid; the engine only ever sees commands that were really sent. Which of them
acts, and when, is the supervisor's decision (:mod:`.supervisor`): this module does the I/O.
"""

from __future__ import annotations

import collections
import functools
import gc
import json
import logging
import math
import os
import select
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from . import wire
from .admission import Admission
from .config import BridgeConfig, release_window, to_toml
from .dronecan_link import (
    ARMING_STATUS_PERIOD,
    HEALTH_OK,
    HEALTH_WARNING,
    MODE_OPERATIONAL,
    NODE_STATUS_PERIOD,
    DroneCanLink,
    open_bus,
    type_name,
)
from .dronecan_node import NodeParam, NodeServices
from .engine import LatencyUnsupported, make_engine
from .failsafe import SafeCommand
from .mavlink_link import MavlinkLink, load_signing_key, mavlink2
from .routing import Router
from .services import Services
from .supervisor import (
    ACTIVE,
    FILTER,
    HOLD,
    MODES,
    SAFE,
    SAFE_FILTERED,
    STALE_STATE,
    UPSTREAM_SILENT,
    WAITING,
    Supervisor,
)
from .transport import open_transport

log = logging.getLogger("dobcbf.bridge")

MSG_HIL_ACTUATOR_CONTROLS = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
# actuator commands that must never reach the vehicle without passing the filter
COMMAND_IDS = {
    MSG_HIL_ACTUATOR_CONTROLS,
    mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
}
STATE_IDS = {mavlink2.MAVLINK_MSG_ID_ODOMETRY, mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION}


# the STATUSTEXT when an engine flag turns on, and off
FLAG_TEXTS = {
    "infeasible": ("QP infeasible: best-effort input", "QP feasible again"),
    "out_of_class": ("disturbance out of class: recovery", "disturbance back in class"),
}

_LATENCY_CAP = 1 << 21  # samples kept for percentiles (over 80 min at 400 Hz)


@dataclass
class Counters:
    commands_rx: int = 0
    commands_filtered: int = 0
    commands_held: int = 0  # commands before a new state sample: not written (one per sample)
    commands_reused: int = 0  # samples stepped with the policy's last command (command_wait)
    latency_overruns: int = 0  # sample -> command written took longer than the window's top
    releases_dropped: int = 0  # scheduled commands overtaken by a raw one or an engine restart
    failsafe_uncertified: int = 0  # safe commands written without the engine (no fresh state)
    interventions: int = 0
    infeasible: int = 0
    out_of_class: int = 0  # steps the engine ran in its out-of-class recovery mode
    rejected_not_allowlisted: int = 0
    rejected_invalid: int = 0
    blocked_bypass: int = 0  # actuator commands arriving on other links
    setup_signing_dropped: int = 0
    failsafe_stale_state: int = 0  # entries into the failsafe
    failsafe_upstream_silent: int = 0
    failsafe_commands: int = 0  # safe commands written
    commands_written: int = 0
    late_commands: int = 0  # written more than one control period after they arrived
    write_failures: int = 0
    state_rx: int = 0
    state_rejected: int = 0
    state_time_resets: int = 0
    forwarded: int = 0
    not_routed: int = 0
    engine_errors: int = 0
    engine_resets: int = 0
    esc_status_rx: int = 0
    dropped_untrusted: int = 0  # frames from untrusted sources not forwarded (routing policy)
    rate_limited: int = 0  # datagrams over their source's rate, dropped unparsed
    services_rx: int = 0  # commands / parameter requests served by the bridge itself
    plant_heartbeats: int = 0  # the plant's HEARTBEATs, kept off the client and GCS links
    mode_changes: int = 0
    internal_errors: int = 0
    esc_last: dict = field(default_factory=dict)


class Bridge:
    """The I/O loop: wiring, the select loop, routing, accounting, latency and telemetry. Its
    mode machine (failsafes, engine readiness, which command source acts) is
    :class:`~dobcbf.bridge.supervisor.Supervisor`: the loop feeds it events and asks it what to
    do. ``clock``: monotonic seconds, shared with the supervisor."""

    def __init__(self, cfg: BridgeConfig, clock=time.monotonic):
        self.cfg = cfg
        self.clock = clock
        self.model = wire.build_model(cfg.model, cfg.model_dt)
        self.kind = wire.model_kind(self.model)
        self.dt = float(self.model.dt)
        self.supervisor = Supervisor(
            self.dt,
            state_timeout=cfg.state.timeout,
            upstream_timeout=cfg.upstream.timeout,
            failsafe_period=cfg.failsafe.period or self.dt,
            filter_safe_command=cfg.failsafe.filter_safe_command,
            clock=clock,
            on_mode=self._mode_changed,
        )
        self.actuators = self._actuator_map()
        self._state_dts: collections.deque = collections.deque(maxlen=32)  # plant-time, s
        self._wall_dts: collections.deque = collections.deque(maxlen=32)  # read-time, s
        self._last_sample_wall = math.nan
        # read intervals of a stream whose clock has not moved yet (a plant that starts with the
        # first command repeats its first sample): the time scale until the plant's clock moves
        self._idle_wall_dts: collections.deque = collections.deque(maxlen=32)
        self._last_read = math.nan
        self._scale = 1.0  # time_scale() at the latest sample
        self.latency_note = ""
        self.engine = self._build_engine()
        self.decoder = wire.StateDecoder(self.kind, tuple(cfg.state.home))
        self.safe_command = SafeCommand(self.model, cfg.failsafe.safe_command)
        self.allowlist = {tuple(p) for p in cfg.upstream.allowlist}
        self.sysid, self.compid = cfg.bridge.system_id, cfg.bridge.component_id
        key = load_signing_key(cfg.signing.key_file) if cfg.signing.key_file else None

        # towards the offboard client the bridge speaks as the vehicle's autopilot component
        self.up_compid = cfg.upstream.component_id or self.compid

        def link(name, address, link_id, bind="", compid=self.compid):
            tr = open_transport(address, bind)
            return MavlinkLink(name, tr, self.sysid, compid, key, link_id=link_id)

        self.links = {
            "upstream": link(
                "upstream", cfg.upstream.address, 1, cfg.upstream.bind, self.up_compid
            ),
            "plant": link("plant", cfg.downstream.mavlink, 2),
            "gcs": link("gcs", cfg.telemetry.address, 3, cfg.telemetry.bind),
        }
        self.router = Router(self.sysid, self.compid, list(self.links))
        self.admission = Admission(cfg)
        for name in ("upstream", "gcs"):
            self.links[name].gate = self.admission.admit
        self.services = Services(self)
        self.last_write_ok = True
        self.can: DroneCanLink | None = None
        if cfg.downstream.kind == "can":
            d = cfg.downstream
            # opened beside the loop: a server that never answers must not hold the loop (its
            # failsafes, the MAVLink side) or the exit on a signal; 2 s for the first open
            self.can = DroneCanLink(
                lambda: open_bus(d.can_interface, d.can_channel), node_id=d.node_id, open_wait=2.0
            )
            self.can.services = self._can_services()
        self._armed_sent: bool | None = None  # the ArmingStatus last broadcast
        self.counters = Counters()
        # per written command: arrival -> written, the engine step, the bus write (seconds)
        self.latencies = np.empty(_LATENCY_CAP)
        self.sample_latencies = np.empty(_LATENCY_CAP)  # state sample read -> command written
        self.n_sample_latency = 0
        self.engine_times = np.empty(_LATENCY_CAP)
        self.write_times = np.empty(_LATENCY_CAP)
        self.n_latency = 0
        self._engine_time = math.nan
        # state
        self.x: np.ndarray | None = None
        self.state_src = (1, 1)
        self.last_u_safe: np.ndarray | None = None
        self.last_u_written = np.zeros(self.model.m)  # motors off until the first command
        self.u_rl_last: np.ndarray | None = None  # the policy's latest valid command
        self._sample_rx = math.nan  # perf_counter when the latest new sample was read
        now = clock()
        # DroneCAN NodeStatus and ArmingStatus on their own timers: NodeStatus must never be
        # more than 1 s apart, whatever the heartbeat rate
        self._next_node_status = now
        self._next_arming = now
        self._next_heartbeat = now
        self._next_telemetry = now
        self._next_log = (
            now + cfg.telemetry.log_interval if cfg.telemetry.log_interval else math.inf
        )
        self._tele = {
            "h_min": math.nan,
            "slack": 0.0,
            "solve_us": 0.0,
            "interv": 0.0,
            "lat_us": 0.0,
        }
        self._d_hat = np.zeros(self.model.n)
        self._start = now
        self._stop = False

    # ------------------------------------------------------------------ setup helpers
    def state_period(self) -> float:
        """The plant's sampling period from the samples' own timestamps (median of the last
        32 intervals; dt until 4 are known)."""
        if len(self._state_dts) < 4:
            return self.dt
        return statistics.median(self._state_dts)

    def time_scale(self) -> float:
        """Wall-clock seconds per vehicle second, measured (a plant run with ``--time-scale``):
        the median read interval over the median sampling interval, at least 1 (1 before the
        second sample: from the second on, a scheduled release counts on it)."""
        if not self._state_dts or not self._wall_dts:
            if len(self._idle_wall_dts) < 2:
                return 1.0
            # before the plant's clock moves: its samples' read interval over dt
            return min(100.0, max(1.0, statistics.median(self._idle_wall_dts) / self.dt))
        # statistics.median: 32 floats, once per sample; np.median costs 20x more on a deque
        plant = statistics.median(self._state_dts)
        return min(100.0, max(1.0, statistics.median(self._wall_dts) / plant)) if plant else 1.0

    def auto_latency(self) -> float:
        """``engine.latency = "auto"``: one state period, at least dt, at most 2 dt."""
        return round(min(2.0 * self.dt, max(self.state_period(), self.dt)), 6)

    def _build_engine(self):
        """The engine for the configured latency. ``engine.release = "scheduled"`` (the default)
        with a latency L > 0 and an engine with a latency model: each command is written at its
        sample's read + L and the filter certifies ``[L - release_lead, L + release_jitter]``;
        else commands go out at once and it certifies ``[latency_min, latency]``."""
        e, sup = self.cfg.engine, self.supervisor
        derived = e.latency == "auto"
        delay = self.auto_latency() if derived else float(e.latency)
        scheduled = e.release == "scheduled" and delay > 0.0
        if scheduled:
            lo, hi = release_window(e, delay, self.dt, derived)
        else:
            lo, hi = min(e.latency_min, delay), delay
        try:
            engine = make_engine(self.model, self.cfg, hi, lo)
            self.latency_note = (
                f"auto: one state period of {self.state_period():g} s" if derived else "set"
            )
        except LatencyUnsupported:
            if not derived:
                raise
            engine = make_engine(self.model, self.cfg)
            self.latency_note = "auto: this engine has no latency model (ideal loop)"
        self.latency = tuple(getattr(engine, "latency", (0.0, 0.0)))
        scheduled = scheduled and self.latency[1] > 0.0
        self.release_delay = delay if scheduled else 0.0
        sup.drop_releases()  # a new certificate: the old engine's commands are not its own
        sup.release_delay = delay if scheduled else None
        sup.release_late = self.latency[1] if scheduled else math.inf
        w = e.command_wait
        if w == "off" or (w == "auto" and self.latency[1] == 0.0):
            sup.command_wait = None  # only a policy command triggers a step
        else:
            sup.command_wait = 0.25 * (self.release_delay or self.latency[1]) if w == "auto" else w
        if scheduled and sup.command_wait is not None and sup.command_wait >= delay:
            raise ValueError(
                f"engine.command_wait: {sup.command_wait:g} s is not below the release delay "
                f"{delay:g} s (engine.latency): a sample without its command would miss its "
                "scheduled write"
            )
        return engine

    @property
    def latency_setting(self) -> float:
        """engine.latency as it runs: the release delay L (scheduled), else the window's top."""
        return self.release_delay or self.latency[1]

    @property
    def command_wait(self) -> float | None:
        """s after a state sample before it is stepped with the policy's last command."""
        return self.supervisor.command_wait

    @property
    def mode(self) -> str:
        return self.supervisor.mode

    @property
    def x_time_usec(self) -> int:
        """The latest state sample's timestamp (the plant's clock; -1 before the first)."""
        return self.supervisor.x_time_usec

    def state_fresh(self, now: float | None = None) -> bool:
        return self.supervisor.state_fresh(now)

    def _actuator_map(self) -> wire.ActuatorMap:
        d = self.cfg.downstream
        curve = wire.ThrustCurve(d.thrust_quadratic, d.idle_throttle)
        return wire.ActuatorMap(self.model, d.wheel_track, curve)

    def _can_services(self) -> NodeServices:
        """GetNodeInfo and param.GetSet for the bridge's node: the MAVLink parameters, with the
        same read-only policy (``params.writable``)."""
        table = self.services.params
        params = []
        for p in table.params:

            def setter(v, name=p.name):
                refused = table.set(name, v)
                if refused is None:
                    self.params_changed(name)
                return refused

            getter = functools.partial(table.get, p.name)
            writable = setter if p.name in table.writable else None
            default = table.get(p.name)
            params.append(NodeParam(p.name, getter, p.lo, p.hi, default, p.integer, writable))
        return NodeServices("org.dobcbf.bridge", params, self._node_health)

    def _node_health(self) -> tuple[int, int]:
        health = HEALTH_WARNING if self.supervisor.failsafe else HEALTH_OK
        return health, MODE_OPERATIONAL

    def _maybe_rebuild_engine(self) -> None:
        """At an engine restart: follow a measured state rate that changes the auto latency."""
        if self.cfg.engine.latency != "auto" or not self.latency[1]:
            return
        if abs(self.auto_latency() - self.latency[1]) > 1e-6:
            old = self.latency[1]
            self.engine = self._build_engine()
            log.info("engine latency %g s -> %g s (%s)", old, self.latency[1], self.latency_note)

    def describe(self) -> str:
        return to_toml(self.cfg)

    def startup_summary(self) -> str:
        """A few lines on what runs where (``--print-config`` gives the full configuration)."""
        c = self.cfg
        up = c.upstream.address
        if up.startswith("udpout:") and c.upstream.bind:
            up = f"{c.upstream.bind} -> {up.split(':', 1)[1]} (vehicle side)"
        down = c.downstream.can_channel if c.downstream.kind == "can" else c.downstream.mavlink
        sign = "signed" if c.signing.key_file else "unsigned"
        return (
            f"dobcbf-bridge: ready: {c.model} (dt {self.dt:g} s), {self.engine_name()} engine\n"
            f"  offboard link {up}, {sign}, allowlist {c.upstream.allowlist}\n"
            f"  plant {c.downstream.mavlink}, actuators {c.downstream.kind} {down}\n"
            f"  ground station {c.telemetry.address}; failsafe {c.failsafe.safe_command}, "
            f"timeouts state {c.state.timeout:g} s, upstream {c.upstream.timeout:g} s\n"
            f"  latency window [{self.latency[0]:g}, {self.latency[1]:g}] s "
            f"({self.latency_note}), release "
            + (f"at read + {self.release_delay:g} s" if self.release_delay else "immediate")
            + ", command wait "
            + ("off" if self.command_wait is None else f"{self.command_wait:g} s")
        )

    def engine_name(self) -> str:
        e = self.cfg.engine
        return f"{e.kind}/{e.config}"

    # ------------------------------------------------------------------------ main loop
    def stop(self) -> None:
        self._stop = True

    def set_realtime_priority(self) -> None:
        """SCHED_FIFO at ``bridge.realtime_priority``: the loop is then not preempted by ordinary
        processes (it sleeps in select between messages, so it cannot starve them)."""
        prio = self.cfg.bridge.realtime_priority
        if prio == 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        except (OSError, AttributeError) as exc:
            raise OSError(
                f"bridge.realtime_priority = {prio}: cannot switch to SCHED_FIFO ({exc}); "
                "run with CAP_SYS_NICE or set it to 0"
            ) from None

    def run(self, duration: float | None = None) -> None:
        self.set_realtime_priority()
        log.info("effective configuration:\n%s", self.describe())
        self.statustext("bridge started", mavlink2.MAV_SEVERITY_INFO)
        print(self.startup_summary(), file=sys.stderr, flush=True)
        end = math.inf if duration is None else self.clock() + duration
        gc.freeze()  # everything built so far lives for the whole run: keep it out of GC scans
        while not self._stop and self.clock() < end:
            self.spin_once(timeout=0.005)

    def spin_once(self, timeout: float = 0.005) -> None:
        for ln in self.links.values():
            ln.poll()
        fds = {}
        for name, ln in self.links.items():
            fd = ln.transport.fileno()
            if fd >= 0:
                fds[fd] = name
        can_fd = self.can.fileno() if self.can is not None else -1
        if can_fd >= 0:
            fds[can_fd] = "can"
        now = self.clock()
        wait = max(0.0, min(timeout, self._next_deadline(now) - now))
        try:
            ready, _, _ = select.select(list(fds), [], [], wait)
        except (OSError, ValueError):  # a descriptor closed under us: next pass re-reads them
            ready = []
        self._release(self.clock())  # a write due during the wait goes out before any frame
        for fd in ready:
            name = fds[fd]
            if name == "can":
                continue
            for frame in self.links[name].read():
                try:
                    self.handle_frame(frame)
                except Exception:  # a bug must not take the vehicle's actuators down with it
                    self.counters.internal_errors += 1
                    log.exception("internal error on a %s frame from %s", frame.msgid, name)
        if self.can is not None and (can_fd < 0 or can_fd in ready):
            self._poll_can()  # buses without a descriptor (virtual) are polled every pass
        self._timers(self.clock())

    def _next_deadline(self, now: float) -> float:
        t = min(
            self._next_heartbeat,
            self._next_node_status if self.can is not None else math.inf,
            self._next_arming if self.can is not None else math.inf,
            self._next_telemetry,
            self._next_log,
            self.services.next_deadline(),
            self.supervisor.next_deadline(now),
        )
        return t

    # --------------------------------------------------------------------- frame intake
    def handle_frame(self, frame) -> None:
        if frame.msg is None:
            return  # rejected by the link (bad CRC, signature, garbage): counted there
        self.router.learn(frame)
        mid = frame.msgid
        if mid == mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING:
            self.counters.setup_signing_dropped += 1  # keys never travel through the bridge
            return
        if mid in COMMAND_IDS:
            src = (frame.src_system, frame.src_component)
            if frame.link == "upstream" and (
                mid == MSG_HIL_ACTUATOR_CONTROLS or src in self.allowlist
            ):
                self.handle_command(frame)
            else:
                self.counters.blocked_bypass += 1
            return
        if mid in STATE_IDS and frame.link == "plant":
            self.handle_state(frame)
            return
        if (
            frame.link == "plant"
            and mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT
            and frame.msg.system_status == mavlink2.MAV_STATE_POWEROFF
            and self.cfg.bridge.exit_with_plant
        ):
            log.info("the plant finished its run: stopping")
            self.forward(frame)  # the policy ends with it too
            self.stop()
            return
        if (
            frame.link == "plant"
            and mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT
            and not self.cfg.routing.forward_plant_heartbeat
        ):
            # towards the client and the GCS the bridge is the vehicle: one autopilot HEARTBEAT
            # per system (PX4 SITL never shows its simulator's). Else MAVProxy or MAVSDK may
            # take the plant (1, 1) for the vehicle, target their commands at it and hide the
            # bridge's STATUSTEXTs (failsafes) as another component's
            self.counters.plant_heartbeats += 1
            return
        if self.services.handle(frame):
            self.counters.services_rx += 1
            return  # addressed to the bridge alone
        if not (
            self.cfg.routing.forward_unknown
            or self.admission.trusted(frame.link, (frame.src_system, frame.src_component))
        ):
            self.counters.dropped_untrusted += 1  # default routing: nothing from unknown sources
            return
        self.forward(frame)

    def forward(self, frame) -> None:
        dests = self.router.destinations(frame)
        if not dests:
            self.counters.not_routed += 1
        for name in dests:
            if self.links[name].send_raw(frame.raw):
                self.counters.forwarded += 1

    def handle_state(self, frame) -> None:
        sup = self.supervisor
        prev = sup.x_time_usec
        try:
            if int(frame.msg.time_usec) < prev:
                # the plant restarted: start the filter and the angle unwrapping afresh
                self.decoder.reset()
            x, t_usec = self.decoder.decode(frame.msg)
        except ValueError as exc:
            self.counters.state_rejected += 1
            log.debug("state rejected: %s", exc)
            return
        if t_usec < prev:
            self.counters.state_time_resets += 1
            self._state_dts.clear()
            self._idle_wall_dts.clear()
        elif t_usec > prev >= 0:
            if self._state_dts:  # (the first interval's read time is not the plant's step)
                self._wall_dts.append(frame.rx_time - self._last_sample_wall)
            self._state_dts.append((t_usec - prev) * 1e-6)
        elif t_usec == prev and not self._state_dts:
            self._idle_wall_dts.append(frame.rx_time - self._last_read)
            self._scale = self.time_scale()
        self._last_read = frame.rx_time
        if t_usec != prev:  # a new sample: its latency is counted from here
            self._sample_rx = self._last_sample_wall = frame.rx_time
            self._scale = self.time_scale()  # once per sample, not per write
        now = self.clock()
        read = now - (time.perf_counter() - frame.rx_time)  # the read, on the loop's clock
        sup.on_state(t_usec, now, self._scale, read)  # the plant restarted: so does the engine
        self.counters.state_rx += 1
        self.x = x
        self.state_src = (frame.src_system, frame.src_component)
        # the ground station sees the vehicle's whole stream (no sequence gaps = no false
        # "packet loss"); the policy gets ODOMETRY
        self.links["gcs"].send_raw(frame.raw)
        # the policy gets ODOMETRY from the vehicle as the offboard link knows it (the bridge's
        # ids there, with that link's own sequence numbers: one stream per component)
        if frame.msgid == mavlink2.MAVLINK_MSG_ID_ODOMETRY:
            self.links["upstream"].send(frame.msg)
        else:
            self.links["upstream"].send(wire.encode_odometry(self.kind, x, t_usec))
        if sup.mode == UPSTREAM_SILENT:
            self._silent_failsafe(now)  # the sample's safe command now, not at a timer

    def handle_command(self, frame) -> None:
        rx = frame.rx_time
        if (frame.src_system, frame.src_component) not in self.allowlist:
            self.counters.rejected_not_allowlisted += 1
            return
        self.counters.commands_rx += 1
        now = self.clock()
        try:
            if frame.msgid == MSG_HIL_ACTUATOR_CONTROLS:
                u_rl = self.actuators.controls_to_input(frame.msg.controls)
            else:  # SET_ACTUATOR_CONTROL_TARGET (MAVSDK's offboard.set_actuator_control)
                u_rl = self.actuators.target_controls_to_input(
                    frame.msg.group_mlx, frame.msg.controls
                )
            self.u_rl_last = u_rl
            if frame.msgid != MSG_HIL_ACTUATOR_CONTROLS:
                self.services.setpoint(now)  # an offboard setpoint: PX4's proof of life
        except ValueError as exc:
            self.u_rl_last = None  # the samples after it get the safe command, not an old one
            self.supervisor.on_command(False, now)
            self.counters.rejected_invalid += 1
            if self.counters.rejected_invalid == 1 or self.counters.rejected_invalid % 100 == 0:
                self.statustext(f"command rejected: {exc}"[:50], mavlink2.MAV_SEVERITY_WARNING)
            self._send_safe(now, src=None, rx=rx)
            return
        act = self.supervisor.on_command(True, now)
        if act == SAFE:  # the state is stale
            self._send_safe(now, src=None, rx=rx)
            return
        if act == HOLD:
            # one command per state sample: the observer must not step twice on one measurement,
            # and the actuators already hold the command written for this sample
            self.counters.commands_held += 1
            return
        u = self._filter(u_rl)
        if u is None:
            self._send_safe(now, src=None, rx=rx)
            return
        self.counters.commands_filtered += 1
        self._emit(u, (frame.src_system, frame.src_component), frame.msg.time_usec, rx)

    def send_vehicle(self, msg) -> None:
        """Vehicle telemetry (ATTITUDE, ...) to the offboard client and the ground station."""
        for name in ("upstream", "gcs"):
            self.links[name].send(msg)

    def params_changed(self, name: str) -> None:
        """A PARAM_SET was applied to the live config: refresh what is derived from it."""
        sup, cfg = self.supervisor, self.cfg
        sup.state_timeout = cfg.state.timeout
        sup.upstream_timeout = cfg.upstream.timeout
        sup.failsafe_period = cfg.failsafe.period or self.dt
        sup.filter_safe_command = cfg.failsafe.filter_safe_command
        if name == "ENG_LATENCY":  # a new certificate: the engine restarts on the next sample
            self.engine = self._build_engine()
            sup.on_new_certificate()
        if name.startswith("THR_"):  # the ESCs' thrust curve
            self.actuators = self._actuator_map()
        log.info("parameter %s set to %s", name, self.services.params.get(name))

    # -------------------------------------------------------------------- filter + write
    def _held_step(self, now: float) -> None:
        """``engine.command_wait`` after a sample without a policy command for it: step the
        filter on the sample with the policy's last command, so every sample is stepped within
        the latency the filter certifies (the actuators must not hold a command longer than it
        assumes)."""
        act = self.supervisor.held_step(now)
        if act is None:
            return
        u = self._filter(self.u_rl_last) if act == FILTER else None
        if u is None:  # the policy's last command was invalid, or the step failed
            self._send_safe(now, src=None, rx=None)
            return
        self.counters.commands_reused += 1
        self._emit(u, None, None, None)

    def _filter(self, u_rl: np.ndarray) -> np.ndarray | None:
        """u_safe for the latest state sample (the supervisor said it is new)."""
        sup = self.supervisor
        if not sup.engine_ready:
            # the actuators hold the last command written: scheduled ones are overtaken
            self.counters.releases_dropped += sup.drop_releases()
            self._maybe_rebuild_engine()
            self.engine.reset(self.x, u_applied=self.last_u_written)
            sup.on_engine_reset()
            self.counters.engine_resets += 1
        try:
            t0 = time.perf_counter()
            u, info = self.engine.step(self.x, u_rl)
            self._engine_time = time.perf_counter() - t0
        except (ValueError, RuntimeError) as exc:
            self.counters.engine_errors += 1
            log.warning("engine step failed: %s", exc)
            sup.on_engine_error()
            return None
        self.last_u_safe = u
        self._account(info)
        return u

    def _account(self, info: dict) -> None:
        if info.get("intervened"):
            self.counters.interventions += 1
            self._tele["interv"] = 1.0
        infeasible = str(info.get("status", "")).startswith("infeasible")
        if infeasible:
            self.counters.infeasible += 1
        # the engine's monitor: disturbance outside its class
        ooc = bool(info.get("out_of_class", False)) or info.get("status") == "out_of_class"
        if ooc:
            self.counters.out_of_class += 1
        for flag, on in self.supervisor.on_step(infeasible, ooc):
            self.statustext(
                FLAG_TEXTS[flag][0 if on else 1],
                mavlink2.MAV_SEVERITY_CRITICAL if on else mavlink2.MAV_SEVERITY_NOTICE,
            )
        h = info.get("h")
        if not isinstance(h, np.ndarray):  # the engines give arrays: no conversion per step
            h = np.asarray([math.nan] if h is None else h, float)
        self._tele["h_min"] = float(h.min()) if h.size else math.nan
        self._tele["slack"] = max(self._tele["slack"], float(info.get("slack", 0.0)))
        self._tele["solve_us"] = max(self._tele["solve_us"], float(info.get("solve_us", 0.0)))
        self._d_hat = info.get("d_hat", self._d_hat)  # read (as an array) at the telemetry rate

    def _send_safe(self, now: float, src, rx: float | None) -> bool:
        """The configured safe command: through the filter while the state is fresh, raw else.

        With a fresh state it goes out at most once per state sample (like filtered commands).
        False only when the write failed (the sample is then still owed a command)."""
        sup = self.supervisor
        route = sup.safe_route(now)
        if route == HOLD:
            return True  # this sample's command is already on the bus
        t = sup.x_time_usec * 1e-6
        u = None
        if route == SAFE_FILTERED:
            u = self._filter(self.safe_command(t, self.x))
        if u is None:
            u = self.safe_command(t, self.x if sup.state_fresh(now) else None)
            sup.on_raw_command()  # the engine did not see this command: restart it later
            self.counters.failsafe_uncertified += 1
        self.counters.failsafe_commands += 1
        return self._emit(u, src, None, rx, certified=route == SAFE_FILTERED and sup.engine_ready)

    def _silent_failsafe(self, now: float) -> None:
        """While the policy is silent: one safe command per fresh state sample, as the sample
        arrives; every ``failsafe.period`` while the state is stale too (or to retry a failed
        write). Driven by both the timers and every new sample, so no sample is skipped."""
        if self.supervisor.silent_failsafe_due(now):
            ok = self._send_safe(now, src=None, rx=None)
            self.supervisor.on_silent_failsafe(ok, now)

    def _emit(self, u: np.ndarray, src, time_usec, rx: float | None, certified=True) -> bool:
        """A command for the actuators. The engine's step on the latest sample (``certified``)
        waits for its scheduled release when the release is scheduled; anything else (a raw
        failsafe command) goes out at once and overtakes the queued ones."""
        sup = self.supervisor
        if sup.scheduled:
            if certified and sup.stepped_on_latest():
                start = None
                if self.counters.commands_written == 0:
                    # nothing written yet: first what the engine assumes the actuators hold
                    # (motors off), at once, and the certified command L after it. A plant that
                    # starts its clock with the first command it receives (dobcbf-plant) would
                    # otherwise apply that command at latency 0, below the window
                    if self._write(self.last_u_written, None, None, None, record=False):
                        start = self.clock()
                sup.schedule((u, src, time_usec, rx), start)
                self._release(self.clock())  # due already (a late step): out now
                return True
            self.counters.releases_dropped += sup.drop_releases()
        return self._write(u, src, time_usec, rx)

    def _release(self, now: float) -> None:
        """Write the scheduled commands that are due."""
        for r in self.supervisor.due_releases(now):
            u, src, time_usec, rx = r.payload
            self._write(u, src, time_usec, rx, release=r)

    def _write(
        self, u: np.ndarray, src, time_usec, rx: float | None, release=None, record=True
    ) -> bool:
        """Hand ``u`` to the actuators now. ``release``: the scheduled release it is (its
        latency then comes from the supervisor's clock); ``record``: count its latency."""
        t_write = time.perf_counter()
        if self.can is not None:
            if not self._armed_sent:  # ESCs that honour ArmingStatus hear it before throttle
                self._send_arming(True)
            ok = self.can.send_raw_command(self.actuators.input_to_raw(u))
        else:
            t = int(time_usec) if time_usec is not None else max(self.supervisor.x_time_usec, 0)
            msg = self.actuators.hil_actuator_controls(u, t)
            ok = self.links["plant"].send(msg, src=src)
        t_sent = time.perf_counter()  # encode + hand to the bus: the transport's share
        self.last_write_ok = ok
        if ok:
            self.counters.commands_written += 1
            self.last_u_written = np.asarray(u, float)
            if release is not None:
                self._record_sample_latency(release.latency, release.late)
            elif record and self.supervisor.stepped_on_latest():
                wall = time.perf_counter() - self._sample_rx
                lat = wall / self._scale
                self._record_sample_latency(lat, 0.0 < self.latency[1] < lat)
            if rx is not None:
                done = time.perf_counter()
                latency = done - rx
                if latency > self.dt:
                    self.counters.late_commands += 1
                if self.n_latency < _LATENCY_CAP:
                    i = self.n_latency
                    self.latencies[i] = latency
                    self.engine_times[i] = self._engine_time
                    self.write_times[i] = t_sent - t_write
                    self.n_latency += 1
        else:
            self.counters.write_failures += 1
        # a lost command: the engine's observer assumed it applied, so the next command (or
        # failsafe) restarts the engine instead of counting the sample done
        self.supervisor.on_write(ok)
        self._engine_time = math.nan
        return ok

    def _record_sample_latency(self, lat: float, late: bool) -> None:
        """State sample read -> its command written, in vehicle seconds (the bridge's share of
        the loop latency); ``late``: past the certified window's top (an overrun)."""
        if not math.isfinite(lat):
            return
        if late:
            self.counters.latency_overruns += 1
        self._tele["lat_us"] = max(self._tele["lat_us"], lat * 1e6)
        if self.n_sample_latency < _LATENCY_CAP:
            self.sample_latencies[self.n_sample_latency] = lat
            self.n_sample_latency += 1

    # --------------------------------------------------------------------------- modes
    def _mode_changed(self, old: str, mode: str, now: float) -> None:
        """The supervisor changed mode: engage the failsafe, count and announce it."""
        log.info("mode %s -> %s", old, mode)
        if mode in (STALE_STATE, UPSTREAM_SILENT):
            self.safe_command.engage(self.x if self.supervisor.state_fresh(now) else None)
        self.counters.mode_changes += 1
        if mode == STALE_STATE:
            self.counters.failsafe_stale_state += 1
        elif mode == UPSTREAM_SILENT:
            self.counters.failsafe_upstream_silent += 1
        severity = mavlink2.MAV_SEVERITY_INFO if mode == ACTIVE else mavlink2.MAV_SEVERITY_ERROR
        self.statustext(f"mode {mode}", severity)

    def _timers(self, now: float) -> None:
        self._release(now)  # first: a scheduled write is the most time-critical
        if self.supervisor.tick(now):  # the policy is silent
            self._silent_failsafe(now)
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0 / self.cfg.bridge.heartbeat_hz
            self.heartbeat()
        if self.can is not None:
            self._can_timers(now)
        if now >= self._next_telemetry:
            self._next_telemetry = now + 1.0 / self.cfg.telemetry.rate_hz
            self.telemetry()
        self._held_step(now)
        self.services.timers(now)
        if now >= self._next_log:
            self._next_log = now + self.cfg.telemetry.log_interval
            log.info("counters %s", json.dumps(self.summary()["counters"]))

    def _can_timers(self, now: float) -> None:
        if now >= self._next_node_status:
            # drift-free at NODE_STATUS_PERIOD (0.5 s: half DroneCAN's 1 s limit, so a loop
            # delayed by a slow engine step still keeps it); resynchronised after a stall
            self._next_node_status += NODE_STATUS_PERIOD
            if self._next_node_status <= now:
                self._next_node_status = now + NODE_STATUS_PERIOD
            health, mode = self._node_health()
            self.can.send_node_status(health=health, mode=mode)
        if now >= self._next_arming:
            self._next_arming = now + ARMING_STATUS_PERIOD
            self._send_arming(self.armed)

    def _send_arming(self, armed: bool) -> None:
        if self.can.send_arming_status(armed):
            self._armed_sent = armed

    def _poll_can(self) -> None:
        for t in self.can.receive():
            if type_name(t) == "uavcan.equipment.esc.Status":
                self.counters.esc_status_rx += 1
                p = t.payload
                self.counters.esc_last[int(p.esc_index)] = {
                    "rpm": int(p.rpm),
                    "power_rating_pct": int(p.power_rating_pct),
                    "error_count": int(p.error_count),
                }

    # ----------------------------------------------------------------------- telemetry
    def _broadcast(self, msg, names=("upstream", "plant", "gcs")) -> None:
        for name in names:
            self.links[name].send(msg)

    def heartbeat_message(self):
        if self.supervisor.failsafe:
            state = mavlink2.MAV_STATE_CRITICAL
        elif self.mode == WAITING:
            state = mavlink2.MAV_STATE_STANDBY
        else:
            state = mavlink2.MAV_STATE_ACTIVE
        if self.cfg.bridge.heartbeat_as == "onboard":
            return mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, state, 3
            )
        vehicle = (
            mavlink2.MAV_TYPE_QUADROTOR
            if self.kind == "quadrotor2d"
            else mavlink2.MAV_TYPE_GROUND_ROVER
        )
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        custom = MODES.index(self.mode)  # custom_mode: the bridge's mode (see MODES)
        return mavlink2.MAVLink_heartbeat_message(
            vehicle, mavlink2.MAV_AUTOPILOT_GENERIC, base, custom, state, 3
        )

    @property
    def armed(self) -> bool:
        """True once the bridge writes actuator commands (it then writes them every sample), or
        once a client armed it (COMPONENT_ARM_DISARM)."""
        return self.counters.commands_written > 0 or self.services.armed_by_command

    def heartbeat(self) -> None:
        self._broadcast(self.heartbeat_message())

    def telemetry(self) -> None:
        boot_ms = int((self.clock() - self._start) * 1000) & 0xFFFFFFFF
        gcs = self.links["gcs"]
        for name, value in self._tele.items():
            gcs.send(mavlink2.MAVLink_named_value_float_message(boot_ms, name.encode(), value))
        d = np.asarray(self._d_hat, float)[list(self.model.disturbance_channels)]
        d = np.concatenate([d, np.zeros(3)])[:3]
        usec = int((self.clock() - self._start) * 1e6)
        gcs.send(mavlink2.MAVLink_debug_vect_message(b"d_hat", usec, *map(float, d)))
        self._tele["slack"] = 0.0
        self._tele["solve_us"] = 0.0
        self._tele["interv"] = 0.0
        self._tele["lat_us"] = 0.0

    def statustext(self, text: str, severity: int) -> None:
        self._broadcast(mavlink2.MAVLink_statustext_message(severity, text[:50].encode()))

    # --------------------------------------------------------------------------- stats
    def latency_stats(self) -> dict:
        """Percentiles (us) of arrival -> written, and of its engine step and bus write parts."""
        out = {
            "n": self.n_latency,
            "window_s": list(self.latency),
            "release": "scheduled" if self.release_delay else "immediate",
            "release_delay_s": self.release_delay,
        }
        k = self.n_sample_latency
        if k:
            v = self.sample_latencies[:k] * 1e6
            out["sample_n"] = k
            out["sample_p50_us"] = float(np.percentile(v, 50))
            out["sample_p99_us"] = float(np.percentile(v, 99))
            out["sample_min_us"] = float(v.min())
            out["sample_max_us"] = float(v.max())
        n = self.n_latency
        if n == 0:
            return out
        parts = {"": self.latencies, "engine_": self.engine_times, "write_": self.write_times}
        for key, arr in parts.items():
            v = arr[:n][np.isfinite(arr[:n])] * 1e6
            if v.size:
                out[f"{key}p50_us"] = float(np.percentile(v, 50))
                out[f"{key}p99_us"] = float(np.percentile(v, 99))
        out["max_us"] = float(self.latencies[:n].max() * 1e6)
        return out

    def summary(self) -> dict:
        self.counters.rate_limited = self.admission.dropped
        return {
            "mode": self.mode,
            "counters": asdict(self.counters),
            "links": {n: asdict(ln.counters) for n, ln in self.links.items()},
            "can": asdict(self.can.counters) if self.can is not None else None,
            "latency": self.latency_stats(),
        }

    def close(self) -> None:
        if hasattr(self.engine, "close"):
            self.engine.close()
        for ln in self.links.values():
            ln.close()
        if self.can is not None:
            self.can.close()
