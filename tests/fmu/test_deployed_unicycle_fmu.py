"""The unicycle filter FMU (robust configuration) in a Jacobi co-simulation (every FMU sees the
others' outputs of the previous communication step: one step, 0.2 s, of latency), in a
hand-written fmpy master and in libcosim: with ``latency`` set to the step, a policy driving at
the nearest obstacle never takes the plant FMU (slip on) into a 1.2x margin disc; with
``latency`` 0 in the same loop it does. Plus the FMU against the Python reference in that loop
and the robust configuration's latency checks."""

from __future__ import annotations

import importlib.util
import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dobcbf.controllers import UnicycleAdversarial
from dobcbf.models import Unicycle
from dobcbf.unicycle_robust import RobustUnicycleFilter, robust_unicycle_filter

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "cosim_fmu.py"
MODEL = Unicycle()
DT = MODEL.dt
STEPS = 40
STATES = ["x.p_x", "x.p_y", "x.theta"]
MARGIN = 1.2
# Starts: certified for the one-step-latency filter (nothing pending), heading at an obstacle
# (the ideal-loop filter lets the vehicle come close, then the late commands carry it in).
STARTS = [(-2.5, -2.5, 0.3), (2.6, -0.2, 2.0), (-0.3, 2.6, -1.2), (2.5, 0.3, 3.0)]


@pytest.fixture(scope="module")
def slave_class():
    spec = importlib.util.spec_from_file_location("cosim_fmu_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module.Slave


def test_starts_are_certified_for_the_latency_aware_filter():
    filt = RobustUnicycleFilter(MODEL, latency=DT, latency_min=DT)
    assert all(filt.certified_set(np.array(x0)) for x0 in STARTS)


def clearance(xs) -> float:
    """min over the run and the obstacles of |p - c| - 1.2 r (< 0: inside a margin disc)."""
    obs = MODEL.obstacles
    d = np.hypot(xs[:, None, 0] - obs[:, 0], xs[:, None, 1] - obs[:, 1]) - MARGIN * obs[:, 2]
    return float(np.min(d))


def plant_parameters(x0) -> dict:
    return {f"x0.{s[2:]}": float(v) for s, v in zip(STATES, x0)}


def filter_parameters(latency: float) -> dict:
    return {"config": 3, "latency": latency, "latency_min": latency}


def jacobi_fmpy(slave_class, fmus: Path, latency: float, x0, steps: int = STEPS, record=None):
    """A fixed-step Jacobi master: every FMU's outputs are read first, then every input is set
    from them, then both FMUs step; the policy drives at the nearest obstacle from the plant's
    output. Returns the states."""
    adversary = UnicycleAdversarial(MODEL)
    plant = slave_class(fmus / "Unicycle.fmu", "plant", plant_parameters(x0))
    filt = slave_class(fmus / "DobCbfUnicycle.fmu", "filter", filter_parameters(latency))
    xs = [plant.get(STATES)]
    try:
        for k in range(steps):
            x = plant.get(STATES)
            u = filt.get(["u_safe[1]", "u_safe[2]"]) if k > 0 else np.zeros(2)
            u_rl = adversary(k * DT, x)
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


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_jacobi_fmpy_latency_aware_filter_keeps_the_margin(slave_class, fmu_build, fmi_version):
    fmus = fmu_build.build_dir / "fmus" / f"fmi{fmi_version}"
    worst = [clearance(jacobi_fmpy(slave_class, fmus, DT, x0)) for x0 in STARTS]
    assert min(worst) >= 0.0, worst


def test_jacobi_fmpy_ideal_loop_filter_enters(slave_class, fmu_build):
    """The same loop with latency 0: the filter certifies commands for a loop it is not in."""
    fmus = fmu_build.build_dir / "fmus" / "fmi2"
    worst = [clearance(jacobi_fmpy(slave_class, fmus, 0.0, x0)) for x0 in STARTS]
    assert min(worst) < 0.0, worst


def test_fmu_matches_the_reference_in_the_jacobi_loop(slave_class, fmu_build):
    """The FMU's commands in the Jacobi loop are RobustUnicycleFilter.step's (latency dt), fed
    the same measurements: the pending command and the decision agree."""
    record = []
    jacobi_fmpy(slave_class, fmu_build.build_dir / "fmus" / "fmi2", DT, STARTS[0], STEPS, record)
    ref = robust_unicycle_filter(MODEL, latency=DT, latency_min=DT)
    ref.reset(record[0][0])
    got = [u for _, _, u in record[1:]]
    want = [ref.step(x, np.asarray(u_rl, float))[0] for x, u_rl, _ in record[:-1]]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert any(
        np.any(np.abs(np.asarray(u) - r) > 1e-3) for (_, r, _), u in zip(record[:-1], got)
    )  # the filter did act


def with_integer_config(fmu: Path, out: Path) -> Path:
    """A copy of the filter FMU whose modelDescription declares ``config`` an Integer instead of
    the Enumeration: libcosim (0.0.6) lists no enumeration variables, so it cannot set the
    configuration otherwise. Same binary: FMI 2.0 sets both through fmi2SetInteger."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                xml, n = re.subn(
                    r'(<ScalarVariable name="config"[^>]*>\s*)<Enumeration '
                    r'declaredType="FilterConfiguration"',
                    r"\1<Integer",
                    data.decode(),
                )
                assert n == 1, "config variable not found"
                data = xml.encode()
            dst.writestr(item, data)
    return out


def jacobi_libcosim(fmus: Path, filter_fmu: Path, latency: float, x0, steps: int = STEPS):
    """libcosim's fixed-step master (Jacobi: all slaves step, then values are exchanged), the
    policy's command from the last observed plant state overridden on the filter's u_rl every
    step. Returns the states."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    adversary = UnicycleAdversarial(MODEL)
    ex = CosimExecution.from_step_size(step_size=int(round(DT * 1e9)))
    plant = ex.add_local_slave(
        CosimLocalSlave(fmu_path=str(fmus / "Unicycle.fmu"), instance_name="plant")
    )
    filt = ex.add_local_slave(CosimLocalSlave(fmu_path=str(filter_fmu), instance_name="filter"))
    ref = {(i, v.name.decode()): v.reference for i in (plant, filt) for v in ex.slave_variables(i)}
    for name, value in plant_parameters(x0).items():
        ex.real_initial_value(plant, ref[plant, name], value)
    assert ex.integer_initial_value(filt, ref[filt, "config"], 3)
    for name in ("latency", "latency_min"):
        ex.real_initial_value(filt, ref[filt, name], latency)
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
    x = np.asarray(x0, float)
    xs = [x]
    for k in range(steps):
        man.slave_real_values(filt, u_refs, [float(v) for v in adversary(k * DT, x)])
        assert ex.step()
        x = np.asarray(obs.last_real_values(plant, x_refs))
        xs.append(x)
    return np.array(xs)


@pytest.fixture(scope="module")
def libcosim(fmu_build, tmp_path_factory):
    """libcosim and the FMUs it runs: (the plant's directory, the filter with an Integer
    config)."""
    pytest.importorskip("libcosimpy", reason="libcosimpy not installed (pip install libcosimpy)")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)  # its debug log names every FMI call
    fmus = fmu_build.build_dir / "fmus" / "fmi2"
    out = tmp_path_factory.mktemp("libcosim") / "DobCbfUnicycle.fmu"
    return fmus, with_integer_config(fmus / "DobCbfUnicycle.fmu", out)


def test_jacobi_libcosim_latency_aware_filter_keeps_the_margin(libcosim):
    worst = [clearance(jacobi_libcosim(*libcosim, DT, x0)) for x0 in STARTS]
    assert min(worst) >= 0.0, worst


def test_jacobi_libcosim_ideal_loop_filter_enters(libcosim):
    worst = [clearance(jacobi_libcosim(*libcosim, 0.0, x0)) for x0 in STARTS]
    assert min(worst) < 0.0, worst


# ---- the robust configuration's latency parameters ------------------------------------------


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_latency_parameters_are_declared(fmu_build, fmi_version):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_build.fmu("DobCbfUnicycle", fmi_version)))
    v = {m.name: m for m in md.modelVariables}
    for name in ("latency", "latency_min", *(f"state_error.{s[2:]}" for s in STATES)):
        assert v[name].causality == "parameter" and float(v[name].start) == 0.0, name
    assert [m.name for m in md.modelVariables][-4:] == [
        "robust.slip_max",
        "robust.turn_rate",
        "robust.grid",
        "robust.bisection_steps",
    ]  # appended: the existing value references are unchanged
    assert v["latency"].valueReference < v["latency_min"].valueReference


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize(
    "parameters, words",
    [
        ({"config": 3, "latency": 0.25}, "at most dob.T"),
        ({"config": 3, "latency": 0.1, "latency_min": 0.2}, "latency_min"),
        ({"config": 1, "latency": 0.2}, "no latency-aware certificate"),
        ({"config": 2, "state_error.p_x": 0.01}, "no latency-aware certificate"),
        ({"config": 3, "robust.turn_rate": 1.6}, "turn_rate"),
    ],
    ids=["above_T", "min_above_max", "paper", "nominal_state_error", "turn_rate"],
)
def test_what_the_filter_cannot_honour_is_rejected_by_name(
    fmu_build, fmi_version, parameters, words
):
    from fmpy.fmi1 import FMICallException
    from fmu_runner import FmuInstance

    inst = FmuInstance(fmu_build.fmu("DobCbfUnicycle", fmi_version), name="f")
    with pytest.raises(FMICallException):
        inst.initialize(parameters)
    assert any(words in m for m in inst.errors()), inst.errors()
    inst.fmu.freeInstance()


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_robust_latency_is_accepted(fmu_build, fmi_version):
    from fmu_runner import FmuInstance

    inst = FmuInstance(fmu_build.fmu("DobCbfUnicycle", fmi_version), name="f")
    inst.initialize({"config": 3, "latency": 0.2, "latency_min": 0.1, "state_error.theta": 0.01})
    for name, value in zip(STATES, STARTS[0]):
        inst.set(name, value)
    u = inst.get_many(["u_safe[1]", "u_safe[2]", "qp_status"])
    assert np.all(np.isfinite(u)) and not inst.errors()
    inst.close()


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_robust_defaults_are_those_of_the_reference(fmu_build, fmi_version):
    """The robust parameters' start values build RobustUnicycleFilter's defaults (turn rate 0:
    0.9 u_max[2], as the reference's None)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_build.fmu("DobCbfUnicycle", fmi_version)))
    s = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    ref = RobustUnicycleFilter(MODEL)
    assert s["robust.slip_max"] == ref.slip_max and s["cbf.margin"] == ref.margin
    assert 0.9 * s["u_max[2]"] == ref.turn_rate and s["robust.turn_rate"] == 0.0
    assert s["robust.grid"] ** 2 == len(ref.grid) and s["robust.bisection_steps"] == 5
    assert s["dob.T"] == MODEL.dt
