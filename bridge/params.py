"""The bridge's MAVLink parameters: its own tunables and the filter's, and which a PARAM_SET may
change.

The bridge's own tunables (:data:`PARAMS`: failsafe timeouts, rate limits, latency, ...) are each a
float view of one config key (``section.key``) with its allowed range. The filter's parameters are
not listed here: they are the rows of the one parameter description
(``dobcbf/fmu_variables.csv``, :mod:`dobcbf.parameters`) that carry a MAVLink id, for the
running model's filter FMU, with that row's range; their values are read through
:func:`dobcbf.parameters.value` from the running engine's filter (its configuration, model and
``engine.options``), or from the reference's defaults where the engine has no Python filter (the
FMU engine) or runs another configuration than the row's. The full table of a bridge is
:func:`table_params`: the bridge's own first, then the filter's, in the description's order.

``params.writable`` in the config lists the names a PARAM_SET may change; every other one is
answered read-only (the reply carries the unchanged value). Safety-critical ones (timeouts,
latency, the failsafe) are read-only unless the config says otherwise. The filter's parameters
are always read-only: the certificate and the compiled core are built from them when the engine
starts (``engine.options`` sets those the filter takes as keywords, e.g. ``{alpha_rot =
120.0}``), and ``params.writable`` refuses them by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

from dobcbf import parameters


@dataclass(frozen=True)
class Param:
    name: str  # at most 16 characters (MAVLink param_id)
    key: str  # "section.key" in BridgeConfig
    lo: float
    hi: float
    integer: bool = False
    safety: bool = False  # changing it changes what reaches the actuators
    variable: str = ""  # a filter parameter: its variable in dobcbf/fmu_variables.csv

    @property
    def is_filter(self) -> bool:
        return bool(self.variable)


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


def filter_fmu(model) -> str:
    """The filter FMU of ``model`` in the parameter description (``DobCbfQuadrotor2D``)."""
    fmu = f"DobCbf{type(model).__name__}"
    if fmu not in parameters.INTERFACES:
        raise ValueError(f"no filter parameters are described for {type(model).__name__}")
    return fmu


@cache
def filter_params(fmu: str) -> tuple[Param, ...]:
    """The filter parameters of ``fmu`` the bridge shows: the described rows with a MAVLink id."""
    out = []
    for v in parameters.INTERFACES[fmu].variables:
        if v.mavlink is None:
            continue
        if v.mavlink in BY_NAME:
            raise ValueError(f"{fmu}.{v.name}: MAVLink id {v.mavlink} is a bridge parameter's")
        if not (math.isfinite(v.lo) and math.isfinite(v.hi)):
            raise ValueError(f"{fmu}.{v.name}: a MAVLink parameter needs a finite range")
        integer = v.kind != "real"
        out.append(Param(v.mavlink, "", v.lo, v.hi, integer, safety=True, variable=v.name))
    return tuple(out)


def table_params(model) -> tuple[Param, ...]:
    """Every parameter a bridge for ``model`` answers, in PARAM_VALUE index order."""
    return PARAMS + filter_params(filter_fmu(model))


@cache
def _filter_names() -> frozenset[str]:
    names = {v.mavlink for i in parameters.INTERFACES.values() for v in i.variables}
    return frozenset(names - {None})


def check_writable(names) -> list[str]:
    """Validate ``params.writable``; ValueError naming the unknown entry."""
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"params.writable: expected a list of parameter names, got {names!r}")
    for n in names:
        if n in _filter_names():
            raise ValueError(
                f"params.writable: {n} is a filter parameter (dobcbf/fmu_variables.csv): the "
                "engine is built from it at start, a PARAM_SET cannot change it"
            )
        if n not in BY_NAME:
            raise ValueError(
                f"params.writable: unknown parameter {n!r}; known: {', '.join(BY_NAME)}"
            )
        if n in ALWAYS_READ_ONLY:
            raise ValueError(f"params.writable: {n} cannot be changed at run time")
    return list(names)


def engine_references(model, engine) -> dict:
    """What the filter parameters' values are read from (:func:`dobcbf.parameters.references`):
    the running engine's Python filter under its configuration (the reference of a compiled
    one), the reference's defaults for the rest."""
    filt = getattr(engine, "filter", None)
    filt = getattr(filt, "reference", filt)  # the compiled core keeps the filter it was built from
    config = getattr(filt, "config", None)
    if config is None and filt is not None and getattr(filt, "observer", None) is not None:
        config = "paper"  # DobCbfFilter: the paper's configuration (nominal has no observer)
    filters = {config: filt} if config in ("robust", "paper") else {}
    return parameters.references(model, filters)


class ParamTable:
    """Reads and writes the parameters on a live config; ``model`` and ``engine`` (a callable
    giving the running engine) for the filter's parameters."""

    def __init__(self, cfg, live: dict | None = None, model=None, engine=None):
        self.cfg = cfg
        self.writable = set(cfg.params.writable)
        # name -> callable giving the value in force where the config holds a word ("auto")
        self.live = dict(live or {})
        self.model = model
        self.engine = engine or (lambda: None)
        self.params = PARAMS if model is None else table_params(model)
        self.by_name = {p.name: p for p in self.params}
        self.names = [p.name for p in self.params]
        self._refs: tuple[object, dict] | None = None  # (engine, its references)

    def _section(self, p: Param):
        section, key = p.key.split(".")
        return getattr(self.cfg, section), key

    def _filter_value(self, p: Param) -> float:
        engine = self.engine()
        if self._refs is None or self._refs[0] is not engine:  # built again with a new engine
            self._refs = (engine, engine_references(self.model, engine))
        var = parameters.INTERFACES[filter_fmu(self.model)][p.variable]
        return parameters.value(var, self._refs[1])

    def get(self, name: str) -> float:
        p = self.by_name[name]
        if p.is_filter:
            return self._filter_value(p)
        section, key = self._section(p)
        value = getattr(section, key)
        if isinstance(value, str) and name in self.live:
            return float(self.live[name]())
        return float(value)

    def set(self, name: str, value: float) -> str | None:
        """Apply a PARAM_SET; the reason it was refused, or None when it was applied."""
        p = self.by_name.get(name)
        if p is None:
            return f"unknown parameter {name}"
        if name not in self.writable or p.is_filter:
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
        return self.names.index(name)
