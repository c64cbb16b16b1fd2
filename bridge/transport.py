"""Byte transports behind one small interface, chosen by an address string.

Addresses follow pymavlink's ``mavutil`` spelling so users can paste what they know:

- ``udpin:HOST:PORT``  bind and listen; replies go to every peer that sent a valid frame within
  ``peer_timeout`` (the owner confirms peers with ``accept_peer``)
- ``udpout:HOST:PORT`` send to a fixed peer (and receive its replies on the same socket); with a
  ``bind`` address it is PX4's vehicle side of an onboard link (binds 14580, sends to 14540)
- ``tcp:HOST:PORT``    connect as a client; reconnects by itself after a drop
- ``tcpin:HOST:PORT``  listen for one client at a time; a new client replaces the old one

Every backend is non-blocking and exposes ``fileno()`` so one ``selectors`` loop serves them all.
New backends register themselves in ``BACKENDS`` (the python-can ``BusABC`` pattern).
"""

from __future__ import annotations

import abc
import socket
import time
from dataclasses import dataclass

# Largest datagram we accept; a MAVLink 2 frame is at most 280 bytes, several may share one.
_MAX_DATAGRAM = 65535


@dataclass(frozen=True)
class Address:
    scheme: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_address(text: str) -> Address:
    """Parse ``scheme:host:port``; raise ValueError naming what is wrong."""
    parts = str(text).split(":")
    if len(parts) != 3:
        raise ValueError(
            f"address {text!r} must look like SCHEME:HOST:PORT, e.g. udpin:127.0.0.1:14540"
        )
    scheme, host, port_text = parts
    if scheme not in BACKENDS:
        raise ValueError(
            f"address {text!r}: unknown scheme {scheme!r}; choose one of {sorted(BACKENDS)}"
        )
    if not host:
        raise ValueError(f"address {text!r}: empty host")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"address {text!r}: port {port_text!r} is not an integer") from None
    if not 0 < port < 65536:
        raise ValueError(f"address {text!r}: port {port} is outside 1..65535")
    return Address(scheme, host, port)


class _StreamWriter:
    """Output buffer for a non-blocking stream socket: frames are never cut in half."""

    def __init__(self, limit: int = 1 << 20):
        self.limit = limit
        self.pending = bytearray()

    def write(self, sock: socket.socket, data: bytes) -> bool:
        if len(self.pending) + len(data) > self.limit:
            return False  # peer not reading: drop whole frames rather than grow without bound
        self.pending += data
        return self.flush(sock)

    def flush(self, sock: socket.socket) -> bool:
        while self.pending:
            try:
                sent = sock.send(self.pending)
            except (BlockingIOError, InterruptedError):
                return True  # queued; flushed on the next poll
            del self.pending[:sent]
        return True


class Transport(abc.ABC):
    """A non-blocking byte pipe to one or more peers."""

    address: Address
    # True for message-oriented backends: every chunk from recv() holds whole frames only, so a
    # partial frame at its end is garbage and is not carried over into the next chunk
    datagram: bool = False

    @abc.abstractmethod
    def fileno(self) -> int:
        """Descriptor to wait on, or -1 while there is nothing to wait on (e.g. disconnected)."""

    @abc.abstractmethod
    def recv(self) -> list[bytes]:
        """Return the chunks readable now (possibly none); never blocks, never raises on a drop."""

    def recv_from(self) -> list[tuple[bytes, object]]:
        """Like :meth:`recv`, each chunk with a token naming its sender for :meth:`accept_peer`
        (None on backends with a single peer)."""
        return [(chunk, None) for chunk in self.recv()]

    def accept_peer(self, peer) -> None:  # noqa: B027 - only multi-peer backends need it
        """Make ``peer`` (a token from :meth:`recv_from`) a recipient of what we send; called
        once the owner has found a valid frame in what it sent."""

    @abc.abstractmethod
    def send(self, data: bytes) -> bool:
        """Send to the peer(s); return False when nobody could be reached (counted by callers)."""

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """True when a send can reach at least one peer."""

    def poll(self) -> None:  # noqa: B027 - optional hook, most backends need nothing
        """Periodic housekeeping (reconnects, accepts); called by the owner's loop."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the socket(s)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.address})"


class UdpInTransport(Transport):
    """Bound UDP socket; remembers who talks to it and answers all of them."""

    datagram = True

    def __init__(self, address: Address, peer_timeout: float = 5.0):
        self.address = address
        self.peer_timeout = peer_timeout
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((address.host, address.port))
        self._sock.setblocking(False)
        self._peers: dict[tuple[str, int], float] = {}

    @property
    def peers(self) -> list[tuple[str, int]]:
        now = time.monotonic()
        return [p for p, seen in self._peers.items() if now - seen <= self.peer_timeout]

    def fileno(self) -> int:
        return self._sock.fileno()

    def recv(self) -> list[bytes]:
        """Chunks from anyone; the senders are not made recipients (see :meth:`recv_from`)."""
        return [data for data, _ in self.recv_from()]

    def recv_from(self) -> list[tuple[bytes, object]]:
        chunks = []
        while True:
            try:
                data, peer = self._sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later recv
                continue
            chunks.append((data, peer))
        return chunks

    def accept_peer(self, peer) -> None:
        # a sender becomes a recipient only on its owner's word (a valid, verified frame): any
        # datagram would otherwise earn its source the whole outgoing stream (amplification)
        if peer is not None:
            self._peers[peer] = time.monotonic()

    def send(self, data: bytes) -> bool:
        sent = False
        for peer in self.peers:
            try:
                self._sock.sendto(data, peer)
                sent = True
            except OSError:
                pass
        return sent

    @property
    def connected(self) -> bool:
        return bool(self.peers)

    def close(self) -> None:
        self._sock.close()


class UdpOutTransport(Transport):
    """UDP socket aimed at one fixed peer, optionally bound to a fixed local port.

    With ``bind`` this is PX4's onboard link (``mavlink start -u 14580 -o 14540``): the vehicle
    binds its own port and streams to where the offboard client listens, before it has heard
    anything. Peers that send valid frames to the bound port are answered too (accept_peer)."""

    datagram = True

    def __init__(
        self, address: Address, bind: tuple[str, int] | None = None, peer_timeout: float = 5.0
    ):
        self.address = address
        self.peer_timeout = peer_timeout
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if bind is not None:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind(bind)
        self._sock.setblocking(False)
        self._peer = (address.host, address.port)
        self._extra: dict[tuple[str, int], float] = {}

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def fileno(self) -> int:
        return self._sock.fileno()

    def recv(self) -> list[bytes]:
        return [data for data, _ in self.recv_from()]

    def recv_from(self) -> list[tuple[bytes, object]]:
        chunks = []
        while True:
            try:
                data, peer = self._sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # nobody listening on the peer port yet: not an error for UDP
                break
            chunks.append((data, peer))
        return chunks

    def accept_peer(self, peer) -> None:
        if peer is not None and peer != self._peer:
            self._extra[peer] = time.monotonic()

    def send(self, data: bytes) -> bool:
        ok = False
        now = time.monotonic()
        for peer in [self._peer] + [
            p for p, t in self._extra.items() if now - t <= self.peer_timeout
        ]:
            try:
                self._sock.sendto(data, peer)
                ok = True
            except OSError:
                pass
        return ok

    @property
    def connected(self) -> bool:
        return True

    def close(self) -> None:
        self._sock.close()


class TcpClientTransport(Transport):
    """TCP client that reconnects after a drop, with a retry period, without raising."""

    def __init__(self, address: Address, retry_period: float = 0.2):
        self.address = address
        self.retry_period = retry_period
        self._sock: socket.socket | None = None
        self._next_try = 0.0
        self._writer = _StreamWriter()
        self.connects = 0
        self.drops = 0
        self.poll()

    def _drop(self) -> None:
        self._writer.pending.clear()
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            self.drops += 1
        self._next_try = time.monotonic() + self.retry_period

    def poll(self) -> None:
        if self._sock is not None:
            self._flush()
            return
        if time.monotonic() < self._next_try:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(0.05)
        try:
            sock.connect((self.address.host, self.address.port))
        except OSError:
            sock.close()
            self._next_try = time.monotonic() + self.retry_period
            return
        sock.setblocking(False)
        self._sock = sock
        self.connects += 1

    def fileno(self) -> int:
        return self._sock.fileno() if self._sock is not None else -1

    def recv(self) -> list[bytes]:
        if self._sock is None:
            return []
        chunks, closed = _drain_stream(self._sock)
        if closed:
            self._drop()
        return chunks

    def send(self, data: bytes) -> bool:
        if self._sock is None:
            self.poll()
            if self._sock is None:
                return False
        try:
            return self._writer.write(self._sock, data)
        except OSError:
            self._drop()
            return False

    def _flush(self) -> None:
        try:
            self._writer.flush(self._sock)
        except OSError:
            self._drop()

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class TcpServerTransport(Transport):
    """TCP listener serving one client at a time (the simulator-port style link)."""

    def __init__(self, address: Address):
        self.address = address
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((address.host, address.port))
        self._listener.listen(4)
        self._listener.setblocking(False)
        self._client: socket.socket | None = None
        self._writer = _StreamWriter()
        self.accepts = 0

    def _close_client(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self._writer.pending.clear()

    def poll(self) -> None:
        if self._client is not None:
            try:
                self._writer.flush(self._client)
            except OSError:
                self._close_client()
        while True:
            try:
                client, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client.setblocking(False)
            self._close_client()
            self._client = client
            self.accepts += 1

    def listener_fileno(self) -> int:
        return self._listener.fileno()

    def fileno(self) -> int:
        return self._client.fileno() if self._client is not None else -1

    def recv(self) -> list[bytes]:
        if self._client is None:
            return []
        chunks, closed = _drain_stream(self._client)
        if closed:
            self._close_client()
        return chunks

    def send(self, data: bytes) -> bool:
        if self._client is None:
            return False
        try:
            return self._writer.write(self._client, data)
        except OSError:
            self._close_client()
            return False

    @property
    def connected(self) -> bool:
        return self._client is not None

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        self._listener.close()


BACKENDS: dict[str, type[Transport]] = {
    "udpin": UdpInTransport,
    "udpout": UdpOutTransport,
    "tcp": TcpClientTransport,
    "tcpin": TcpServerTransport,
}


def parse_bind(text: str) -> tuple[str, int] | None:
    """``HOST:PORT`` of a local port to bind (``""``: an ephemeral one); ValueError otherwise."""
    if not text:
        return None
    host, sep, port_text = str(text).rpartition(":")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not sep or not host or not 0 <= port < 65536:
        raise ValueError(f"bind address {text!r} must look like HOST:PORT, e.g. 127.0.0.1:14580")
    return host, port


def open_transport(text: str, bind: str = "") -> Transport:
    """Open the backend named by the address's scheme (``bind``: local HOST:PORT of a udpout
    link); OSError names the address on failure."""
    address = parse_address(text)
    local = parse_bind(bind) if address.scheme == "udpout" else None  # others bind their own
    try:
        if local is not None:
            return UdpOutTransport(address, bind=local)
        return BACKENDS[address.scheme](address)
    except OSError as exc:
        where = f"{address} (bound to {bind})" if local is not None else str(address)
        raise OSError(exc.errno, f"cannot open {where}: {exc.strerror}") from exc


def _drain_stream(sock) -> tuple[list[bytes], bool]:
    """Everything a non-blocking stream socket has ready, and whether the peer closed it (an
    orderly close or a socket error both end the connection)."""
    chunks = []
    while True:
        try:
            data = sock.recv(_MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return chunks, False
        except OSError:
            return chunks, True
        if not data:
            return chunks, True
        chunks.append(data)
