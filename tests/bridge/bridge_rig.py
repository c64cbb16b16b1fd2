"""An in-process bridge between test-owned sockets: the test plays policy, plant and GCS.

The bridge is the real one (real sockets on loopback, python-can's virtual bus, the real filter);
it spins in a thread while the test sends crafted frames and reads what comes out.
"""

from __future__ import annotations

import os
import socket
import struct
import threading
import time

import can
import numpy as np

from dobcbf.bridge import wire
from dobcbf.bridge.config import load_config
from dobcbf.bridge.dronecan_link import DroneCanLink, type_name
from dobcbf.bridge.mavlink_link import MavlinkLink, mavlink2
from dobcbf.bridge.runtime import Bridge
from dobcbf.bridge.transport import open_transport

POLICY_IDS = (245, 190)
HOVER = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])  # quadrotor at rest inside its keep-in circle
# the largest rotor thrust one RawCommand count spans (N): full throttle on the default curve
# (thrust = u_max s^2, s = (throttle - 0.05) / 0.95: d thrust / d count = 2 u_max / (0.95 8191))
RAW_STEP = 2 * 2.0 / (0.95 * 8191) + 1e-9


def unknown_frame(msgid: int, payload: bytes, seq: int = 7, src=POLICY_IDS) -> bytes:
    """A well-formed MAVLink 2 frame with a message id pymavlink does not know."""
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, src[0], src[1], msgid & 0xFFFF, msgid >> 16
    )
    crc = mavlink2.x25crc(header[1:] + payload)
    return header + payload + struct.pack("<H", crc.crc)


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Rig:
    def __init__(
        self,
        model="quadrotor2d",
        downstream="can",
        key: bytes | None = None,
        key_file: str | None = None,
        **overrides,
    ):
        sim_port = free_port()
        up_port = free_port(socket.SOCK_DGRAM)  # the bridge's vehicle port (PX4: 14580)
        client_port = free_port(socket.SOCK_DGRAM)  # where the offboard client listens (14540)
        gcs_port = free_port(socket.SOCK_DGRAM)
        self.channel = f"rig-{sim_port}-{os.getpid()}"
        cfg = {
            "model": model,
            "upstream.address": f"udpout:127.0.0.1:{client_port}",
            "upstream.bind": f"127.0.0.1:{up_port}",
            "downstream.mavlink": f"tcp:127.0.0.1:{sim_port}",
            "downstream.kind": downstream,
            "downstream.can_interface": "virtual",
            "downstream.can_channel": self.channel,
            "telemetry.address": f"udpout:127.0.0.1:{gcs_port}",
            "telemetry.log_interval": 0.0,
            # the rig steps the bridge frame by frame: the ideal loop (no latency window, no
            # held-command steps); the real-time HIL tests cover engine.latency
            "engine.latency": 0.0,
        }
        # the rig's states are scripted, not physics (a vehicle frozen under thrust): the robust
        # filter's class monitor rightly calls that out of class; its recovery is off here so
        # the tests see the certified command (test_hil_* fly the real thing)
        if model == "quadrotor2d" and overrides.get("engine.kind", "python") == "python":
            cfg["engine.options"] = {"recovery": False}
        if key_file:
            cfg["signing.key_file"] = key_file
        cfg.update(overrides)
        self.cfg = load_config(None, cfg)
        # the test's ends of the three links (and the CAN bus) exist before the bridge starts
        self.plant = MavlinkLink("plant", open_transport(f"tcpin:127.0.0.1:{sim_port}"), 1, 1, key)
        self.gcs = MavlinkLink("gcs", open_transport(f"udpin:127.0.0.1:{gcs_port}"), 255, 190, key)
        self.can = DroneCanLink(lambda: can.Bus(interface="virtual", channel=self.channel), 20)
        # an offboard client as MAVSDK is one: listening on its port for the vehicle
        self.client = MavlinkLink(
            "client", open_transport(f"udpin:127.0.0.1:{client_port}"), *POLICY_IDS, key, 6
        )
        self.up_port = up_port
        self.client_port = client_port
        self.bridge = Bridge(self.cfg)
        self.kind = self.bridge.kind
        self.model = self.bridge.model
        self.actuators = self.bridge.actuators
        self.policy = self.new_policy(key)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.t_usec = 0
        self.wait_until(lambda: self.plant.transport.connected, poll=self.plant.poll)

    def new_policy(self, key: bytes | None = None, ids=POLICY_IDS) -> MavlinkLink:
        return MavlinkLink(
            "policy", open_transport(f"udpout:127.0.0.1:{self.up_port}"), ids[0], ids[1], key, 5
        )

    def _spin(self) -> None:
        while not self._stop:
            self.bridge.spin_once(0.002)

    def close(self) -> dict:
        self._stop = True
        self.thread.join(5)
        assert not self.thread.is_alive(), "bridge loop did not stop"
        summary = self.bridge.summary()
        self.bridge.close()
        for link in (self.plant, self.gcs, self.policy, self.client):
            link.close()
        self.can.close()
        return summary

    @property
    def counters(self):
        return self.bridge.counters

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def wait_until(cond, timeout: float = 5.0, poll=None) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if poll is not None:
                poll()
            if cond():
                return
            time.sleep(0.002)
        raise AssertionError("condition not met in time")

    def send_state(self, x, advance: bool = True) -> None:
        if advance:
            self.t_usec += int(self.model.dt * 1e6)
        self.plant.poll()
        self.plant.send(wire.encode_odometry(self.kind, x, self.t_usec))

    def command_frame(self, u=None, controls=None, link=None) -> bytes:
        link = link or self.policy
        if controls is None:
            controls = self.actuators.input_to_controls(u)
        msg = mavlink2.MAVLink_hil_actuator_controls_message(self.t_usec, controls, 0, 0)
        return link.pack(msg)

    def send_command(self, u=None, controls=None, link=None) -> None:
        link = link or self.policy
        link.send_raw(self.command_frame(u, controls, link))

    def read_raw_commands(self, n: int = 1, timeout: float = 3.0) -> list[np.ndarray]:
        """The next ``n`` RawCommands the bridge wrote, as model inputs."""
        out: list[np.ndarray] = []
        end = time.monotonic() + timeout
        while len(out) < n and time.monotonic() < end:
            for t in self.can.receive():
                if type_name(t) == "uavcan.equipment.esc.RawCommand":
                    out.append(self.actuators.raw_to_input(list(t.payload.cmd)))
            time.sleep(0.001)
        assert len(out) >= n, f"expected {n} RawCommands, got {len(out)}"
        return out

    def drain_can(self) -> list:
        time.sleep(0.02)
        return self.can.receive(10_000)

    def read_frames(self, link: MavlinkLink, timeout: float = 0.3) -> list:
        frames = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            link.poll()
            frames += link.read()
            time.sleep(0.002)
        return frames

    def step(self, x, u_rl) -> np.ndarray:
        """One filtered exchange: state, then command, then the RawCommand that came out."""
        self.send_state(x)
        self.wait_until(lambda: self.bridge.x_time_usec == self.t_usec)
        self.can.receive(10_000)  # forget commands written before this exchange
        self.send_command(u_rl)
        return self.read_raw_commands(1)[0]
