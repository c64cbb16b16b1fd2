"""The quadrotor filter FMU in a Jacobi co-simulation (every FMU sees the others' outputs of the
previous communication step: one step of latency), in a hand-written fmpy master and in libcosim
(a real co-simulation master, FMI 2.0): with ``latency`` set to the step, flip commands (one
rotor full, the other off) never take the plant FMU out of the 0.85 m circle; with ``latency`` 0
in the same loop they do. Plus the new parameters' checks and a lock-step run of the FMU against
the Python reference in that loop."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from dobcbf.models import Quadrotor2D
from dobcbf.robust import robust_filter

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "cosim_fmu.py"
DT = 0.01
STEPS = 120
STATES = ["x.p_x", "x.p_z", "x.theta", "x.v_x", "x.v_z", "x.omega"]
RADIUS = Quadrotor2D().safe_radius
HOVER = Quadrotor2D().hover_thrust


@pytest.fixture(scope="module")
def slave_class():
    spec = importlib.util.spec_from_file_location("cosim_fmu_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module.Slave


@pytest.fixture(scope="module")
def starts():
    """Certified starts of the one-step-latency filter (hover in the actuators)."""
    filt = robust_filter(Quadrotor2D(), latency=DT, latency_min=DT)
    return filt.sample_certified(np.random.default_rng(21), 4, speed=0.8, tilt=0.3, rate=2.0)


def flip(k: int, phase: int) -> tuple[float, float]:
    """One rotor full, the other off; the sides swap every 0.3 s."""
    return (2.0, 0.0) if (k // 30 + phase) % 2 == 0 else (0.0, 2.0)


def plant_parameters(x0) -> dict:
    return {f"x0.{s[2:]}": float(v) for s, v in zip(STATES, x0)}


def filter_parameters(latency: float) -> dict:
    return {"latency": latency, "latency_min": latency}


def jacobi_fmpy(
    slave_class, fmus: Path, latency: float, x0, phase: int, steps: int = STEPS, record=None
):
    """A fixed-step Jacobi master: at each communication point every FMU's outputs are read
    first, then every input is set from them, then both FMUs step. Returns the states."""
    plant = slave_class(fmus / "Quadrotor2D.fmu", "plant", plant_parameters(x0))
    filt = slave_class(fmus / "DobCbfQuadrotor2D.fmu", "filter", filter_parameters(latency))
    xs = [plant.get(STATES)]
    try:
        for k in range(steps):
            x = plant.get(STATES)
            u = filt.get(["u_safe[1]", "u_safe[2]"]) if k > 0 else np.full(2, HOVER)
            u_rl = flip(k, phase)
            for name, value in zip(STATES, x):
                filt.set(name, value)
            filt.set("u_rl[1]", u_rl[0])
            filt.set("u_rl[2]", u_rl[1])
            plant.set("u[1]", u[0])
            plant.set("u[2]", u[1])
            if record is not None:
                record.append((x, u_rl, u))
            filt.step(k * DT, DT)
            plant.step(k * DT, DT)
            xs.append(plant.get(STATES))
    finally:
        plant.close()
        filt.close()
    return np.array(xs)


def max_radius(xs) -> float:
    return float(np.max(np.hypot(xs[:, 0], xs[:, 1])))


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_jacobi_fmpy_latency_aware_filter_keeps_the_circle(
    slave_class, fmu_build, starts, fmi_version
):
    fmus = fmu_build.build_dir / "fmus" / f"fmi{fmi_version}"
    radii = [
        max_radius(jacobi_fmpy(slave_class, fmus, DT, x0, j % 2)) for j, x0 in enumerate(starts)
    ]
    assert max(radii) <= RADIUS, radii


def test_jacobi_fmpy_ideal_loop_filter_leaves(slave_class, fmu_build, starts):
    """The same loop with latency 0: the filter certifies commands for a loop it is not in."""
    fmus = fmu_build.build_dir / "fmus" / "fmi2"
    radii = [
        max_radius(jacobi_fmpy(slave_class, fmus, 0.0, x0, j % 2)) for j, x0 in enumerate(starts)
    ]
    assert max(radii) > RADIUS, radii


def test_fmu_matches_the_reference_in_the_jacobi_loop(slave_class, fmu_build, starts):
    """The FMU's commands in the Jacobi loop are RobustQuadrotorFilter.step's (latency dt), fed
    the same measurements: pipeline, observer lag and the deployed decision agree."""
    record = []
    jacobi_fmpy(slave_class, fmu_build.build_dir / "fmus" / "fmi2", DT, starts[0], 0, 60, record)
    ref = robust_filter(Quadrotor2D(), latency=DT, latency_min=DT)
    ref.reset(record[0][0])
    got = [u for _, _, u in record[1:]]
    want = []
    for x, u_rl, _ in record[:-1]:
        u, _ = ref.step(x, np.array(u_rl))
        want.append(u)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    # the filter did intervene
    assert any(
        np.any(np.abs(np.array(u) - np.array(r)) > 1e-3) for (_, r, _), u in zip(record[:-1], got)
    )


def jacobi_libcosim(fmus: Path, latency: float, x0, phase: int, steps: int = STEPS):
    """libcosim's fixed-step master (Jacobi: all slaves step, then values are exchanged), the
    policy's flip commands overridden on the filter's u_rl every step. Returns the states."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    ex = CosimExecution.from_step_size(step_size=int(DT * 1e9))
    plant = ex.add_local_slave(CosimLocalSlave_(fmus / "Quadrotor2D.fmu", "plant"))
    filt = ex.add_local_slave(CosimLocalSlave_(fmus / "DobCbfQuadrotor2D.fmu", "filter"))
    ref = {(i, v.name.decode()): v.reference for i in (plant, filt) for v in ex.slave_variables(i)}
    for name, value in plant_parameters(x0).items():
        ex.real_initial_value(plant, ref[plant, name], value)
    for name, value in filter_parameters(latency).items():
        ex.real_initial_value(filt, ref[filt, name], value)
    for s in STATES:
        ex.connect_real_variables(plant, ref[plant, s], filt, ref[filt, s])
    for j in (1, 2):
        ex.connect_real_variables(filt, ref[filt, f"u_safe[{j}]"], plant, ref[plant, f"u[{j}]"])
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    man = CosimManipulator.create_override()
    ex.add_manipulator(man)
    u_refs = [ref[filt, "u_rl[1]"], ref[filt, "u_rl[2]"]]
    x_refs = [ref[plant, s] for s in STATES]
    xs = []
    for k in range(steps):
        man.slave_real_values(filt, u_refs, list(flip(k, phase)))
        assert ex.step()
        xs.append(obs.last_real_values(plant, x_refs))
    return np.array(xs)


def CosimLocalSlave_(path: Path, name: str):
    from libcosimpy.CosimSlave import CosimLocalSlave

    return CosimLocalSlave(fmu_path=str(path), instance_name=name)


@pytest.fixture(scope="module")
def libcosim():
    lc = pytest.importorskip(
        "libcosimpy", reason="libcosimpy not installed (pip install libcosimpy)"
    )
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)  # its debug log names every FMI call
    return lc


def test_jacobi_libcosim_latency_aware_filter_keeps_the_circle(libcosim, fmu_build, starts):
    fmus = fmu_build.build_dir / "fmus" / "fmi2"
    radii = [max_radius(jacobi_libcosim(fmus, DT, x0, j % 2)) for j, x0 in enumerate(starts)]
    assert max(radii) <= RADIUS, radii


def test_jacobi_libcosim_ideal_loop_filter_leaves(libcosim, fmu_build, starts):
    fmus = fmu_build.build_dir / "fmus" / "fmi2"
    radii = [max_radius(jacobi_libcosim(fmus, 0.0, x0, j % 2)) for j, x0 in enumerate(starts)]
    assert max(radii) > RADIUS, radii


# ---- the parameters and the monitor's outputs ------------------------------------------------


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_loop_parameters_and_monitor_outputs_are_declared(fmu_build, fmi_version):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_build.fmu("DobCbfQuadrotor2D", fmi_version)))
    v = {m.name: m for m in md.modelVariables}
    for name in ("latency", "latency_min", *(f"state_error.{s[2:]}" for s in STATES)):
        assert v[name].causality == "parameter" and float(v[name].start) == 0.0, name
    for name in ("disturbance_in_class", "out_of_class"):
        assert v[name].causality == "output" and v[name].type == "Boolean", name
    uni = read_model_description(str(fmu_build.fmu("DobCbfUnicycle", fmi_version)))
    assert "latency" in {m.name for m in uni.modelVariables}


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize(
    "model, parameters, words",
    [
        ("DobCbfUnicycle", {"latency": 0.2}, "no latency-aware certificate"),
        ("DobCbfQuadrotor2D", {"latency": 0.03}, "at most 2 dob.T"),
        ("DobCbfQuadrotor2D", {"latency": 0.005, "latency_min": 0.01}, "latency_min"),
        ("DobCbfQuadrotor2D", {"latency": 0.01, "config": 1}, "only the robust configuration"),
    ],
    ids=["unicycle", "above_2T", "min_above_max", "paper_config"],
)
def test_a_latency_the_filter_cannot_honour_is_rejected_by_name(
    fmu_build, fmi_version, model, parameters, words
):
    from fmpy.fmi1 import FMICallException
    from fmu_runner import FmuInstance

    inst = FmuInstance(fmu_build.fmu(model, fmi_version), name="f")
    with pytest.raises(FMICallException):
        inst.initialize(parameters)
    assert any(words in m for m in inst.errors()), inst.errors()
    inst.fmu.freeInstance()


def test_out_of_class_output_latches_and_recovery_acts(slave_class, fmu_build):
    """A 60 % thrust loss (the class allows 25 %) in the Jacobi loop at one step of latency: the
    monitor output turns on and stays on, qp_status reports recovery (4)."""
    fmus = fmu_build.build_dir / "fmus" / "fmi2"
    plant = slave_class(fmus / "Quadrotor2D.fmu", "plant", {"thrust_loss": 0.6, "x0.p_z": 0.1})
    filt = slave_class(fmus / "DobCbfQuadrotor2D.fmu", "filter", filter_parameters(DT))
    flags, in_class, status = [], [], []
    try:
        for k in range(60):
            x = plant.get(STATES)
            u = filt.get(["u_safe[1]", "u_safe[2]"]) if k > 0 else np.full(2, HOVER)
            for name, value in zip(STATES, x):
                filt.set(name, value)
            filt.set("u_rl[1]", 0.3)
            filt.set("u_rl[2]", 0.3)
            plant.set("u[1]", u[0])
            plant.set("u[2]", u[1])
            filt.step(k * DT, DT)
            f = filt.fmu
            flags.append(f.getBoolean([filt.vr["out_of_class"]])[0])
            in_class.append(f.getBoolean([filt.vr["disturbance_in_class"]])[0])
            status.append(f.getInteger([filt.vr["qp_status"]])[0])
            plant.step(k * DT, DT)
    finally:
        plant.close()
        filt.close()
    first = flags.index(True)
    assert first <= 30 and all(flags[first:]), flags  # within 0.3 s, latched
    assert not all(in_class) and set(status[first:]) == {4}, (in_class, status)
