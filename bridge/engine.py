"""Filter engines the bridge can run: one tiny interface, chosen by ``engine.kind``.

An engine has ``reset(x0)`` and ``step(x, u_rl) -> (u_safe, info)`` with the info keys of
:class:`dobcbf.filter.DobCbfFilter` (``h``, ``d_hat``, ``slack``, ``status``, ``intervened``,
``solve_us``). The bridge never does filter math itself: ``python`` wraps the reference
implementation, ``fmu`` the C filter FMU (cross-checked against it by the FMU tests).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class PythonEngine:
    """The Python reference filter, :meth:`dobcbf.filter.DobCbfFilter.for_model`."""

    name = "python"

    def __init__(self, model, config: str = "default", **params):
        from dobcbf.filter import DobCbfFilter

        self.config = config
        core_config = None if config == "default" else config  # None: the core's own choice
        self.filter = DobCbfFilter.for_model(model, config=core_config, **params)

    def reset(self, x0) -> None:
        self.filter.reset(np.asarray(x0, float))

    def step(self, x, u_rl):
        return self.filter.step(np.asarray(x, float), np.asarray(u_rl, float))


def _python(model, cfg) -> PythonEngine:
    if not cfg.engine.latency:
        return PythonEngine(model, config=cfg.engine.config)
    try:  # the filter takes a latency once it supports one; the bridge does no latency math
        return PythonEngine(model, config=cfg.engine.config, latency=cfg.engine.latency)
    except TypeError as exc:
        raise ValueError(
            f"engine.latency: the python engine does not take a latency yet ({exc}); set it to 0"
        ) from None


def _fmu(model, cfg):
    from .fmu_engine import FmuEngine

    if cfg.engine.latency:
        raise ValueError("engine.latency: the fmu engine does not take a latency yet; set it to 0")
    return FmuEngine(model, cfg.engine.fmu_path, config=cfg.engine.config)


# engine.kind -> factory(model, BridgeConfig)
ENGINES: dict[str, Callable] = {"python": _python, "fmu": _fmu}


def make_engine(model, cfg):
    try:
        factory = ENGINES[cfg.engine.kind]
    except KeyError:
        raise ValueError(
            f"engine.kind: {cfg.engine.kind!r} is not available; choose one of {sorted(ENGINES)}"
        ) from None
    return factory(model, cfg)
