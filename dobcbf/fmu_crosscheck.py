"""FMI cross-check style artifacts for the built FMUs: ``<Model>_in.csv``, ``<Model>_ref.csv``
and ``<Model>_ref.opt`` next to each ``<Model>.fmu`` (``dobcbf fmu build``, ``dobcbf fmu
crosscheck``).

The inputs come from one closed loop per system, run through the FMUs themselves: a fixed
command profile (the "policy", chosen so the filter intervenes) -> filter FMU -> plant FMU, in
fmpy's documented order (the filter reads the plant's outputs of the same step). The filter's
``_in.csv`` is the measured state and the command it saw; the plant's is the ``u_safe`` it got.
Each ``_ref.csv`` is then fmpy's ``simulate_fmu`` of that FMU alone on its ``_in.csv`` with the
``_ref.opt`` settings (the DefaultExperiment: start 0, its stop time and step size), all outputs
recorded at every communication point. Files follow the cross-check rules' CSV format (quoted
names in line 1, time first, Booleans 0/1). Needs fmpy and numpy only.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numpy.lib.recfunctions import repack_fields

# filter FMU -> the plant it protects
PAIRS = {"DobCbfUnicycle": "Unicycle", "DobCbfQuadrotor2D": "Quadrotor2D"}
# Relative tolerance of the comparison (the _ref.opt RelTol): the C filter's agreement with the
# Python reference is 1e-6; a re-simulation on the same FMU agrees far closer than that.
REL_TOL = 1e-6
# Bumped when what this module writes changes, so stale artifacts are rewritten.
FORMAT = "2"


def _commands(filter_model: str, t: float) -> tuple[float, float]:
    """The policy's command at time ``t``: deterministic and unsafe, so the filter acts."""
    if filter_model == "DobCbfUnicycle":
        # from (-2.5, -2.5) heading +x: full speed, turning left into the obstacle at the origin
        return 1.2, 0.45 + 0.3 * math.sin(0.8 * t)
    # quadrotor: above hover (0.132 N per rotor) with a left-right imbalance that tilts and
    # drives it out of the keep-in disc
    return 0.17 + 0.02 * math.sin(3.0 * t), 0.15


class _Slave:
    """One co-simulation instance addressed by variable name (FMI 2.0 or 3.0)."""

    @staticmethod
    def description(path: Path):
        from fmpy import read_model_description

        return read_model_description(str(path))

    def __init__(self, path: Path):
        from fmpy import extract
        from fmpy.simulation import instantiate_fmu

        self.md = self.description(path)
        self.unzipdir = extract(str(path))
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = instantiate_fmu(self.unzipdir, self.md, fmi_type="CoSimulation")

    def initialize(self) -> None:
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def get(self, names: list[str]) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return list(self.fmu.getFloat64(vrs) if self.fmi3 else self.fmu.getReal(vrs))

    def set(self, names: list[str], values: list[float]) -> None:
        vrs = [self.vr[n] for n in names]
        (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(vrs, list(values))

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self) -> None:
        import shutil

        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipdir, ignore_errors=True)


def _inputs(md) -> list[str]:
    return [v.name for v in md.modelVariables if v.causality == "input"]


def _outputs(md) -> list[str]:
    return [v.name for v in md.modelVariables if v.causality == "output"]


def experiment(md) -> tuple[float, float, float]:
    """(start, stop, step) of the FMU's DefaultExperiment."""
    de = md.defaultExperiment
    return float(de.startTime or 0.0), float(de.stopTime), float(de.stepSize)


def closed_loop(filter_fmu: Path, plant_fmu: Path) -> tuple[np.ndarray, np.ndarray]:
    """Runs policy -> filter -> plant over the filter's DefaultExperiment; returns the filter's
    and the plant's input tables (structured arrays, ``time`` first)."""
    filt, plant = _Slave(filter_fmu), _Slave(plant_fmu)
    try:
        start, stop, h = experiment(filt.md)
        n = int(round((stop - start) / h))
        times = [start + k * h for k in range(n + 1)]
        f_in, p_in = _inputs(filt.md), _inputs(plant.md)
        states = [name for name in f_in if name.startswith("x.")]
        commands = [name for name in f_in if name.startswith("u_rl[")]
        safe = [f"u_safe[{i}]" for i in range(1, len(p_in) + 1)]
        filt.initialize()
        plant.initialize()
        f_rows, p_rows = [], []
        for k, t in enumerate(times):
            x = plant.get(["x." + s.split(".", 1)[1] for s in states])
            u_rl = list(_commands(filt.md.coSimulation.modelIdentifier, t))
            filt.set(states + commands, x + u_rl)
            u = filt.get(safe)
            plant.set(p_in, u)
            f_rows.append((t, *x, *u_rl))
            p_rows.append((t, *u))
            if k < n:
                filt.step(t, h)
                plant.step(t, h)
    finally:
        filt.close()
        plant.close()
    f_table = np.array(f_rows, dtype=[("time", float)] + [(c, float) for c in states + commands])
    p_table = np.array(p_rows, dtype=[("time", float)] + [(c, float) for c in p_in])
    return f_table, p_table


def simulate(fmu: Path, inputs: np.ndarray, opts: dict[str, float]) -> np.ndarray:
    """fmpy's co-simulation of ``fmu`` alone on ``inputs`` with the ``_ref.opt`` settings; every
    output at every communication point."""
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(str(fmu))
    result = simulate_fmu(
        str(fmu),
        start_time=opts["StartTime"],
        stop_time=opts["StopTime"],
        output_interval=opts["StepSize"],
        relative_tolerance=opts["RelTol"],
        input=inputs,
        output=_outputs(md),
        fmi_type="CoSimulation",
    )
    names = ["time", *_outputs(md)]  # fmpy groups its columns by type: back to the XML's order
    return repack_fields(result[names])


def write_csv(path: Path, table: np.ndarray) -> None:
    """The cross-check CSV: quoted names, C float literals (shortest round trip), 0/1."""
    names = table.dtype.names
    lines = [",".join(f'"{n}"' for n in names)]
    for row in table:
        cells = []
        for value in row:
            if isinstance(value, (bool, np.bool_)):
                cells.append("1" if value else "0")
            elif isinstance(value, (int, np.integer)):
                cells.append(str(int(value)))
            else:
                cells.append(repr(float(value)))
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> np.ndarray:
    """A cross-check CSV as a structured float array (fmpy's reader)."""
    from fmpy.util import read_csv as fmpy_read_csv

    return fmpy_read_csv(str(path))


def write_opt(path: Path, start: float, stop: float, step: float) -> None:
    path.write_text(
        f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\nRelTol, {REL_TOL!r}\n"
    )


def read_opt(path: Path) -> dict[str, float]:
    """The ``_ref.opt`` settings (fmpy's reader, which checks the required elements)."""
    from fmpy.util import read_ref_opt_file

    return read_ref_opt_file(str(path))


def artifacts(fmu: Path) -> dict[str, Path]:
    """The three files of ``fmu``: ``in``, ``ref``, ``opt``."""
    base = fmu.with_suffix("")
    return {
        "in": base.with_name(base.name + "_in.csv"),
        "ref": base.with_name(base.name + "_ref.csv"),
        "opt": base.with_name(base.name + "_ref.opt"),
    }


def _stamp(fmu: Path) -> Path:
    return fmu.with_name(f".{fmu.stem}_crosscheck")


def _up_to_date(fmus: list[Path]) -> bool:
    """Every artifact written (by this FORMAT) after its FMU was built."""
    for fmu in fmus:
        stamp = _stamp(fmu)
        files = [*artifacts(fmu).values(), stamp]
        if not all(p.is_file() for p in files) or stamp.read_text() != FORMAT:
            return False
        if min(os.path.getmtime(p) for p in files) < os.path.getmtime(fmu):
            return False
    return True


def generate(fmu_dir: Path, force: bool = False) -> list[Path]:
    """Writes the artifacts of every FMU in ``fmu_dir/fmi2`` and ``fmu_dir/fmi3`` (skipped when
    they are newer than the FMUs, unless ``force``); returns the paths written or kept."""
    written = []
    for version in ("fmi2", "fmi3"):
        folder = Path(fmu_dir) / version
        fmus = [folder / f"{m}.fmu" for pair in PAIRS.items() for m in pair]
        missing = [str(p) for p in fmus if not p.is_file()]
        if missing:
            raise FileNotFoundError(f"cross-check: FMUs not built: {', '.join(missing)}")
        if force or not _up_to_date(fmus):
            for filter_model, plant_model in PAIRS.items():
                filter_fmu, plant_fmu = (
                    folder / f"{filter_model}.fmu",
                    folder / f"{plant_model}.fmu",
                )
                f_in, p_in = closed_loop(filter_fmu, plant_fmu)
                for fmu, inputs in ((filter_fmu, f_in), (plant_fmu, p_in)):
                    files = artifacts(fmu)
                    write_csv(files["in"], inputs)
                    write_opt(files["opt"], *experiment(_Slave.description(filter_fmu)))
                    write_csv(files["ref"], simulate(fmu, inputs, read_opt(files["opt"])))
                    _stamp(fmu).write_text(FORMAT)
        written += [p for fmu in fmus for p in artifacts(fmu).values()]
    return written
