"""Claims: every FMU's variables are described once (dobcbf/fmu_variables.csv), the committed
C tables are generated from it, and a filter parameter's FMU start value is the Python reference's
default, so changing a default in Python changes the FMU."""

from __future__ import annotations

import math

import pytest
from fmpy import read_model_description

from dobcbf import parameters
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D
from dobcbf.robust import RobustParams


def test_generated_headers_are_current():
    assert parameters.main(["check"]) == 0


def test_names_and_c_ids_are_unique_and_every_start_resolves():
    for interface in parameters.INTERFACES.values():
        names = [v.name for v in interface.variables]
        ids = [v.c_id for v in interface.variables]
        assert len(set(names)) == len(names), interface.model
        assert len(set(ids)) == len(ids), interface.model
        for v in interface.variables:
            start = parameters.default(interface.model, v.name)
            assert math.isfinite(start) and v.lo <= start <= v.hi, (interface.model, v.name)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", sorted(parameters.INTERFACES))
def test_model_description_is_the_table(fmu_build, model, version):
    """Names, causality, order (value references) and start values of the built FMU."""
    md = read_model_description(str(fmu_build.fmu(model, version)))
    got = [v for v in md.modelVariables if v.name != "time"]
    table = parameters.INTERFACES[model].variables
    assert [v.name for v in got] == [v.name for v in table]
    assert [v.causality for v in got] == [v.causality for v in table]
    for v_md, v in zip(got, table, strict=True):
        want = parameters.default(model, v.name)
        if v_md.start is None:  # FMI 3 writes no start for some outputs
            continue
        start = v_md.start
        if isinstance(start, str):
            start = {"true": 1.0, "false": 0.0}.get(start, start)
        assert float(start) == pytest.approx(want, rel=1e-12, abs=1e-15), v.name


def test_a_filter_default_is_read_from_the_python_reference():
    """The table names where the default lives; the value comes from the reference itself."""
    var = parameters.INTERFACES["DobCbfQuadrotor2D"]["robust.alpha_rot"]
    assert isinstance(var.start, str)  # not a number written a second time
    model = Quadrotor2D()
    robust = DobCbfFilter.for_model(model, "robust", backend="python", alpha_rot=120.0)
    refs = parameters.references(model, {"robust": robust})
    assert parameters.value(var, refs) == 120.0
    assert parameters.default("DobCbfQuadrotor2D", "robust.alpha_rot") == RobustParams().alpha_rot


def test_a_stale_or_missing_header_is_reported(tmp_path):
    for interface in parameters.INTERFACES.values():
        path = parameters.header_path(tmp_path, interface)
        path.parent.mkdir(parents=True)
        path.write_text(parameters.c_header(interface))
    assert parameters.stale(tmp_path) == []
    uni = parameters.header_path(tmp_path, parameters.INTERFACES["Unicycle"])
    uni.write_text(uni.read_text().replace("0.4", "0.5"))  # the slip's start edited by hand
    quad = parameters.header_path(tmp_path, parameters.INTERFACES["Quadrotor2D"])
    quad.unlink()
    assert sorted(parameters.stale(tmp_path)) == sorted([uni, quad])


def test_mavlink_ids_are_unique_per_fmu():
    for interface in parameters.INTERFACES.values():
        ids = [v.mavlink for v in interface.variables if v.mavlink]
        assert len(set(ids)) == len(ids)
        assert all(v.causality == "parameter" for v in interface.variables if v.mavlink)
