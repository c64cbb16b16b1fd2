"""What importers rely on: valid model descriptions, the documented variables, life cycle, reset,
several instances, FMU state, logging, bad input, rebuilding from sources/."""

from __future__ import annotations

import math
import shutil
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_runner import FmuInstance
from make_vectors import read, scenarios
from tolerance import FMU_RTOL, assert_close, output_tolerances

from dobcbf.fmu_build import MODELS
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step

VERSIONS = [2, 3]
FILTERS = ("DobCbfUnicycle", "DobCbfQuadrotor2D")
STATES = {
    "DobCbfUnicycle": Unicycle.state_names,
    "Unicycle": Unicycle.state_names,
    "DobCbfQuadrotor2D": Quadrotor2D.state_names,
    "Quadrotor2D": Quadrotor2D.state_names,
}


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validate_finds_no_problems(fmu_build, model, fmi_version):
    assert validate_fmu(str(fmu_build.fmu(model, fmi_version))) == []


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_model_description_declares_the_documented_interface(fmu_build, model, fmi_version):
    path = fmu_build.fmu(model, fmi_version)
    md = read_model_description(str(path))
    cs = md.coSimulation
    assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate
    assert cs.canSerializeFMUstate
    assert md.defaultExperiment is not None and float(md.defaultExperiment.stepSize) > 0
    assert md.variableNamingConvention == "structured"
    by_name = {v.name: v for v in md.modelVariables}
    states = STATES[model]
    if model in FILTERS:
        inputs = [f"x.{s}" for s in states] + ["u_rl[1]", "u_rl[2]"]
        outputs = ["u_safe[1]", "u_safe[2]", *[f"d_hat.{s}" for s in states], "h[1]"]
        outputs += ["intervened", "slack", "qp_status"]
    else:
        inputs, outputs = ["u[1]", "u[2]"], [f"x.{s}" for s in states]
    for name in inputs:
        assert by_name[name].causality == "input", name
    for name in outputs:
        assert by_name[name].causality == "output", name
    for name in inputs + outputs:
        v = by_name[name]
        if v.type in ("Real", "Float64") and not name.startswith(("slack", "h[")):
            assert v.unit, f"{name} has no unit"
    # u_safe is direct feedthrough of every input; the plant's outputs depend on none.
    dependencies = {u.variable.name: u.dependencies for u in md.outputs}
    input_vars = {by_name[n] for n in inputs}
    if model in FILTERS:
        assert set(dependencies["u_safe[1]"]) == input_vars
    else:
        assert dependencies["x.p_x"] == []
    # sources/ for rebuilding: FMI 2 SourceFiles, FMI 3 buildDescription.xml
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
    sources = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert sources and all(f"sources/{f}" in names for f in sources)
    assert ("sources/buildDescription.xml" in names) == (fmi_version == 3)
    platform = "x86_64-linux" if fmi_version == 3 else "linux64"
    assert f"binaries/{platform}/{model}.so" in names


def filter_instance(fmu_build, model="DobCbfQuadrotor2D", fmi_version=2, name="f", **kw):
    return FmuInstance(fmu_build.fmu(model, fmi_version), name=name, **kw)


def replay(inst, rows, header, outputs, h, steps):
    """Feed the inputs of ``steps`` vector rows; the outputs seen at each."""
    inputs = [c for c in header if c.startswith(("x.", "u_rl["))]
    seen = []
    for row in rows[:steps]:
        values = dict(zip(header, row))
        for c in inputs:
            inst.set(c, values[c])
        seen.append(inst.get_many(outputs))
        inst.step(values["time"], h)
    return np.array(seen)


VECTOR = "quadrotor_paper_track"
OUTPUTS = ["u_safe[1]", "u_safe[2]", "d_hat.v_x", "d_hat.v_z", "d_hat.omega", "h[1]", "bound"]


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_reset_restarts_the_run(fmu_build, fmi_version):
    header, rows, meta = read(VECTOR)
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    inst.initialize()
    first = replay(inst, rows, header, OUTPUTS, meta["step_size"], 60)
    inst.reset()
    inst.initialize()
    again = replay(inst, rows, header, OUTPUTS, meta["step_size"], 60)
    np.testing.assert_array_equal(first, again)
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_several_instances_share_no_state(fmu_build, fmi_version):
    header, rows, meta = read(VECTOR)
    h = meta["step_size"]
    alone = filter_instance(fmu_build, fmi_version=fmi_version, name="alone")
    alone.initialize()
    expected = replay(alone, rows, header, OUTPUTS, h, 80)
    alone.close()
    # two instances interleaved step by step, the second fed a different (shifted) trace
    a = filter_instance(fmu_build, fmi_version=fmi_version, name="a")
    b = filter_instance(fmu_build, fmi_version=fmi_version, name="b")
    a.initialize()
    b.initialize()
    got = []
    for k in range(80):
        got.append(replay(a, rows[k:], header, OUTPUTS, h, 1)[0])
        replay(b, rows[k + 100 :], header, OUTPUTS, h, 1)
    np.testing.assert_array_equal(np.array(got), expected)
    a.close()
    b.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_fmu_state_and_serialization_restore_the_observer(fmu_build, fmi_version):
    header, rows, meta = read(VECTOR)
    h = meta["step_size"]
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    inst.initialize()
    replay(inst, rows, header, OUTPUTS, h, 50)
    state = inst.fmu.getFMUState()
    blob = inst.fmu.serializeFMUState(state)
    later = replay(inst, rows[50:], header, OUTPUTS, h, 40)
    inst.fmu.setFMUState(state)
    np.testing.assert_array_equal(replay(inst, rows[50:], header, OUTPUTS, h, 40), later)
    # the serialized copy restores it too, in a fresh instance
    other = filter_instance(fmu_build, fmi_version=fmi_version, name="other")
    other.initialize()
    restored = other.fmu.deserializeFMUState(blob)
    other.fmu.setFMUState(restored)
    np.testing.assert_array_equal(replay(other, rows[50:], header, OUTPUTS, h, 40), later)
    inst.fmu.freeFMUState(state)
    other.fmu.freeFMUState(restored)
    inst.close()
    other.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_out_of_range_parameter_is_rejected_with_its_name(fmu_build, fmi_version):
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    for name, value in (("dob.a", -1.0), ("cbf.radius", 0.0), ("dob.substeps", 0), ("config", 7)):
        with pytest.raises(FMICallException):
            inst.set(name, value)
        assert any(name in m for m in inst.errors()), (name, inst.errors())
    assert inst.get("dob.a") == 1.0  # the previous value is kept
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("power", [0.0, -3.0, math.nan, math.inf])
def test_bad_class_k_power_is_rejected_with_its_name(fmu_build, fmi_version, power):
    inst = filter_instance(fmu_build, "DobCbfUnicycle", fmi_version)
    with pytest.raises(FMICallException):
        inst.set("cbf.power", power)
    assert any("cbf.power" in m for m in inst.errors()), inst.errors()
    assert inst.get("cbf.power") == 3.0  # the previous value is kept
    inst.close()


# Poses around obstacle 1 (centre (0, 0), radius 1.2 with the margin): inside it (h < 0, where
# the odd extension sign(h) |h|^power matters), on it and outside; commands towards it.
CLASS_K_CASES = [
    ((-1.1, 0.1, 0.0), (1.0, 0.3)),
    ((-1.15, -0.3, 0.4), (0.8, -0.5)),
    ((-1.0, -0.5, 0.5), (0.8, -0.5)),
    ((-1.23, 0.0, 0.0), (1.5, 0.0)),
    ((-1.6, -0.2, 0.1), (1.2, 0.2)),
]


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("power", [1.0, 1.5, 3.0])
@pytest.mark.parametrize("config", ["paper", "nominal"])
def test_unicycle_class_k_power_matches_python_inside_and_outside_the_margin(
    fmu_build, fmi_version, power, config
):
    """The vectors never enter a margin; here the first step from poses inside and outside it
    agrees with DobCbfFilter.for_model(Unicycle(), power=...)."""
    from dobcbf.filter import DobCbfFilter

    outputs = ["u_safe[1]", "u_safe[2]", "h[1]", "slack", "qp_status"]
    inst = filter_instance(fmu_build, "DobCbfUnicycle", fmi_version)
    filt = DobCbfFilter.for_model(Unicycle(), config=config, power=power)
    codes = {"unchanged": 0, "solved": 1, "infeasible_relaxed": 2, "solver_failed": 3}
    seen_inside = False
    for x, u_rl in CLASS_K_CASES:
        inputs = dict(zip([f"x.{s}" for s in Unicycle.state_names], x))
        inputs.update({"u_rl[1]": u_rl[0], "u_rl[2]": u_rl[1]})
        inst.reset()
        inst.initialize({"config": 1 if config == "paper" else 2, "cbf.power": power, **inputs})
        got = inst.get_many(outputs)
        filt.reset(np.array(x))
        u, info = filt.step(np.array(x), np.array(u_rl))
        want = [*u, info["h"][0], info["slack"], codes[info["status"]]]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6, err_msg=str((x, u_rl)))
        seen_inside |= info["h"][0] < 0.0 and info["intervened"]
    assert seen_inside
    assert not inst.errors()
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_inconsistent_parameters_fail_initialization(fmu_build, fmi_version):
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    inst.set("u_min[1]", 1.0)
    inst.set("u_max[1]", 0.5)
    with pytest.raises(FMICallException):
        inst.initialize()
    assert any("u_min[1]" in m and "u_max[1]" in m for m in inst.errors())


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_non_finite_input_is_an_error_and_never_a_nan_output(fmu_build, fmi_version):
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    inst.initialize()
    before = inst.get_many(OUTPUTS)
    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(FMICallException):
            inst.set("x.v_z", value)
        assert any("x.v_z" in m for m in inst.errors())
    after = inst.get_many(OUTPUTS)
    assert np.all(np.isfinite(after)) and after == before
    inst.step(0.0, 0.01)  # the instance keeps working
    assert np.all(np.isfinite(inst.get_many(OUTPUTS)))
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_calls_out_of_order_are_errors(fmu_build, fmi_version):
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    with pytest.raises(FMICallException):
        inst.step(0.0, 0.01)  # before initialization
    assert any("doStep" in m for m in inst.errors())
    inst.initialize()
    with pytest.raises(FMICallException):
        inst.set("config", 2)  # fixed parameter after initialization
    with pytest.raises(FMICallException):
        inst.step(0.0, -0.01)
    inst.set("cbf.gamma", 10.0)  # tunable: allowed
    inst.step(0.0, 0.01)
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_logging_goes_through_the_importer_callback_by_category(fmu_build, fmi_version):
    header, rows, meta = read(VECTOR)
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    inst.fmu.setDebugLogging(True, ["logFilter"])
    inst.initialize()
    replay(inst, rows, header, OUTPUTS, meta["step_size"], 400)
    categories = {c for _, c, _ in inst.messages}
    assert categories == {"logFilter"}  # only the enabled category (no errors happened)
    assert any("intervened" in m for _, _, m in inst.messages)
    with pytest.raises(FMICallException):
        inst.fmu.setDebugLogging(True, ["noSuchCategory"])
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_step_size_other_than_T_is_handled_with_a_warning(fmu_build, fmi_version):
    inst = filter_instance(fmu_build, fmi_version=fmi_version)
    inst.initialize()
    inst.set("x.p_z", 0.5)
    t = 0.0
    for h in (0.005, 0.02, 0.01):
        inst.step(t, h)
        t += h
        assert np.all(np.isfinite(inst.get_many(OUTPUTS)))
    assert any(s == 1 and "dob.T" in m for s, _, m in inst.messages)
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("plant", ["Unicycle", "Quadrotor2D"])
@pytest.mark.parametrize("disturbance", [True, False])
def test_plant_matches_python_simulation(fmu_build, plant, fmi_version, disturbance):
    model = Unicycle() if plant == "Unicycle" else Quadrotor2D()
    x = model.start.copy() if plant == "Unicycle" else np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(5)
    inst = FmuInstance(fmu_build.fmu(plant, fmi_version), name=plant)
    inst.initialize({"disturbance": disturbance})
    names = [f"x.{s}" for s in model.state_names]
    for k in range(30):
        np.testing.assert_allclose(inst.get_many(names), x, rtol=0, atol=1e-12)
        u = rng.uniform(model.u_min, model.u_max)
        inst.set("u[1]", u[0])
        inst.set("u[2]", u[1])
        inst.step(k * model.dt, model.dt)
        x = simulate_step(model, x, u, disturbance=disturbance)
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_fmpy_compile_rebuilds_the_binary_from_sources(fmu_build, fmi_version, tmp_path):
    """An importer on another platform rebuilds from sources/ (here: fmpy's CMake build)."""
    from fmpy.build import build_platform_binary

    unzipped = tmp_path / "fmu"
    with zipfile.ZipFile(fmu_build.fmu("DobCbfQuadrotor2D", fmi_version)) as z:
        z.extractall(unzipped)
    shutil.rmtree(unzipped / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(str(unzipped.resolve()), build_dir=str(tmp_path / "build"))
    header, rows, meta = read(VECTOR)
    rebuilt = FmuInstance(unzipped, name="rebuilt")
    rebuilt.initialize(meta["parameters"])
    got = replay(rebuilt, rows, header, OUTPUTS, meta["step_size"], 100)
    expected = rows[:100][:, [header.index(c) for c in OUTPUTS]]
    (model,) = [sc.make_model() for sc in scenarios() if sc.name == VECTOR]
    atol = output_tolerances(model, header, rows)  # as for the shipped FMU (tolerance.py)
    assert_close(got, expected, rtol=FMU_RTOL, atol=[atol[c] for c in OUTPUTS], columns=OUTPUTS)
    rebuilt.close()


def start_values(fmu_build, model: str, fmi_version: int = 3) -> dict:
    md = read_model_description(str(fmu_build.fmu(model, fmi_version)))
    return {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}, md


@pytest.mark.parametrize("model", FILTERS)
def test_filter_defaults_are_those_of_for_model(fmu_build, model):
    """Every start value equals what DobCbfFilter.for_model(<model>()) builds by default."""
    from dobcbf.filter import DobCbfFilter

    starts, md = start_values(fmu_build, model)
    starts = {k: float(v) if v not in ("true", "false") else v == "true" for k, v in starts.items()}
    plant = Unicycle() if model == "DobCbfUnicycle" else Quadrotor2D()
    # configurations by name; the default is for_model's default
    enum = {t.name: t for t in md.typeDefinitions}["FilterConfiguration"]
    items = {item.name: int(item.value) for item in enum.items}
    assert set(items) == {"paper", "nominal", "robust"}
    for name in items:
        DobCbfFilter.for_model(plant, config=name)  # every FMU configuration exists in Python
    default = DobCbfFilter.for_model(plant, backend="python")  # the reference's attributes
    assert starts["config"] == items[getattr(default, "config", "paper")]
    ref = DobCbfFilter.for_model(plant, config="paper", backend="python")
    obs = ref.observer
    states = plant.state_names
    assert starts["dob.a"] == obs.a and starts["dob.T"] == obs.T
    assert starts["dob.substeps"] == obs.substeps
    np.testing.assert_array_equal([starts[f"dob.theta.{s}"] for s in states], obs.theta_vector)
    np.testing.assert_array_equal([starts[f"dob.gamma.{s}"] for s in states], obs.gamma_vector)
    np.testing.assert_array_equal([starts["u_min[1]"], starts["u_min[2]"]], plant.u_min)
    np.testing.assert_array_equal([starts["u_max[1]"], starts["u_max[2]"]], plant.u_max)
    np.testing.assert_array_equal(
        [[starts["P[1,1]"], starts["P[1,2]"]], [starts["P[1,2]"], starts["P[2,2]"]]], ref.P
    )
    if model == "DobCbfUnicycle":
        count = int(starts["obstacles.count"])
        assert count == len(ref.barriers) == len(plant.obstacles)
        for k, (bar, row) in enumerate(zip(ref.barriers, plant.obstacles)):
            o = f"obstacle[{k + 1}]"
            assert [starts[f"{o}.x"], starts[f"{o}.y"]] == list(bar.center)
            assert starts["cbf.margin"] * starts[f"{o}.radius"] == pytest.approx(bar.radius)
            assert starts[f"{o}.radius"] == row[2]
            assert starts["cbf.look_ahead"] == bar.look_ahead
            assert starts["cbf.gamma"] == bar.class_k[0].gain
            assert starts["cbf.power"] == bar.class_k[0].power
        return
    (bar,) = ref.barriers
    assert starts["cbf.radius"] == bar.radius
    assert [starts["cbf.center_x"], starts["cbf.center_z"]] == list(bar.center)
    assert starts["cbf.gamma"] == bar.class_k[0].gain == bar.class_k[1].gain
    assert starts["model.mass"] == plant.mass and starts["model.inertia"] == plant.inertia
    assert starts["model.arm_length"] == plant.arm_length
    assert starts["model.gravity"] == plant.gravity
    # the robust configuration: RobustParams and its disturbance class
    robust = DobCbfFilter.for_model(plant, config="robust", backend="python")
    p, dc = robust.params, robust.params.disturbance
    for name in (
        "facets",
        "alpha_rot",
        "tilt_max",
        "a_brake",
        "tau",
        "drag_speed_margin",
        "rot_thrust_factor",
        "bisection_steps",
        "refine_rounds",
        "integration_margin",
        "loss_intervals",
    ):
        assert starts[f"robust.{name}"] == getattr(p, name), name
    assert [starts["robust.brake_thrust[1]"], starts["robust.brake_thrust[2]"]] == list(
        p.brake_thrusts
    )
    assert starts["robust.thrust_loss_max"] == dc.thrust_loss_max
    assert starts["robust.drag_max"] == dc.drag_max
    assert [starts["robust.wind_max_x"], starts["robust.wind_max_z"]] == list(dc.wind_max)
    np.testing.assert_array_equal(robust.observer.gamma_vector, obs.gamma_vector)
    np.testing.assert_array_equal(robust.observer.theta_vector, obs.theta_vector)


@pytest.mark.parametrize("model", ["Unicycle", "Quadrotor2D"])
def test_plant_defaults_are_those_of_the_python_model(fmu_build, model):
    starts, _ = start_values(fmu_build, model)
    plant = Unicycle() if model == "Unicycle" else Quadrotor2D()
    assert starts["disturbance"] in (True, "true")
    if model == "Unicycle":
        assert float(starts["slip"]) == plant.slip
        assert [float(starts[f"x0.{s}"]) for s in plant.state_names] == list(plant.start)
    else:
        for name in ("thrust_loss", "drag", "mass", "inertia", "arm_length", "gravity"):
            assert float(starts[name]) == getattr(plant, name), name
        assert [float(starts["wind_x"]), float(starts["wind_z"])] == list(plant.wind)


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("model", FILTERS)
def test_random_and_extreme_inputs_never_give_nan_or_out_of_box_output(
    fmu_build, model, fmi_version
):
    """States from ordinary to near overflow, commands in and far outside the box: every call
    returns either finite outputs with u_safe inside [u_min, u_max], or an error status."""
    rng = np.random.default_rng(fmi_version)
    inst = filter_instance(fmu_build, model, fmi_version, logging_on=False)
    inst.initialize()
    states = [f"x.{s}" for s in STATES[model]]
    lo = np.array([inst.get("u_min[1]"), inst.get("u_min[2]")])
    hi = np.array([inst.get("u_max[1]"), inst.get("u_max[2]")])
    h = inst.get("dob.T")
    outputs = ["u_safe[1]", "u_safe[2]", "slack", "bound", "h[1]"]
    outputs += [f"d_hat.{s}" for s in STATES[model]]
    errors = 0
    for k in range(400):
        scale = 10.0 ** rng.integers(-3, 200) if k % 4 == 3 else 1.0
        for name in states:
            inst.set(name, scale * rng.normal())
        u_rl = rng.normal(size=2) * (10.0 ** rng.integers(0, 12))
        inst.set("u_rl[1]", u_rl[0])
        inst.set("u_rl[2]", u_rl[1])
        try:
            got = np.array(inst.get_many(outputs))
            inst.step(k * h, h)
        except FMICallException:
            errors += 1
            continue
        assert np.all(np.isfinite(got)), dict(zip(outputs, got))
        assert np.all(got[:2] >= lo) and np.all(got[:2] <= hi)
    assert errors < 100  # huge states may be refused, ordinary ones never
    inst.close()


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_binary_exports_only_fmi_functions_and_needs_no_libgcc(fmu_build, model, fmi_version):
    import subprocess

    platform = "x86_64-linux" if fmi_version == 3 else "linux64"
    binary = fmu_build.build_dir / "stage" / f"fmi{fmi_version}" / model / "binaries"
    binary = binary / platform / f"{model}.so"
    nm = shutil.which("nm")
    readelf = shutil.which("readelf")
    assert nm and readelf, "binutils (nm, readelf) are needed, as by the C build itself"
    symbols = subprocess.run(
        [nm, "-D", "--defined-only", str(binary)], capture_output=True, text=True, check=True
    ).stdout.split("\n")
    names = [line.split()[-1] for line in symbols if line.strip()]
    assert names and all(n.startswith(f"fmi{fmi_version}") for n in names), names
    dynamic = subprocess.run(
        [readelf, "-d", str(binary)], capture_output=True, text=True, check=True
    ).stdout
    assert "libgcc_s" not in dynamic
