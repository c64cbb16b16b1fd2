"""The filter FMU (built from ``fmu_src/``) as a bridge engine, loaded with fmpy (FMI 2.0).

One step at time t: set the inputs ``x.*`` and ``u_rl[*]``, read ``u_safe[*]`` and the
diagnostics, then ``doStep(t, dt)`` (the FMU's observer advances with the u_safe it returned:
the same timing convention as :class:`dobcbf.filter.DobCbfFilter`). ``reset`` re-initialises the
instance with ``dob.T`` set to the model's control period.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from . import wire

FMU_OF_MODEL = {"quadrotor2d": "DobCbfQuadrotor2D", "unicycle": "DobCbfUnicycle"}
# qp_status output of the filter FMU (fmu_src/src/qp.h), as DobCbfFilter names its statuses
STATUS = {0: "unchanged", 1: "solved", 2: "infeasible_relaxed", 3: "solver_failed", -1: "error"}


class FmuEngine:
    name = "fmu"

    def __init__(self, model, path: str | Path, config: str = "default"):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        path = Path(path)
        if not path.is_file():
            raise ValueError(f"engine.fmu_path: {str(path)!r} is not a file")
        md = read_model_description(str(path))
        self.kind = wire.model_kind(model)
        expected = FMU_OF_MODEL[self.kind]
        if not md.fmiVersion.startswith("2") or md.coSimulation is None:
            raise ValueError(f"{path.name}: the bridge loads FMI 2.0 co-simulation FMUs only")
        if md.coSimulation.modelIdentifier != expected:
            raise ValueError(
                f"{path.name} is {md.coSimulation.modelIdentifier}; {self.kind} needs {expected}"
            )
        self.model = model
        self.dt = float(model.dt)
        v = {var.name: var.valueReference for var in md.modelVariables}
        self.vr_x = [v[f"x.{s}"] for s in model.state_names]
        self.vr_in = self.vr_x + [v[f"u_rl[{i + 1}]"] for i in range(model.m)]
        # the configuration's barriers (as DobCbfFilter.for_model builds them): one per obstacle
        # for the unicycle; the keep-in disc for the quadrotor, plus the braking certificate in
        # its robust configuration (the default); the FMU's further h outputs are unused
        if self.kind == "unicycle":
            n_h = len(model.obstacles)
        else:
            n_h = 2 if config in ("default", "robust") else 1
        if f"h[{n_h}]" not in v:
            raise ValueError(f"{path.name} has fewer than the model's {n_h} barrier outputs")
        self.vr_out = (
            [v[f"u_safe[{i + 1}]"] for i in range(model.m)]
            + [v[f"d_hat.{s}"] for s in model.state_names]
            + [v[f"h[{i + 1}]"] for i in range(n_h)]
            + [v["slack"], v["bound"]]
        )
        self.n_h = n_h
        self.vr_intervened = v["intervened"]
        self.vr_status = v["qp_status"]
        self.vr_T = v["dob.T"]
        # "config" is an enumeration parameter (paper / nominal / robust); "default" keeps its start
        self.config_value = None
        if config != "default":
            var = next((x for x in md.modelVariables if x.name == "config"), None)
            items = {i.name: int(i.value) for i in var.declaredType.items} if var else {}
            if config not in items:
                raise ValueError(
                    f"{path.name} has no configuration {config!r}; it offers {sorted(items)}"
                )
            self.vr_config, self.config_value = var.valueReference, items[config]
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="dobcbf-bridge",
        )
        self.fmu.instantiate()
        self._initialized = False
        self.t = 0.0

    def reset(self, x0, u_applied=None) -> None:  # the FMU has no actuator-state input yet
        x0 = np.asarray(x0, float)
        if x0.shape != (self.model.n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {self.model.n} finite numbers, got {x0.tolist()}")
        if self._initialized:
            self.fmu.reset()
        self.fmu.setupExperiment(startTime=0.0)
        if self.config_value is not None:
            self.fmu.setInteger([self.vr_config], [self.config_value])
        self.fmu.setReal([self.vr_T], [self.dt])
        self.fmu.setReal(self.vr_x, x0.tolist())
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self._initialized = True
        self.t = 0.0

    def step(self, x, u_rl):
        if not self._initialized:
            raise RuntimeError("FmuEngine.step called before reset(x0)")
        x = np.asarray(x, float)
        u_rl = np.asarray(u_rl, float)
        if x.shape != (self.model.n,) or u_rl.shape != (self.model.m,):
            raise ValueError(f"x must have shape ({self.model.n},), u_rl ({self.model.m},)")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u_rl))):
            raise ValueError(f"non-finite input: x={x.tolist()}, u_rl={u_rl.tolist()}")
        t0 = time.perf_counter()
        try:
            self.fmu.setReal(self.vr_in, x.tolist() + u_rl.tolist())
            out = self.fmu.getReal(self.vr_out)
            intervened = bool(self.fmu.getBoolean([self.vr_intervened])[0])
            code = int(self.fmu.getInteger([self.vr_status])[0])
            self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=self.dt)
        except Exception as exc:  # fmpy raises on an fmi2Error status
            raise RuntimeError(f"filter FMU call failed: {exc}") from exc
        self.t += self.dt
        m, n = self.model.m, self.model.n
        u = np.asarray(out[:m], float)
        if code == -1 or not np.all(np.isfinite(u)):
            raise RuntimeError(f"filter FMU reported an error (qp_status {code})")
        info = {
            "h": np.asarray(out[m + n : m + n + self.n_h], float),
            "d_hat": np.asarray(out[m : m + n], float),
            "slack": float(out[m + n + self.n_h]),
            "bound": float(out[m + n + self.n_h + 1]),
            "intervened": intervened,
            "status": STATUS.get(code, f"code {code}"),
            "solve_us": (time.perf_counter() - t0) * 1e6,
        }
        if math.isnan(info["slack"]):
            info["slack"] = 0.0
        return u, info

    def close(self) -> None:
        if self._initialized:
            self.fmu.terminate()
        self.fmu.freeInstance()
