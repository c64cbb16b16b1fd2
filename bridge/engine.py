"""Filter engines the bridge can run: one tiny interface, chosen by ``engine.kind``.

An engine has ``reset(x0, u_applied=None)`` and ``step(x, u_rl) -> (u_safe, info)`` with the
info keys of :class:`dobcbf.filter.DobCbfFilter` (``h``, ``d_hat``, ``slack``, ``status``,
``intervened``, ``solve_us``), and ``latency``: the window ``(latency_min, latency)`` in seconds
its certificate covers (``(0, 0)``: the ideal loop, the command acts at once). The bridge never
does filter math itself: ``core`` wraps the compiled core through its binding
(:mod:`dobcbf.core`; the reference where the core lacks a configuration, ``filter.backend``
says which), ``python`` the numpy reference implementation, ``fmu`` the C filter FMU (both
cross-checked against the reference by their tests).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

import numpy as np


class PythonEngine:
    """The Python reference filter, :meth:`dobcbf.filter.DobCbfFilter.for_model`."""

    name = "python"
    backend = "python"  # for_model's backend

    def __init__(self, model, config: str = "default", **params):
        from dobcbf.filter import DobCbfFilter

        self.config = config
        core_config = None if config == "default" else config  # None: the core's own choice
        self.filter = DobCbfFilter.for_model(
            model, config=core_config, backend=self.backend, **params
        )
        self.latency = (
            float(getattr(self.filter, "latency_min", 0.0)),
            float(getattr(self.filter, "latency", 0.0)),
        )
        # the robust quadrotor filter is told what the actuators hold when it restarts
        self._reset_takes_u = "u_applied" in inspect.signature(self.filter.reset).parameters

    def reset(self, x0, u_applied=None) -> None:
        if u_applied is not None and self._reset_takes_u:
            self.filter.reset(np.asarray(x0, float), u_applied=np.asarray(u_applied, float))
        else:
            self.filter.reset(np.asarray(x0, float))

    def step(self, x, u_rl):
        return self.filter.step(np.asarray(x, float), np.asarray(u_rl, float))


class CoreEngine(PythonEngine):
    """The compiled core through :mod:`dobcbf.core` (``DobCbfFilter.for_model(backend="c")``)."""

    name = "core"
    backend = "c"


def _python(model, cfg, latency: float, latency_min: float, engine=PythonEngine) -> PythonEngine:
    opts = dict(cfg.engine.options)
    if not latency:
        return engine(model, config=cfg.engine.config, **opts)
    try:  # only filters with a latency model take it; the bridge does no latency math
        return engine(
            model, config=cfg.engine.config, latency=latency, latency_min=latency_min, **opts
        )
    except TypeError as exc:
        raise LatencyUnsupported(
            f"engine.latency: the {cfg.model} filter ({cfg.engine.config}) has no latency model "
            f"({exc}); set engine.latency = 0"
        ) from None
    except ValueError as exc:
        if "latency" in str(exc) or "unknown" in str(exc):
            raise LatencyUnsupported(f"engine.latency = {latency:g} s: {exc}") from None
        raise


def _fmu(model, cfg, latency: float, latency_min: float):
    from .fmu_engine import FmuEngine

    if latency:
        raise LatencyUnsupported(
            "engine.latency: the fmu engine does not take a latency yet; set engine.latency = 0"
        )
    if cfg.engine.options:
        raise ValueError("engine.options: only the python engine takes filter options")
    eng = FmuEngine(model, cfg.engine.fmu_path, config=cfg.engine.config)
    eng.latency = (0.0, 0.0)
    return eng


class LatencyUnsupported(ValueError):
    """The engine cannot model the requested latency (``engine.latency = "auto"`` then runs
    the ideal loop and says so)."""


def _core(model, cfg, latency: float, latency_min: float) -> CoreEngine:
    return _python(model, cfg, latency, latency_min, engine=CoreEngine)


# engine.kind -> factory(model, BridgeConfig, latency, latency_min)
ENGINES: dict[str, Callable] = {"core": _core, "python": _python, "fmu": _fmu}


def make_engine(model, cfg, latency: float = 0.0, latency_min: float = 0.0):
    try:
        factory = ENGINES[cfg.engine.kind]
    except KeyError:
        raise ValueError(
            f"engine.kind: {cfg.engine.kind!r} is not available; choose one of {sorted(ENGINES)}"
        ) from None
    return factory(model, cfg, latency, latency_min)
