"""Proof that the C FMUs are the same filter as the Python reference: the shared test vectors
replayed through each filter FMU, FMI 2.0 and 3.0, via fmpy, agree within 1e-6 (relative to the
value where it is large; tolerance.py says why each tolerance has its size)."""

from __future__ import annotations

import numpy as np
import pytest
from fmu_runner import FmuInstance
from make_vectors import read, run, scenarios
from tolerance import FMU_RTOL, RERUN_ATOL, RERUN_RTOL, assert_close, output_tolerances

SCENARIOS = {sc.name: sc for sc in scenarios()}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_committed_vectors_match_the_python_reference(name):
    """The files under vectors/ are what the current Python filter produces."""
    header, rows, _ = read(name)
    header_now, rows_now = run(SCENARIOS[name])
    assert header == header_now
    # the same closed loop on another CPU: last-bits differences, grown over the run
    assert_close(rows_now, rows, rtol=RERUN_RTOL, atol=RERUN_ATOL, columns=header, what=name)


def test_vectors_cover_every_configuration_and_qp_outcome():
    seen = {}
    for name in SCENARIOS:
        header, rows, meta = read(name)
        key = (meta["fmu"], meta["parameters"]["config"])
        statuses = set(rows[:, header.index("qp_status")].astype(int))
        seen.setdefault(key, set()).update(statuses)
    # both FMUs x every configuration (paper = 1, nominal = 2, robust = 3)
    fmus = ("DobCbfUnicycle", "DobCbfQuadrotor2D")
    assert set(seen) == {(f, c) for f in fmus for c in (1, 2, 3)}
    assert set().union(*seen.values()) >= {0, 1, 2}  # unchanged, solved, infeasible_relaxed


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_fmu_replays_reference_vectors(fmu_build, name, fmi_version):
    header, rows, meta = read(name)
    inst = FmuInstance(fmu_build.fmu(meta["fmu"], fmi_version), name=name)
    inputs = [c for c in header if c.startswith(("x.", "u_rl["))]
    outputs = [c for c in header[1:] if c not in inputs]
    h = meta["step_size"]
    first = dict(zip(header, rows[0]))
    inst.initialize({**meta["parameters"], **{c: first[c] for c in inputs}})
    atol = output_tolerances(SCENARIOS[name].make_model(), header, rows)
    got = []
    for row in rows:
        values = dict(zip(header, row))
        for c in inputs:
            inst.set(c, values[c])
        got.append(inst.get_many(outputs))
        assert np.all(np.isfinite(got[-1])), (name, values["time"])
        inst.step(values["time"], h)
    inst.close()
    expected = rows[:, [header.index(c) for c in outputs]]
    assert_close(
        got,
        expected,
        rtol=FMU_RTOL,
        atol=[atol[c] for c in outputs],
        columns=outputs,
        what=f"{name} FMI {fmi_version}",
    )
    assert not inst.errors()
