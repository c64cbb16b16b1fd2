"""The python-can-remote bus with what stock DroneCAN tools expect of a python-can bus.

``dronecan``'s python-can driver calls ``bus.flush_tx_buffer()`` after every frame it sends;
python-can-remote's ``RemoteBus`` does not implement it (python-can's default raises
``NotImplementedError``), so a stock ``dronecan.make_node`` node on a remote bus fails on its
first transmission. python-can-remote writes each frame to its websocket at once, so there is
never a queue to flush: here it is a no-op. The class is python-can interface ``dobcbf-remote``
(entry point in ``pyproject.toml``; :func:`register` does the same in a process whose installed
metadata predates it), e.g.::

    dronecan.make_node("ws://127.0.0.1:54701/", bustype="dobcbf-remote", bitrate=1000000,
                       node_id=100)

The bridge opens its own remote bus with this class too. Two more differences, so that no call
on it can hold its caller's loop without limit: socket reads and writes time out after
``IO_TIMEOUT`` (a server that stops reading fails the write, and the owner reopens the bus), and
``shutdown`` waits at most ``CLOSE_WAIT`` for the server to complete the close handshake
(python-can-remote's own waits until the server closes, for ever if it never does).
"""

from __future__ import annotations

import time

import can
from can_remote.client import RemoteBus as _RemoteBus
from can_remote.protocol import RemoteError
from can_remote.websocket import WebsocketClosed

INTERFACE = "dobcbf-remote"
IO_TIMEOUT = 0.5  # s a socket read or write may wait for the server
CLOSE_WAIT = 0.5  # s shutdown waits for the server's half of the close handshake


class RemoteBus(_RemoteBus):
    """python-can-remote's client bus, plus ``flush_tx_buffer`` (nothing is ever queued), with
    bounded socket waits and a bounded ``shutdown``."""

    def __init__(self, channel, **config):
        super().__init__(channel, **config)
        self.socket.settimeout(IO_TIMEOUT)  # python-can-remote selects before it reads

    def flush_tx_buffer(self) -> None:
        return None

    def shutdown(self) -> None:
        """Send the websocket CLOSE, read until the server's CLOSE or ``CLOSE_WAIT``, close."""
        if self._is_shutdown:
            return
        end = time.monotonic() + CLOSE_WAIT
        try:
            self.remote_protocol.close()
            while (left := end - time.monotonic()) > 0:
                try:
                    self.remote_protocol.recv(left)  # frames still in flight, then the CLOSE
                except RemoteError:
                    pass  # an error event from the server: its CLOSE may still follow
        except (WebsocketClosed, OSError):
            pass  # the handshake is done, or the server is gone: nothing left to wait for
        finally:
            self.socket.close()
            can.BusABC.shutdown(self)  # python-can's own bookkeeping (skips the unbounded wait)


def register() -> None:
    """Make ``dobcbf-remote`` a python-can interface in this process (what the entry point
    does when python-can starts); idempotent."""
    import can.interfaces
    import can.util

    can.interfaces.BACKENDS[INTERFACE] = (__name__, "RemoteBus")
    if INTERFACE not in can.util.VALID_INTERFACES:  # python-can checks names against this set
        valid = frozenset(can.util.VALID_INTERFACES | {INTERFACE})
        can.util.VALID_INTERFACES = valid
        can.interfaces.VALID_INTERFACES = valid


def open_remote(channel: str, **kwargs) -> can.BusABC:
    return RemoteBus(channel, **kwargs)
