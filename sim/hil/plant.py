"""The plant stub: the vehicle's hardware interfaces around a simulated model.

It reads actuator commands (DroneCAN ``esc.RawCommand`` from its CAN bus, or MAVLink
``HIL_ACTUATOR_CONTROLS`` on its simulator port), integrates the model with its *true*
disturbance (:func:`dobcbf.models.simulate_step`), publishes the state as ``ODOMETRY`` or
``HIL_STATE_QUATERNION`` plus a HEARTBEAT, sends ``esc.Status`` and ``NodeStatus`` on CAN (and
answers GetNodeInfo and param.GetSet for its node), decodes RawCommand as an ESC throttle
through the same thrust curve as the bridge (:class:`dobcbf.bridge.wire.ThrustCurve`), and
writes the ground-truth trajectory with every violation of the model's safe set
(:meth:`dobcbf.models.ControlAffineModel.safe_value`, the physical set without filter margins) to
CSV.

Modes: real time or lockstep (one step per command received, for deterministic tests). Real
time integrates every ``dt`` of wall-clock time piecewise: each command acts from the moment it
was read, the previous one until then (as motors do), so a late command costs what it would cost
a real vehicle; the state is published at the end of each period. Either way the model starts
moving only once the first command arrives (the vehicle is "armed" by its first command).
"""

from __future__ import annotations

import csv
import logging
import math
import select
import threading
import time
from dataclasses import asdict, dataclass

import numpy as np

from dobcbf.bridge import wire
from dobcbf.bridge.dronecan_link import NODE_STATUS_PERIOD, DroneCanLink, open_bus, type_name
from dobcbf.bridge.dronecan_node import NodeParam, NodeServices
from dobcbf.bridge.mavlink_link import MavlinkLink, mavlink2
from dobcbf.bridge.transport import open_transport
from dobcbf.models import simulate_step

log = logging.getLogger("dobcbf.plant")

_LOCKSTEP_RESEND = 0.1  # s: republish the state while waiting, for peers that join late


@dataclass
class PlantCounters:
    steps: int = 0
    violations: int = 0  # steps whose new state is outside the safe set
    can_commands: int = 0
    mavlink_commands: int = 0
    invalid_commands: int = 0
    states_sent: int = 0
    command_timeouts: int = 0
    commands_superseded: int = 0  # real time: replaced within the same 0.1 ms (never acted)
    arming_status_rx: int = 0  # uavcan.equipment.safety.ArmingStatus heard
    esc_armed: int = -1  # the last ArmingStatus: 1 armed, 0 disarmed, -1 none heard


class CanServer:
    """A python-can-remote server in this process, serving a virtual bus to other processes."""

    def __init__(self, host: str, port: int, channel: str):
        from can_remote import RemoteServer

        try:
            self.server = RemoteServer(host, port, interface="virtual", channel=channel)
        except OSError as exc:  # e.g. the port is taken: say which one
            raise OSError(
                exc.errno, f"cannot start the CAN server on {host}:{port}: {exc.strerror}"
            ) from None
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


class Plant:
    def __init__(
        self,
        model,
        x0=None,
        mavlink_address: str = "tcpin:127.0.0.1:4560",
        can: str = "server",  # "server" (python-can-remote), "virtual" (in-process) or "off"
        can_server: tuple[str, int] = ("127.0.0.1", 54701),
        can_channel: str = "dobcbf-plant",
        lockstep: bool = False,
        state_rate: float = 0.0,
        state_message: str = "odometry",
        command_timeout: float = 0.5,
        csv_path: str | None = None,
        violations_csv: str | None = None,
        system_id: int = 1,
        component_id: int = 1,
        node_id: int = 20,
        esc_status_rate: float = 10.0,
        signing_key: bytes | None = None,
        wheel_track: float = 0.3,
        home=wire.DEFAULT_HOME,
        time_scale: float = 1.0,
        thrust_quadratic: float = 1.0,
        idle_throttle: float = 0.05,
    ):
        self.model = model
        self.kind = wire.model_kind(model)
        self.dt = float(model.dt)
        # RK4 sub-steps of about 1 ms, at most the core's default 10: fewer at high rates
        self.substeps = min(10, max(1, math.ceil(self.dt / 1e-3 - 1e-9)))
        if x0 is None:
            x0 = model.start if self.kind == "unicycle" else np.zeros(model.n)
        self.x = np.asarray(x0, float).copy()
        if self.x.shape != (model.n,) or not np.all(np.isfinite(self.x)):
            raise ValueError(f"x0 must be {model.n} finite numbers, got {x0!r}")
        self.actuators = wire.ActuatorMap(
            model, wheel_track, wire.ThrustCurve(thrust_quadratic, idle_throttle)
        )
        self.u = np.zeros(model.m)  # motors off until commanded
        self.lockstep = lockstep
        # real time: wall-clock seconds per vehicle second (1 = real time; 4 = the vehicle's
        # clock runs 4x slower, for a filter too slow for the model's rate on this machine)
        if not (math.isfinite(time_scale) and 1.0 <= time_scale <= 100.0):
            raise ValueError(f"time_scale must be in [1, 100], got {time_scale!r}")
        self.time_scale = float(time_scale)
        self.state_period = 1.0 / state_rate if state_rate > 0 else self.dt
        if state_message not in ("odometry", "hil_state_quaternion"):
            raise ValueError(
                f"state_message {state_message!r}: choose odometry or hil_state_quaternion"
            )
        self.state_message = state_message
        self.home = home
        self.command_timeout = command_timeout
        self.counters = PlantCounters()
        self.h_min_seen = self.model.safe_value(self.x)
        self.t = 0.0
        self.armed = False
        self.link = MavlinkLink(
            "sim", open_transport(mavlink_address), system_id, component_id, signing_key
        )
        self.can_server = None
        self.can: DroneCanLink | None = None
        if can == "server":
            self.can_server = CanServer(can_server[0], can_server[1], can_channel)
        if can in ("server", "virtual"):
            self.can = DroneCanLink(lambda: open_bus("virtual", can_channel), node_id=node_id)
            self.can.services = self._can_services()
        elif can != "off":
            raise ValueError(f"can {can!r}: choose server, virtual or off")
        self.esc_period = 1.0 / esc_status_rate if esc_status_rate > 0 else math.inf
        self._raw_last = [0] * model.m
        self._pending: list[tuple[float, np.ndarray]] = []  # (read at, monotonic s; input)
        self._sample_at = math.nan  # wall time the latest state sample was taken (real time)
        self._apply_latency: list[float] = []  # s from a sample to the next command's arrival
        self._awaiting_command = False
        self._last_cmd = -math.inf
        self._stop = False
        self._csv_file = open(csv_path, "w", newline="") if csv_path else None  # noqa: SIM115
        self._viol_file = open(violations_csv, "w", newline="") if violations_csv else None  # noqa: SIM115
        header = (
            ["step", "t"]
            + list(model.state_names)
            + list(model.input_names)
            + ["h_min", "violation"]
        )
        self._csv = csv.writer(self._csv_file) if self._csv_file else None
        self._viol = csv.writer(self._viol_file) if self._viol_file else None
        for w in (self._csv, self._viol):
            if w is not None:
                w.writerow(header)
        self._record(self.u)

    def _can_services(self) -> NodeServices:
        """The ESC node's parameters: the thrust curve (read-only: it must match the bridge's),
        the command timeout (writable) and the node id."""
        c = self.actuators.curve

        def set_timeout(v: float) -> None:
            self.command_timeout = float(v)

        params = [
            NodeParam("THR_MDL_FAC", lambda: c.k, 0.0, 1.0, c.k),
            NodeParam("THR_IDLE", lambda: c.idle, 0.0, 0.49, c.idle),
            NodeParam(
                "CMD_TIMEOUT",
                lambda: self.command_timeout,
                0.05,
                10.0,
                self.command_timeout,
                set=set_timeout,
            ),
            NodeParam("NODE_ID", lambda: self.can.node_id, 1, 127, self.can.node_id, integer=True),
        ]
        return NodeServices("org.dobcbf.plant", params, lambda: (0, 0))

    # ------------------------------------------------------------------------ output
    def _record(self, u) -> None:
        h = self.model.safe_value(self.x)  # signed distance (m) to the edge of the safe set
        self.h_min_seen = min(self.h_min_seen, h)
        violation = not self.model.in_safe_set(self.x)
        if violation and self.counters.steps > 0:
            self.counters.violations += 1
        row = [self.counters.steps, f"{self.t:.6f}"]
        row += [f"{v:.9g}" for v in self.x] + [f"{v:.9g}" for v in u]
        row += [f"{h:.9g}", int(violation)]
        if self._csv is not None:
            self._csv.writerow(row)
        if violation and self._viol is not None:
            self._viol.writerow(row)

    def time_usec(self) -> int:
        return int(round(self.t * 1e6))

    def publish_state(self) -> None:
        velocity = None
        if self.kind == "unicycle":
            velocity = self.model.dynamics(self.x, self.u)[:2]
        if self.state_message == "odometry":
            msg = wire.encode_odometry(self.kind, self.x, self.time_usec(), velocity)
        else:
            msg = wire.encode_hil_state_quaternion(
                self.kind, self.x, self.time_usec(), self.home, velocity
            )
        if self.link.send(msg):
            self.counters.states_sent += 1

    def heartbeat(self) -> None:
        mav_type = (
            mavlink2.MAV_TYPE_QUADROTOR
            if self.kind == "quadrotor2d"
            else mavlink2.MAV_TYPE_GROUND_ROVER
        )
        base = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        self.link.send(
            mavlink2.MAVLink_heartbeat_message(
                mav_type, mavlink2.MAV_AUTOPILOT_GENERIC, base, 0, mavlink2.MAV_STATE_ACTIVE, 3
            )
        )

    def esc_status(self) -> None:
        if self.can is None:
            return
        for i, raw in enumerate(self._raw_last):
            # rpm ~ throttle above idle (a fixed-pitch propeller's thrust ~ rpm^2)
            idle = self.actuators.curve.idle if self.kind == "quadrotor2d" else 0.0
            frac = max(0.0, (abs(raw) / 8191.0 - idle) / (1.0 - idle)) * (1 if raw >= 0 else -1)
            self.can.send_esc_status(i, rpm=int(frac * 20000), power_pct=int(abs(frac) * 100))

    # ------------------------------------------------------------------------- input
    def _read_inputs(self) -> None:
        for frame in self.link.read():
            if frame.msg is None or frame.msgid != mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                continue
            try:
                u = self.actuators.controls_to_input(frame.msg.controls)
            except ValueError:
                self.counters.invalid_commands += 1
                continue
            self.counters.mavlink_commands += 1
            self._pending.append((time.monotonic(), u))
        if self.can is None:
            return
        for t in self.can.receive():
            kind = type_name(t)
            if kind == "uavcan.equipment.safety.ArmingStatus":
                self.counters.arming_status_rx += 1
                self.counters.esc_armed = int(t.payload.status == t.payload.STATUS_FULLY_ARMED)
                continue
            if kind != "uavcan.equipment.esc.RawCommand":
                continue
            raw = list(t.payload.cmd)
            try:
                u = self.actuators.raw_to_input(raw)
            except ValueError:
                self.counters.invalid_commands += 1
                continue
            self._raw_last = raw
            self.counters.can_commands += 1
            self._pending.append((time.monotonic(), u))

    def _step(self, u) -> None:
        self.u = np.asarray(u, float)
        self.x = simulate_step(self.model, self.x, self.u, substeps=self.substeps)
        self.t += self.dt
        self.counters.steps += 1
        self._record(self.u)

    def _step_real_time(self, start: float, end: float, timed_out: bool) -> None:
        """The period ``[start, end)`` of wall-clock time: the held command until the first
        command read in it, that one until the next, ... (commands read later wait for their
        own period). ``timed_out``: the ESC command timeout: motors off for the period."""
        segments = []  # (wall-clock duration, input)
        t, u = start, self.u
        while self._pending and self._pending[0][0] < end:
            at, u_new = self._pending.pop(0)
            at = max(at, t)  # read before the period began (the plant ran late): from its start
            if self._awaiting_command and math.isfinite(self._sample_at):
                self._apply_latency.append((at - self._sample_at) / self.time_scale)
                self._awaiting_command = False
            if at - t > 1e-4:
                segments.append((at - t, u))
                t = at
            elif segments or t > start:
                self.counters.commands_superseded += 1
            u = u_new
        segments.append((end - t, u))
        if timed_out:
            if np.any(u != 0):
                self.counters.command_timeouts += 1
            segments = [(end - start, np.zeros(self.model.m))]
        for d, ui in segments:
            d /= self.time_scale  # vehicle time
            if d > 0.0:
                n = min(10, max(1, math.ceil(d / 1e-3 - 1e-9)))  # RK4 sub-steps of <= 1 ms
                self.x = simulate_step(self.model, self.x, ui, dt=d, substeps=n)
        self.u = np.asarray(segments[-1][1], float)
        self.t += self.dt
        self.counters.steps += 1
        self._record(self.u)
        self._sample_at = end
        self._awaiting_command = True

    # -------------------------------------------------------------------------- loop
    def stop(self) -> None:
        self._stop = True

    @property
    def stopped(self) -> bool:
        """True when the run was ended by stop() (a signal) rather than by its own limits."""
        return self._stop

    def run(self, max_steps: int | None = None, duration: float | None = None) -> None:
        start = time.monotonic()
        end = math.inf if duration is None else start + duration
        next_hb = start
        next_node_status = start  # its own timer: never more than 1 s apart (DroneCAN)
        next_esc = start
        next_state = start
        next_step = math.inf
        wait_cap = 0.001 if self.can is not None else 0.02
        # at the step rate, each new state goes out right after its step (never a stale copy);
        # the timer still publishes before the first command and at other state rates
        state_on_step = not self.lockstep and abs(self.state_period - self.dt) < 1e-12
        period = self.dt * self.time_scale  # wall-clock seconds per step
        while not self._stop and time.monotonic() < end:
            if max_steps is not None and self.counters.steps >= max_steps:
                break
            now = time.monotonic()
            deadline = min(next_hb, next_node_status, next_esc, next_state, next_step)
            self.link.poll()
            fd = self.link.transport.fileno()
            listener = getattr(self.link.transport, "listener_fileno", lambda: -1)()
            fds = [f for f in (fd, listener) if f >= 0]
            timeout = max(0.0, min(wait_cap, deadline - now))
            try:
                select.select(fds, [], [], timeout)
            except (OSError, ValueError):
                pass
            self._read_inputs()
            now = time.monotonic()
            if self._pending:
                self._last_cmd = self._pending[-1][0]
                if not self.armed:
                    self.armed = True
                    # real time starts with the first command, which acts from its arrival
                    next_step = self._pending[0][0] + period
            if self.lockstep:
                while self._pending and (max_steps is None or self.counters.steps < max_steps):
                    self._step(self._pending.pop(0)[1])
                    self.publish_state()
                    next_state = now + _LOCKSTEP_RESEND
            elif self.armed and now >= next_step:
                # ESC command timeout: motors stop when nothing came for command_timeout
                timed_out = next_step - self._last_cmd > self.command_timeout
                self._step_real_time(next_step - period, next_step, timed_out)
                if state_on_step:
                    self.publish_state()
                next_step += period
                if next_step < now - 10 * period:  # far behind (suspended): resync
                    next_step = now + period
                    self._pending = [(max(a, now), u) for a, u in self._pending]
            if now >= next_state and not (state_on_step and self.armed):
                self.publish_state()
                if self.lockstep:
                    next_state = now + _LOCKSTEP_RESEND
                else:  # drift-free schedule, resynchronised after a long stall
                    next_state += self.state_period * self.time_scale
                    if next_state < now:
                        next_state = now + self.state_period * self.time_scale
            if now >= next_hb:
                next_hb = now + 1.0
                self.heartbeat()
            if now >= next_node_status and self.can is not None:
                next_node_status += NODE_STATUS_PERIOD  # drift-free, resynchronised after a stall
                if next_node_status <= now:
                    next_node_status = now + NODE_STATUS_PERIOD
                self.can.send_node_status()
            if now >= next_esc:
                next_esc = now + self.esc_period
                self.esc_status()

    def announce_done(self) -> None:
        """Tell the bridge and the policy that the run is over (they exit on it): a HEARTBEAT in
        MAV_STATE_POWEROFF and a STATUSTEXT. Only after --steps/--duration, not on a signal."""
        self.link.send(
            mavlink2.MAVLink_heartbeat_message(
                self.mav_type(),
                mavlink2.MAV_AUTOPILOT_GENERIC,
                0,
                0,
                mavlink2.MAV_STATE_POWEROFF,
                3,
            )
        )
        self.link.send(mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_INFO, b"done"))
        end = time.monotonic() + 0.2
        while time.monotonic() < end:  # flush the TCP writer before closing
            self.link.poll()
            time.sleep(0.01)

    def mav_type(self) -> int:
        if self.kind == "quadrotor2d":
            return mavlink2.MAV_TYPE_QUADROTOR
        return mavlink2.MAV_TYPE_GROUND_ROVER

    def apply_latency(self) -> dict:
        """Real time: from each state sample to the first command read after it (ms): the loop
        latency the filter must cover, as the vehicle sees it."""
        v = np.asarray(self._apply_latency) * 1e3
        if v.size == 0:
            return {"n": 0}
        return {
            "n": int(v.size),
            "p50_ms": float(np.percentile(v, 50)),
            "p99_ms": float(np.percentile(v, 99)),
            "max_ms": float(v.max()),
            "over_dt": int(np.sum(v > self.dt * 1e3)),
        }

    def summary(self) -> dict:
        return {
            "model": self.kind,
            "steps": self.counters.steps,
            "t": self.t,
            "violations": self.counters.violations,
            "h_min": self.h_min_seen,
            "x_final": self.x.tolist(),
            "counters": asdict(self.counters),
            "apply_latency": self.apply_latency(),
        }

    def close(self) -> None:
        for f in (self._csv_file, self._viol_file):
            if f is not None:
                f.close()
        self.link.close()
        if self.can is not None:
            self.can.close()
        if self.can_server is not None:
            self.can_server.close()
