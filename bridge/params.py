"""The bridge's MAVLink parameters: its tunables by name, and which of them a PARAM_SET may change.

Each parameter is a float view of one config key (``section.key``) with its allowed range.
``params.writable`` in the config lists the names a PARAM_SET may change; every other one is
answered read-only (the reply carries the unchanged value). Safety-critical ones (timeouts,
latency, the failsafe) are read-only unless the config says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    name: str  # at most 16 characters (MAVLink param_id)
    key: str  # "section.key" in BridgeConfig
    lo: float
    hi: float
    integer: bool = False
    safety: bool = False  # changing it changes what reaches the actuators


PARAMS: tuple[Param, ...] = (
    Param("UP_TIMEOUT", "upstream.timeout", 0.01, 10.0, safety=True),
    Param("STATE_TIMEOUT", "state.timeout", 0.005, 10.0, safety=True),
    Param("FS_PERIOD", "failsafe.period", 0.0, 1.0, safety=True),
    Param("FS_FILTER", "failsafe.filter_safe_command", 0, 1, integer=True, safety=True),
    Param("ENG_LATENCY", "engine.latency", 0.0, 1.0, safety=True),
    Param("TELEM_RATE", "telemetry.rate_hz", 0.1, 100.0),
    Param("HB_RATE", "bridge.heartbeat_hz", 0.2, 10.0),
    Param("LIM_UNK_RATE", "limits.unknown_rate_hz", 0.0, 10000.0),
    Param("LIM_UNK_BURST", "limits.unknown_burst", 1, 10000, integer=True),
    Param("LIM_TRUST_RATE", "limits.trusted_rate_hz", 0.0, 100000.0),
    Param("THR_MDL_FAC", "downstream.thrust_quadratic", 0.0, 1.0, safety=True),
    Param("THR_IDLE", "downstream.idle_throttle", 0.0, 0.49, safety=True),
    Param("SYSID", "bridge.system_id", 1, 255, integer=True, safety=True),
    Param("COMPID", "bridge.component_id", 1, 255, integer=True, safety=True),
)
BY_NAME = {p.name: p for p in PARAMS}
DEFAULT_WRITABLE = ["TELEM_RATE", "HB_RATE", "LIM_UNK_RATE", "LIM_UNK_BURST", "LIM_TRUST_RATE"]
ALWAYS_READ_ONLY = {"SYSID", "COMPID"}  # a running link cannot change its own ids


def check_writable(names) -> list[str]:
    """Validate ``params.writable``; ValueError naming the unknown entry."""
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"params.writable: expected a list of parameter names, got {names!r}")
    for n in names:
        if n not in BY_NAME:
            raise ValueError(
                f"params.writable: unknown parameter {n!r}; known: {', '.join(BY_NAME)}"
            )
        if n in ALWAYS_READ_ONLY:
            raise ValueError(f"params.writable: {n} cannot be changed at run time")
    return list(names)


class ParamTable:
    """Reads and writes the parameters on a live config."""

    def __init__(self, cfg, live: dict | None = None):
        self.cfg = cfg
        self.writable = set(cfg.params.writable)
        # name -> callable giving the value in force where the config holds a word ("auto")
        self.live = dict(live or {})

    def _section(self, p: Param):
        section, key = p.key.split(".")
        return getattr(self.cfg, section), key

    def get(self, name: str) -> float:
        p = BY_NAME[name]
        section, key = self._section(p)
        value = getattr(section, key)
        if isinstance(value, str) and name in self.live:
            return float(self.live[name]())
        return float(value)

    def set(self, name: str, value: float) -> str | None:
        """Apply a PARAM_SET; the reason it was refused, or None when it was applied."""
        p = BY_NAME.get(name)
        if p is None:
            return f"unknown parameter {name}"
        if name not in self.writable:
            return f"{name} is read-only"
        if not math.isfinite(value) or not p.lo <= value <= p.hi:
            return f"{name}: {value:g} outside [{p.lo:g}, {p.hi:g}]"
        section, key = self._section(p)
        old = getattr(section, key)
        if isinstance(old, bool):
            setattr(section, key, bool(round(value)))
        elif isinstance(old, int) or p.integer:
            setattr(section, key, int(round(value)))
        else:
            setattr(section, key, float(value))
        return None

    def index(self, name: str) -> int:
        return [p.name for p in PARAMS].index(name)
