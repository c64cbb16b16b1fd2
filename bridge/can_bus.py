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

The bridge opens its own remote bus with this class too.
"""

from __future__ import annotations

import can
from can_remote.client import RemoteBus as _RemoteBus

INTERFACE = "dobcbf-remote"


class RemoteBus(_RemoteBus):
    """python-can-remote's client bus, plus ``flush_tx_buffer`` (nothing is ever queued)."""

    def flush_tx_buffer(self) -> None:
        return None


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
