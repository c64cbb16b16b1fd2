"""A DroneCAN node's own services: GetNodeInfo and param.GetSet (the bridge's node, the plant's).

Tools such as the DroneCAN GUI or a stock ``dronecan`` node ask every node they see on the bus
for its GetNodeInfo and its parameters; a node that does not answer looks dead. Parameters are
floats with a range; a read-only one (``set`` is None) answers a set request with its unchanged
value, as does a refused or out-of-range one (the protocol has no error reply).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass

import dronecan
from dronecan.transport import Transfer

GET_NODE_INFO = "uavcan.protocol.GetNodeInfo"
PARAM_GETSET = "uavcan.protocol.param.GetSet"
_param = dronecan.uavcan.protocol.param


@dataclass
class NodeParam:
    name: str  # at most 92 characters
    get: Callable[[], float]
    lo: float
    hi: float
    default: float
    integer: bool = False
    # None: read-only; else applies a value and returns why it refused, or None when applied
    set: Callable[[float], str | None] | None = None


class NodeServices:
    """Answers GetNodeInfo and param.GetSet requests addressed to one node."""

    def __init__(
        self,
        name: str,
        params: list[NodeParam],
        status: Callable[[], tuple[int, int]],
        version: tuple[int, int] = (0, 1),
    ):
        if not name or len(name) > 80:
            raise ValueError(f"DroneCAN node name {name!r} must have 1..80 characters")
        self.name = name
        self.params = list(params)
        self.status = status  # () -> (health, mode) for the NodeStatus in GetNodeInfo
        self.version = version
        # a stable 16-byte unique id from the name (no hardware id to read)
        self.unique_id = list(hashlib.sha256(name.encode()).digest()[:16])
        self.requests = 0
        self.refused_sets: list[str] = []

    def handle(self, link, transfer: Transfer) -> bool:
        """Answer ``transfer`` on ``link`` if it is a request we serve; True when it was."""
        if not (transfer.service_not_message and transfer.request_not_response):
            return False
        kind = dronecan.get_dronecan_data_type(transfer.payload).full_name
        if kind == GET_NODE_INFO:
            response = self._node_info(link)
        elif kind == PARAM_GETSET:
            response = self._getset(transfer.payload)
        else:
            return False  # a service this node does not offer: no reply, as the protocol says
        self.requests += 1
        link.respond(transfer, response)
        return True

    # ------------------------------------------------------------------ GetNodeInfo
    def _node_info(self, link):
        health, mode = self.status()
        r = dronecan.uavcan.protocol.GetNodeInfo.Response()
        r.status = link.node_status_message(health, mode)
        r.software_version.major, r.software_version.minor = self.version
        r.hardware_version.unique_id = self.unique_id
        r.name = self.name
        return r

    # ------------------------------------------------------------------ param.GetSet
    def _find(self, req) -> NodeParam | None:
        name = bytes(req.name).decode("ascii", "replace")
        if name:
            return next((p for p in self.params if p.name == name), None)
        return self.params[req.index] if 0 <= req.index < len(self.params) else None

    def _getset(self, req):
        r = _param.GetSet.Response()
        p = self._find(req)
        if p is None:
            return r  # empty name: "no such parameter"
        field = dronecan.get_active_union_field(req.value)
        if field != "empty":
            value = float(getattr(req.value, field)) if field != "string_value" else math.nan
            reason = self._set(p, value)
            if reason:
                self.refused_sets.append(reason)
        r.name = p.name
        r.value = self._value(p, p.get())
        r.default_value = self._value(p, p.default)
        r.min_value = self._numeric(p, p.lo)
        r.max_value = self._numeric(p, p.hi)
        return r

    @staticmethod
    def _set(p: NodeParam, value: float) -> str | None:
        if p.set is None:
            return f"{p.name} is read-only"
        if not (math.isfinite(value) and p.lo <= value <= p.hi):
            return f"{p.name}: {value:g} outside [{p.lo:g}, {p.hi:g}]"
        return p.set(value)

    @staticmethod
    def _value(p: NodeParam, v: float):
        if p.integer:
            return _param.Value(integer_value=int(round(v)))
        return _param.Value(real_value=float(v))

    @staticmethod
    def _numeric(p: NodeParam, v: float):
        if p.integer:
            return _param.NumericValue(integer_value=int(round(v)))
        return _param.NumericValue(real_value=float(v))
