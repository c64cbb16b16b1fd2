"""MAVLink microservices of the bridge's own component: commands, parameters, vehicle telemetry.

- COMMAND_LONG / COMMAND_INT addressed to the bridge (its ids, or its system with component 0, or
  a broadcast) always get a COMMAND_ACK on the link they came from: ACCEPTED for what it does
  (REQUEST_MESSAGE, SET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES), UNSUPPORTED otherwise.
- AUTOPILOT_VERSION on request.
- Arming and offboard as PX4 answers them: COMPONENT_ARM_DISARM arms when a fresh state is there
  (TEMPORARILY_REJECTED otherwise, as PX4's preflight checks); disarming once the bridge
  commands the actuators is rejected the same way (in flight: it has no landed state).
  DO_SET_MODE to offboard (PX4 main mode 6) is accepted only after an offboard setpoint stream
  of at least 2 Hz from the allowlisted client (PX4's "proof of life"), TEMPORARILY_REJECTED
  before; other modes are UNSUPPORTED.
- The parameter protocol (PARAM_REQUEST_LIST / _READ / PARAM_SET) over :mod:`.params`.
- HEARTBEAT as a vehicle, ATTITUDE, LOCAL_POSITION_NED and SYS_STATUS (the filter's health in
  ``onboard_control_sensors_*``), each at its own interval (SET_MESSAGE_INTERVAL changes it).
"""

from __future__ import annotations

import logging
import math

from . import wire
from .mavlink_link import mavlink2
from .params import ParamTable
from .supervisor import UPSTREAM_SILENT

log = logging.getLogger(__name__)

M = mavlink2
# SYS_STATUS bits that carry the filter's health (present and enabled always; health as below)
SENSOR_STATE = M.MAV_SYS_STATUS_AHRS  # the filtered-on state is fresh
SENSOR_FILTER = M.MAV_SYS_STATUS_OBSTACLE_AVOIDANCE  # the safety QP is feasible
SENSOR_BARRIER = M.MAV_SYS_STATUS_GEOFENCE  # every barrier value h >= 0
SENSOR_OUTPUTS = M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS  # commands reach the bus
SENSOR_COMMANDS = M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER  # the policy's command stream is alive
SENSORS = SENSOR_STATE | SENSOR_FILTER | SENSOR_BARRIER | SENSOR_OUTPUTS | SENSOR_COMMANDS

STREAMED = {  # message id -> default interval, s
    M.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
}
ON_REQUEST = {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HEARTBEAT, *STREAMED}
VERSION = (0, 1, 0)  # the package's version, for AUTOPILOT_VERSION.flight_sw_version
PX4_MAIN_MODE_OFFBOARD = 6  # PX4's custom main mode (DO_SET_MODE param2)
PROOF_OF_LIFE_HZ = 2.0  # PX4: offboard needs setpoints at >= 2 Hz before it takes over


class Services:
    def __init__(self, bridge):
        self.b = bridge
        self.params = ParamTable(
            bridge.cfg,
            live={"ENG_LATENCY": lambda: bridge.latency_setting},
            model=bridge.model,
            engine=lambda: bridge.engine,
        )
        self.intervals = dict(STREAMED)
        self._next = dict.fromkeys(STREAMED, bridge.clock())
        self.acks = 0
        self.params_sent = 0
        self.armed_by_command = False
        self.offboard = False  # DO_SET_MODE offboard accepted
        self._setpoints: list[float] = []  # arrival times of the client's offboard setpoints

    # ---------------------------------------------------------------------- intake
    def compid(self, link: str) -> int:
        """The bridge's component id on ``link`` (the vehicle's autopilot on the offboard one)."""
        return self.b.up_compid if link == "upstream" else self.b.compid

    def for_us(self, msg, link: str) -> bool:
        ts = getattr(msg, "target_system", 0) or 0
        tc = getattr(msg, "target_component", 0) or 0
        return ts in (0, self.b.sysid) and tc in (0, self.compid(link))

    def handle(self, frame) -> bool:
        """Serve ``frame`` if it is a request to this component; True when it was one only for us
        (not to be forwarded)."""
        t = frame.msg.get_type()
        if not self.for_us(frame.msg, frame.link):
            return False
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(frame)
        elif t == "PARAM_REQUEST_LIST":
            for i in range(len(self.params.params)):
                self._param_value(frame, i)
        elif t == "PARAM_REQUEST_READ":
            self._param_read(frame)
        elif t == "PARAM_SET":
            self._param_set(frame)
        else:
            return False
        ts = getattr(frame.msg, "target_system", 0)
        tc = getattr(frame.msg, "target_component", 0)
        return ts == self.b.sysid and tc == self.compid(frame.link)

    def _reply(self, frame, msg) -> None:
        self.b.links[frame.link].send(msg)

    # -------------------------------------------------------------------- commands
    def _command(self, frame) -> None:
        m = frame.msg
        result = self._run_command(m.command, m.param1, m.param2)
        self.acks += 1
        self._reply(
            frame,
            M.MAVLink_command_ack_message(
                m.command, result, 0, 0, frame.src_system, frame.src_component
            ),
        )
        if result == M.MAV_RESULT_ACCEPTED and m.command in (
            M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        ):
            mid = (
                int(m.param1)
                if m.command == M.MAV_CMD_REQUEST_MESSAGE
                else M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            )
            self._reply(frame, self.message(mid))

    def setpoint(self, now: float) -> None:
        """An offboard setpoint from the allowlisted client (the proof of life)."""
        self._setpoints.append(now)
        if len(self._setpoints) > 8:
            del self._setpoints[0]

    def proof_of_life(self, now: float) -> bool:
        """Setpoints at >= 2 Hz: the last two within 1 / 2 Hz of each other and of now."""
        t = self._setpoints
        period = 1.0 / PROOF_OF_LIFE_HZ
        return len(t) >= 2 and now - t[-1] <= period and t[-1] - t[-2] <= period

    def _arm(self, p1: float, p2: float) -> int:
        now = self.b.clock()
        if not math.isfinite(p1):
            return M.MAV_RESULT_DENIED
        if p1 >= 0.5:
            if not self.b.state_fresh(now):
                self.b.statustext("Arming denied: no vehicle state", M.MAV_SEVERITY_CRITICAL)
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            self.armed_by_command = True
            return M.MAV_RESULT_ACCEPTED
        if self.b.counters.commands_written > 0:
            # once it commands, the bridge keeps the vehicle up (policy or failsafe) and has no
            # landed state to disarm in: refused, forced or not, as PX4 refuses in flight
            self.b.statustext("Disarming denied: in flight", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        self.armed_by_command = False
        self.offboard = False
        return M.MAV_RESULT_ACCEPTED

    def _set_mode(self, p1: float, p2: float) -> int:
        if not (math.isfinite(p1) and math.isfinite(p2)):
            return M.MAV_RESULT_DENIED
        custom = int(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if not (custom and int(p2) == PX4_MAIN_MODE_OFFBOARD):
            return M.MAV_RESULT_UNSUPPORTED  # the bridge has no other flight modes to switch to
        if not self.proof_of_life(self.b.clock()):
            self.b.statustext("Offboard denied: no setpoints", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        self.offboard = True
        return M.MAV_RESULT_ACCEPTED

    def _run_command(self, command: int, p1: float, p2: float) -> int:
        # (unused params may be NaN: MAVSDK sends them so; each command checks its own)
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p1, p2)
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode(p1, p2)
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return M.MAV_RESULT_ACCEPTED
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            ok = math.isfinite(p1) and int(p1) in ON_REQUEST
            return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_UNSUPPORTED
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not (math.isfinite(p1) and int(p1) in STREAMED and math.isfinite(p2)):
                return M.MAV_RESULT_UNSUPPORTED
            mid, us = int(p1), p2
            if us == 0:
                self.intervals[mid] = STREAMED[mid]  # 0: back to the default rate
            elif us < 0:
                self.intervals[mid] = math.inf  # -1: stop streaming it
            else:
                self.intervals[mid] = max(us * 1e-6, 0.005)  # at most 200 Hz
            self._next[mid] = self.b.clock()
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    # ------------------------------------------------------------------ parameters
    def _param_value(self, frame, i: int) -> None:
        table = self.params.params
        name = table[i].name
        value = self.params.get(name)
        msg = M.MAVLink_param_value_message(
            name.encode(), value, M.MAV_PARAM_TYPE_REAL32, len(table), i
        )
        self.params_sent += 1
        self._reply(frame, msg)

    @staticmethod
    def _name(param_id) -> str:
        if isinstance(param_id, bytes):
            param_id = param_id.decode("ascii", "replace")
        return str(param_id).rstrip("\x00")

    def _param_read(self, frame) -> None:
        m = frame.msg
        names = self.params.names
        if m.param_index >= 0:
            if m.param_index < len(names):
                self._param_value(frame, m.param_index)
            return
        name = self._name(m.param_id)
        if name in names:
            self._param_value(frame, names.index(name))

    def _param_set(self, frame) -> None:
        name = self._name(frame.msg.param_id)
        names = self.params.names
        if name not in names:
            self.b.statustext(f"PARAM_SET: unknown {name}"[:50], M.MAV_SEVERITY_WARNING)
            return  # the protocol's answer to an unknown name is silence
        old = self.params.get(name)
        refused = self.params.set(name, float(frame.msg.param_value))
        if not refused:
            try:
                self.b.params_changed(name)
            except ValueError as exc:  # in range, but what it derives cannot be built
                self.params.set(name, old)
                self.b.params_changed(name)
                refused = f"{name}: {exc}"
        if refused:
            log.warning("PARAM_SET refused: %s", refused)
            self.b.statustext(f"PARAM_SET refused: {refused}"[:50], M.MAV_SEVERITY_WARNING)
        self._param_value(frame, names.index(name))  # the value now in force, either way

    # --------------------------------------------------------------- vehicle telemetry
    def timers(self, now: float) -> None:
        for mid, period in self.intervals.items():
            if now >= self._next[mid] and math.isfinite(period):
                self._next[mid] = now + period
                msg = self.message(mid)
                if msg is not None:
                    self.b.send_vehicle(msg)

    def next_deadline(self) -> float:
        return min(self._next.values())

    def message(self, mid: int):
        b = self.b
        boot_ms = int((b.clock() - b._start) * 1000) & 0xFFFFFFFF
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return b.heartbeat_message()
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            major, minor, patch = VERSION
            caps = (
                M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            )
            sw = (major << 24) | (minor << 16) | (patch << 8) | 0xFF  # 0xFF: a release
            custom = [0] * 8  # no custom version hashes
            uid = (b.sysid << 8) | b.compid
            return M.MAVLink_autopilot_version_message(
                caps, sw, 0, 0, 0, custom, custom, custom, 0, 0, uid
            )
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            return M.MAVLink_sys_status_message(
                SENSORS, SENSORS, self.health(), 0, 0, -1, -1, 0, 0, 0, 0, 0, 0
            )
        if b.x is None:
            return None  # no state yet: nothing to report
        pos, q, vel, rates = wire.state_to_ned(b.kind, b.x)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, yaw = 0.0, 0.0, 0.0
            if b.kind == "quadrotor2d":
                pitch = float(b.x[2])
            else:
                yaw = float(b.x[2])
            wrap = lambda a: math.remainder(a, 2 * math.pi)  # noqa: E731 - ATTITUDE is wrapped
            rates = [0.0 if math.isnan(r) else r for r in rates]
            return M.MAVLink_attitude_message(boot_ms, roll, wrap(pitch), wrap(yaw), *rates)
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            vel = [0.0 if math.isnan(v) else v for v in vel]
            return M.MAVLink_local_position_ned_message(boot_ms, *pos, *vel)
        return None

    def health(self) -> int:
        b = self.b
        now = b.clock()
        bits = 0
        if b.state_fresh(now):
            bits |= SENSOR_STATE
        if not b.supervisor.infeasible:
            bits |= SENSOR_FILTER
        h = b._tele["h_min"]
        if not (isinstance(h, float) and h < 0):  # unknown (no step yet) counts as healthy
            bits |= SENSOR_BARRIER
        if b.last_write_ok:
            bits |= SENSOR_OUTPUTS
        if b.mode != UPSTREAM_SILENT:
            bits |= SENSOR_COMMANDS
        return bits
