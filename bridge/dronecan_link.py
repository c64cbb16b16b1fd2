"""DroneCAN messages over any python-can bus, encoded and decoded by the ``dronecan`` package.

python-can's ``BusABC`` is the transport abstraction here: ``virtual`` inside one process,
``remote`` (python-can-remote, ``ws://127.0.0.1:54701/``) between processes, or real hardware.
We use dronecan's transfer layer (``Transfer.to_frames`` / ``from_frames`` and its
``TransferManager`` for multi-frame reassembly) rather than a ``dronecan.node.Node``, so that the
caller's loop keeps control of timing and one bus can be shared.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import dronecan
from dronecan.transport import Frame, Transfer, TransferManager

log = logging.getLogger(__name__)

RAW_COMMAND_MIN = -8192
RAW_COMMAND_MAX = 8191
RAW_COMMAND_DTID = 1030  # uavcan.equipment.esc.RawCommand's default data type id
RAW_COMMAND_PRIORITY = 8

# DroneCAN requires NodeStatus at least once a second: half that leaves room for a slow loop
NODE_STATUS_PERIOD = 0.5
ARMING_STATUS_PERIOD = 0.5  # s between uavcan.equipment.safety.ArmingStatus broadcasts

# uavcan.protocol.NodeStatus health / mode values
HEALTH_OK, HEALTH_WARNING, HEALTH_ERROR, HEALTH_CRITICAL = 0, 1, 2, 3
MODE_OPERATIONAL, MODE_INITIALIZATION, MODE_MAINTENANCE = 0, 1, 2


@dataclass
class CanCounters:
    tx_frames: int = 0
    tx_failed: int = 0
    rx_transfers: int = 0
    rx_errors: int = 0
    reconnects: int = 0
    service_requests: int = 0  # GetNodeInfo / param.GetSet requests to this node, answered


def raw_command_payload(cmd: list[int]) -> bytes:
    """RawCommand's payload (``int14[<=20] cmd``, its last field: no length prefix), the bytes
    dronecan's encoder gives, without its bit strings (about 1/40 of its cost, per command):
    each value in 14-bit two's complement as DSDL orders it (low 8 bits, then the high 6),
    all of them packed most significant bit first, zero-padded to whole bytes."""
    acc, nbits = 0, 0
    for c in cmd:
        v = c & 0x3FFF
        acc = (acc << 14) | ((v & 0xFF) << 6) | (v >> 8)
        nbits += 14
    pad = -nbits % 8
    return (acc << pad).to_bytes((nbits + pad) // 8, "big")


def open_bus(interface: str, channel: str, **kwargs) -> can.BusABC:
    """Open a python-can bus; ConnectionError names the interface/channel on failure.

    ``remote`` (python-can-remote) opens :class:`.can_bus.RemoteBus`, the same bus with the
    ``flush_tx_buffer`` that stock DroneCAN tools call."""
    try:
        if interface in ("remote", "dobcbf-remote"):
            from .can_bus import open_remote

            bus = open_remote(channel, **kwargs)
        else:
            bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except Exception as exc:  # python-can raises backend-specific types
        raise ConnectionError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
    sock = getattr(bus, "socket", None)  # python-can-remote's websocket
    if isinstance(sock, socket.socket) and sock.family in (socket.AF_INET, socket.AF_INET6):
        # one small frame per command: Nagle + delayed ACK would hold each one for up to 40 ms
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return bus


class DroneCanLink:
    """Send and receive DroneCAN broadcasts as one node, reopening the bus after failures.

    ``open_wait`` None: the bus is opened in the caller, blocking as long as the factory does.
    A number: it is opened beside the caller's loop, in a thread, and the constructor waits at
    most that long for the first open. A real-time loop needs that: python-can-remote connects
    without a timeout, so a server that accepts the connection and never answers (hung, or
    dying) held the bridge's loop, failsafes and exit on a signal for as long as it stayed so.
    """

    def __init__(
        self,
        bus_factory: Callable[[], can.BusABC],
        node_id: int,
        retry_period: float = 0.5,
        open_wait: float | None = None,
    ):
        if not 1 <= node_id <= 127:
            raise ValueError(f"DroneCAN node id {node_id} is outside 1..127")
        self.node_id = node_id
        self.retry_period = retry_period
        self.counters = CanCounters()
        self._factory = bus_factory
        self._bus: can.BusABC | None = None
        self._next_try = 0.0
        self._background = open_wait is not None
        self._opener: threading.Thread | None = None  # an open under way beside the loop
        self._opened: tuple | None = None  # its outcome: (bus, None) or (None, exception)
        self._lock = threading.Lock()  # hands the opened bus over; close() vs a late open
        self._closed = False
        self._transfer_ids: dict[int, int] = {}
        self._manager = TransferManager()
        self._start = time.monotonic()
        # answers service requests addressed to this node (GetNodeInfo, param.GetSet): a
        # .dronecan_node.NodeServices, or None (requests are then returned like messages)
        self.services = None
        self.reopen()
        if self._opener is not None:
            self._opener.join(open_wait)
            self.reopen()

    @property
    def connected(self) -> bool:
        return self._bus is not None

    def fileno(self) -> int:
        """Descriptor to wait on, or -1 (bus down, or a backend without one, e.g. virtual)."""
        if self._bus is None:
            return -1
        try:
            return int(self._bus.fileno())
        except (NotImplementedError, AttributeError, OSError, ValueError):
            return -1

    def reopen(self) -> bool:
        """True when the bus is open; otherwise try again (at most every ``retry_period``)."""
        if self._bus is not None:
            return True
        if self._closed:
            return False
        if self._opener is not None:
            if self._opener.is_alive():
                return False
            self._opener = None
            with self._lock:
                bus, exc = self._opened
                self._opened = None
            return self._opened_bus(bus, exc)
        if time.monotonic() < self._next_try:
            return False
        if self._background:
            self._opener = threading.Thread(target=self._open, daemon=True, name="can-open")
            self._opener.start()
            return False
        try:
            bus, exc = self._factory(), None
        except Exception as e:
            bus, exc = None, e
        return self._opened_bus(bus, exc)

    def _open(self) -> None:
        """The opener thread: its outcome for the loop, or the bus closed if close() came first."""
        try:
            bus, exc = self._factory(), None
        except Exception as e:
            bus, exc = None, e
        with self._lock:
            if self._closed:
                _shutdown_quietly(bus)
            else:
                self._opened = (bus, exc)

    def _opened_bus(self, bus, exc) -> bool:
        if bus is None:
            log.debug("CAN open failed: %s", exc)
            self._next_try = time.monotonic() + self.retry_period
            return False
        self._bus = bus
        self.counters.reconnects += 1
        return True

    def _drop(self, exc: Exception) -> None:
        log.warning("CAN bus lost (%s); reconnecting", exc)
        bus, self._bus = self._bus, None
        self._next_try = time.monotonic() + self.retry_period
        _shutdown_quietly(bus)

    def broadcast(self, payload, priority: int = 16) -> bool:
        """Send one DroneCAN message; False when the bus is down (nothing queued for later)."""
        dtid = dronecan.get_dronecan_data_type(payload).default_dtid
        transfer = Transfer(
            transfer_id=self._next_transfer_id(dtid),
            source_node_id=self.node_id,
            payload=payload,
            transfer_priority=priority,
        )
        return self._send(transfer)

    def _next_transfer_id(self, dtid: int) -> int:
        tid = self._transfer_ids.get(dtid, 0)
        self._transfer_ids[dtid] = (tid + 1) & 0x1F
        return tid

    def respond(self, request: Transfer, response) -> bool:
        """Answer a service request: same transfer id and priority, back to its sender."""
        transfer = Transfer(
            transfer_id=request.transfer_id,
            source_node_id=self.node_id,
            dest_node_id=request.source_node_id,
            payload=response,
            transfer_priority=request.transfer_priority,
            service_not_message=True,
            request_not_response=False,
        )
        return self._send(transfer)

    def _send(self, transfer: Transfer) -> bool:
        return self._send_frames(lambda: [(f.message_id, f.bytes) for f in transfer.to_frames()])

    def _send_frames(self, frames: Callable[[], list[tuple[int, bytes]]]) -> bool:
        """Write ``frames()`` (CAN id, data) to the bus; any failure drops the bus (reopened
        later) and returns False."""
        if self._bus is None and not self.reopen():
            self.counters.tx_failed += 1
            return False
        try:
            for arbitration_id, data in frames():
                self._bus.send(
                    can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=True)
                )
                self.counters.tx_frames += 1
        except Exception as exc:
            self.counters.tx_failed += 1
            self._drop(exc)
            return False
        return True

    def receive(self, max_frames: int = 256) -> list[Transfer]:
        """Return the transfers completed by frames readable now (never blocks)."""
        if self._bus is None and not self.reopen():
            return []
        done: list[Transfer] = []
        for _ in range(max_frames):
            try:
                msg = self._bus.recv(timeout=0)
            except Exception as exc:
                self._drop(exc)
                break
            if msg is None:
                break
            if not msg.is_extended_id or msg.is_error_frame or not msg.data:
                continue
            frames = self._manager.receive_frame(Frame(msg.arbitration_id, msg.data))
            if not frames:
                continue
            t = Transfer()
            try:
                t.from_frames(frames)
            except Exception:  # bad CRC, toggle or unknown type: count, keep going
                self.counters.rx_errors += 1
                continue
            self.counters.rx_transfers += 1
            if t.service_not_message:
                if t.dest_node_id != self.node_id:
                    continue  # another node's request or response
                if self.services is not None and self.services.handle(self, t):
                    self.counters.service_requests += 1
                    continue
            done.append(t)
        return done

    # --------------------------------------------------------- typed helpers
    def send_raw_command(self, cmd: list[int]) -> bool:
        for c in cmd:
            if not RAW_COMMAND_MIN <= c <= RAW_COMMAND_MAX:
                raise ValueError(f"RawCommand value {c} outside [-8192, 8191]")
        if not 1 <= len(cmd) <= 4:  # more than 7 bytes: a multi-frame transfer, dronecan's job
            payload = dronecan.uavcan.equipment.esc.RawCommand(cmd=list(cmd))
            return self.broadcast(payload, priority=RAW_COMMAND_PRIORITY)
        # one frame: payload + tail byte (start and end of transfer, toggle 0, transfer id)
        tail = 0xC0 | self._next_transfer_id(RAW_COMMAND_DTID)
        data = raw_command_payload(cmd) + bytes([tail])
        can_id = (RAW_COMMAND_PRIORITY << 24) | (RAW_COMMAND_DTID << 8) | self.node_id
        return self._send_frames(lambda: [(can_id, data)])

    def node_status_message(self, health: int = HEALTH_OK, mode: int = MODE_OPERATIONAL):
        return dronecan.uavcan.protocol.NodeStatus(
            uptime_sec=int(time.monotonic() - self._start),
            health=health,
            mode=mode,
            sub_mode=0,
            vendor_specific_status_code=0,
        )

    def send_node_status(self, health: int = HEALTH_OK, mode: int = MODE_OPERATIONAL) -> bool:
        return self.broadcast(self.node_status_message(health, mode), priority=24)

    def send_arming_status(self, armed: bool) -> bool:
        """uavcan.equipment.safety.ArmingStatus: ESCs that honour it spin only while armed."""
        status = dronecan.uavcan.equipment.safety.ArmingStatus()
        status.status = status.STATUS_FULLY_ARMED if armed else status.STATUS_DISARMED
        return self.broadcast(status, priority=20)

    def send_esc_status(self, index: int, rpm: int, power_pct: int, error_count: int = 0) -> bool:
        msg = dronecan.uavcan.equipment.esc.Status(
            error_count=error_count,
            voltage=12.0,
            current=0.0,
            temperature=300.0,
            rpm=int(rpm),
            power_rating_pct=int(max(0, min(127, power_pct))),
            esc_index=index,
        )
        return self.broadcast(msg, priority=20)

    def close(self) -> None:
        """Shut the bus down; an open still under way shuts its bus down when it ends."""
        with self._lock:
            self._closed = True
            pending, self._opened = self._opened, None
        bus, self._bus = self._bus, None
        _shutdown_quietly(bus)
        if pending is not None:
            _shutdown_quietly(pending[0])


def _shutdown_quietly(bus) -> None:
    """Shut a bus down whose peer may already be gone (python-can-remote raises then)."""
    if bus is None:
        return
    try:
        bus.shutdown()
    except Exception:
        bus._is_shutdown = True  # nothing left to release; silences BusABC.__del__


def type_name(transfer: Transfer) -> str:
    return dronecan.get_dronecan_data_type(transfer.payload).full_name
