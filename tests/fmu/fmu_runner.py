"""A thin by-name interface over fmpy's FMI 2.0 / 3.0 co-simulation classes, so one test body
drives both versions. Log messages from the FMU are collected in ``messages``."""

from __future__ import annotations

import functools
from ctypes import byref
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy


@functools.cache
def unpacked(path: str) -> tuple[object, str]:
    """Model description and unzip directory of an FMU (extracted once per test session); an
    already extracted FMU directory is used in place."""
    if Path(path).is_dir():
        return read_model_description(path), path
    return read_model_description(path), extract(path)


class FmuInstance:
    """One instance of a co-simulation FMU (FMI 2.0 or 3.0)."""

    def __init__(self, path: Path, name: str = "instance", logging_on: bool = True):
        self.md, unzipdir = unpacked(str(path))
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []  # (status, category, message)
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        self.fmu = cls(
            guid=self.md.guid,
            unzipDirectory=unzipdir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        if self.fmi3:
            self.fmu.instantiate(loggingOn=logging_on, logMessage=self._log3)
        else:
            from fmpy import calloc, free

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(self._log2)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(cb))
            self._callbacks = cb  # keep alive
            self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)

    def _log2(self, env, instance, status, category, message):
        self.messages.append((int(status), category.decode(), message.decode()))

    def _log3(self, env, status, category, message):
        self.messages.append((int(status), category.decode(), message.decode()))

    def errors(self) -> list[str]:
        return [m for s, _, m in self.messages if s >= 3]

    # ---- life cycle ----
    def initialize(self, parameters: dict | None = None, start_time: float = 0.0) -> None:
        if not self.fmi3:
            self.fmu.setupExperiment(startTime=start_time)
        for name, value in (parameters or {}).items():
            self.set(name, value)
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=start_time)
        else:
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def reset(self) -> None:
        self.fmu.reset()

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()

    # ---- variables by name ----
    def vr(self, name: str) -> int:
        return self.vars[name].valueReference

    def type(self, name: str) -> str:
        return self.vars[name].type

    def set(self, name: str, value) -> None:
        vr, t = [self.vr(name)], self.type(name)
        f = self.fmu
        if t in ("Real", "Float64"):
            (f.setFloat64 if self.fmi3 else f.setReal)(vr, [float(value)])
        elif t in ("Integer", "Int32"):
            (f.setInt32 if self.fmi3 else f.setInteger)(vr, [int(value)])
        elif t == "Enumeration":
            (f.setInt64 if self.fmi3 else f.setInteger)(vr, [int(value)])
        elif t == "Boolean":
            f.setBoolean(vr, [bool(value)])
        else:
            raise TypeError(f"{name}: unsupported type {t}")

    def get(self, name: str) -> float:
        vr, t = [self.vr(name)], self.type(name)
        f = self.fmu
        if t in ("Real", "Float64"):
            return (f.getFloat64 if self.fmi3 else f.getReal)(vr)[0]
        if t in ("Integer", "Int32"):
            return float((f.getInt32 if self.fmi3 else f.getInteger)(vr)[0])
        if t == "Enumeration":
            return float((f.getInt64 if self.fmi3 else f.getInteger)(vr)[0])
        if t == "Boolean":
            return float(f.getBoolean(vr)[0])
        raise TypeError(f"{name}: unsupported type {t}")

    def get_many(self, names) -> list[float]:
        return [self.get(n) for n in names]
