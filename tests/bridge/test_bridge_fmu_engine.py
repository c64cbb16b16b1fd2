"""The filter FMU as the bridge's engine: same commands as the Python reference, in the loop."""

import numpy as np
import pytest
from bridge_rig import HOVER, RAW_STEP, Rig

from dobcbf.bridge.engine import PythonEngine
from dobcbf.bridge.fmu_engine import FmuEngine
from dobcbf.controllers import scripted_controller
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step

FMU = {"quadrotor2d": "DobCbfQuadrotor2D", "unicycle": "DobCbfUnicycle"}


@pytest.fixture(scope="module")
def fmus():
    from dobcbf.fmu_build import build

    return build()  # incremental CMake build of fmu_src/ (seconds when up to date)


@pytest.mark.parametrize("config", ["default", "paper"])
@pytest.mark.parametrize(
    "kind, model, controller, steps",
    [("quadrotor2d", Quadrotor2D(), "pd-track", 300), ("unicycle", Unicycle(), "adversarial", 60)],
)
def test_fmu_engine_matches_the_python_engine(fmus, kind, model, controller, steps, config):
    fmu = FmuEngine(model, fmus.fmu(FMU[kind], 2), config=config)
    ref = PythonEngine(model, config=config)
    ctl = scripted_controller(controller, model)
    x = np.zeros(model.n) if kind == "quadrotor2d" else model.start.copy()
    fmu.reset(x)
    ref.reset(x)
    intervened = 0
    for k in range(steps):
        u_rl = ctl(k * model.dt, x)
        u_ref, info_ref = ref.step(x, u_rl)
        u_fmu, info_fmu = fmu.step(x, u_rl)
        assert np.allclose(u_fmu, u_ref, atol=1e-6), (k, u_fmu, u_ref)
        assert info_fmu["status"] == info_ref["status"]
        assert np.allclose(info_fmu["h"], info_ref["h"], atol=1e-9)
        intervened += info_ref["intervened"]
        x = simulate_step(model, x, u_ref)
    assert intervened > 0
    fmu.close()


def test_fmu_engine_rejects_bad_input_and_the_wrong_fmu(fmus):
    quad = Quadrotor2D()
    with pytest.raises(ValueError, match="needs DobCbfQuadrotor2D"):
        FmuEngine(quad, fmus.fmu("DobCbfUnicycle", 2))
    with pytest.raises(ValueError, match="no configuration 'fancy'"):
        FmuEngine(quad, fmus.fmu("DobCbfQuadrotor2D", 2), config="fancy")
    with pytest.raises(ValueError, match="FMI 2.0"):
        FmuEngine(quad, fmus.fmu("DobCbfQuadrotor2D", 3))
    fmu = FmuEngine(quad, fmus.fmu("DobCbfQuadrotor2D", 2))
    fmu.reset(HOVER)
    with pytest.raises(ValueError, match="non-finite"):
        fmu.step(HOVER, np.array([np.nan, 0.1]))
    fmu.close()


def test_bridge_runs_on_the_fmu_engine(fmus):
    path = str(fmus.fmu("DobCbfQuadrotor2D", 2))
    rig = Rig(**{"engine.kind": "fmu", "engine.fmu_path": path})
    try:
        assert rig.bridge.engine.name == "fmu"
        # the plant moves under the commands (a frozen state under climb thrust would be out of
        # the disturbance class, and the filter's monitor would rightly switch to recovery)
        x, quad = HOVER.copy(), Quadrotor2D()
        for _ in range(5):
            u = rig.step(x, np.array([0.3, 0.3]))
            assert np.allclose(u, 0.3, atol=RAW_STEP)
            x = simulate_step(quad, x, u)
        assert rig.counters.commands_filtered == 5
    finally:
        rig.close()
