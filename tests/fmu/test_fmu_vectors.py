"""Proof that the C FMUs are the same filter as the Python reference: the shared test vectors
replayed through each filter FMU, FMI 2.0 and 3.0, via fmpy, agree within 1e-6."""

from __future__ import annotations

import numpy as np
import pytest
from fmu_runner import FmuInstance
from make_vectors import read, run, scenarios

TOLERANCE = 1e-6
SCENARIOS = {sc.name: sc for sc in scenarios()}


def tolerances(name: str, header: list[str], rows: np.ndarray) -> dict[str, float]:
    """1e-6 on every output. ``d_hat`` is compared in command units: the observer integrates the
    applied command through g(x), so a 1e-9 N difference between the two QP solvers' u_safe
    moves the quadrotor's d_hat.omega by ~2e-6 rad/s^2 (|g| = L / (sqrt(2) I_yy) = 2323)."""
    model = SCENARIOS[name].make_model()
    states = rows[:, [header.index(f"x.{s}") for s in model.state_names]]
    gain = np.abs(model.g(states)).max(axis=(0, 2))  # per state: largest input gain seen
    tol = {c: TOLERANCE for c in header}
    for s, g in zip(model.state_names, gain):
        tol[f"d_hat.{s}"] = TOLERANCE * max(1.0, float(g))
    return tol


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_committed_vectors_match_the_python_reference(name):
    """The files under vectors/ are what the current Python filter produces."""
    header, rows, _ = read(name)
    header_now, rows_now = run(SCENARIOS[name])
    assert header == header_now
    np.testing.assert_allclose(rows, rows_now, rtol=0, atol=1e-9)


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
    tol = tolerances(name, header, rows)
    worst = {c: 0.0 for c in outputs}
    for row in rows:
        values = dict(zip(header, row))
        for c in inputs:
            inst.set(c, values[c])
        got = inst.get_many(outputs)
        for c, g in zip(outputs, got):
            assert np.isfinite(g), (c, values["time"])
            worst[c] = max(worst[c], abs(g - values[c]))
        inst.step(values["time"], h)
    inst.close()
    bad = {c: (e, tol[c]) for c, e in worst.items() if e > tol[c]}
    assert not bad, f"{name} FMI {fmi_version}: (error, tolerance) of outputs off: {bad}"
    assert not inst.errors()
