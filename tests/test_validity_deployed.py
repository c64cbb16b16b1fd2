"""The gridded validity check of the deployed loop (``dobcbf.validity``): the boxes and the box
successor bound against simulated trajectories (fine RK4, class members and switch times at
their ends), and the share of edge states with a certified input.

It passes for the shipped parameters in every loop the filter models, and it fails for a
filter checked against a loop it does not model (a box that omits the latency, or the
measurement error): the tests that show it can fail.
"""

import numpy as np
import pytest

from dobcbf.models import Quadrotor2D, simulate_step
from dobcbf.robust import robust_filter
from dobcbf.validity import (
    check_deployed_existence,
    check_deployed_soundness,
    check_deployed_validity,
    deployed_layer,
    format_deployed_report,
    simulate_deployed_step,
)

DT = 0.01
SENSOR = [1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2]
LOOPS = {
    "known-dt": {"latency": DT, "latency_min": DT},
    "window-dt": {"latency": DT},
    "state-error": {"state_error": SENSOR},
    "window-and-error": {"latency": DT, "state_error": SENSOR},
}


@pytest.mark.parametrize("name", sorted(LOOPS))
def test_the_deployed_bound_is_sound_for_the_shipped_parameters(name):
    filt = robust_filter(Quadrotor2D(), **LOOPS[name])
    rep = check_deployed_soundness(filt, np.random.default_rng(1), states=40, draws=16)
    assert rep["samples"] == 640 and rep["bounded"] > 200
    assert rep["start_box_misses"] == rep["next_box_misses"] == 0
    assert rep["bound_violations"] == rep["envelope_violations"] == 0
    assert rep["worst_gap"] < 0.0


@pytest.mark.parametrize(
    "model_loop, plant_loop",
    [
        ({"state_error": SENSOR}, {"latency": DT}),  # the box omits the latency
        ({"latency": DT, "latency_min": DT}, {"latency": DT, "latency_min": 0.0}),  # the window
        ({"latency": DT}, {"latency": DT, "state_error": SENSOR}),  # the measurement error
    ],
    ids=["omits-latency", "omits-window", "omits-state-error"],
)
def test_the_check_catches_a_box_that_omits_part_of_the_loop(model_loop, plant_loop):
    """A filter checked against a loop it does not model: true states leave its boxes and the
    true successor's W exceeds its bound."""
    filt = robust_filter(Quadrotor2D(), **model_loop)
    rep = check_deployed_soundness(
        filt, np.random.default_rng(2), states=40, draws=16, **plant_loop
    )
    assert rep["start_box_misses"] > 0 and rep["next_box_misses"] > 0
    assert rep["bound_violations"] > 0 and rep["worst_gap"] > 0.0


def test_a_bound_that_drops_the_box_is_caught():
    """The successor bound taken at the box's centre only (its widths ignored): sound boxes,
    but the true successor's W exceeds the bound."""
    filt = robust_filter(Quadrotor2D(), latency=DT)
    sv = filt.cert.successor_value
    filt.cert.successor_value = lambda x, t, m, err=None: sv(x, t, m)
    rep = check_deployed_soundness(filt, np.random.default_rng(3), states=40, draws=16)
    assert rep["start_box_misses"] == 0
    assert rep["bound_violations"] > 0 and rep["worst_gap"] > 0.0


def test_the_simulated_step_switches_at_the_latency():
    """``simulate_deployed_step``: latency 0, the command starts at the measurement; latency
    dt, at the next measurement; the successor is the command held for dt from there."""
    model = Quadrotor2D()
    rng = np.random.default_rng(4)
    x0 = robust_filter(model).sample_certified(rng, 3)
    p1, p2, u = (rng.uniform(0, 2, (3, 2)) for _ in range(3))
    lat = np.array([0.0, DT, 1.5 * DT])
    nxt, start, succ = simulate_deployed_step(model, x0, (p1, p2), u, lat, True, substeps=40)
    np.testing.assert_allclose(start[0], x0[0], atol=1e-15)
    np.testing.assert_allclose(start[1], nxt[1], atol=1e-12)
    ref = simulate_step(model, start, u, substeps=40)
    np.testing.assert_allclose(succ, ref, rtol=1e-12, atol=1e-12)
    mid = simulate_step(model, x0[2], p2[2], dt=0.5 * DT, substeps=40)
    np.testing.assert_allclose(nxt[2], simulate_step(model, mid, p1[2], dt=0.5 * DT, substeps=40))


def test_existence_on_the_edge_of_the_deployed_set():
    """From every edge state the sensor error alone leaves (box in S), the search finds a
    certified input; with a known latency of one step almost everywhere (measured: the gap is
    the look-ahead's, see docs/deployed-loop.md)."""
    rng = np.random.default_rng(5)
    for loop, least in (({"state_error": SENSOR}, 1.0), ({"latency": DT, "latency_min": DT}, 0.85)):
        filt = robust_filter(Quadrotor2D(), **loop)
        xs, pend = deployed_layer(filt, rng, 600)
        assert len(xs) > 60 and pend.shape == (len(xs), 2, 2)
        boxes = filt.deployed_boxes(xs, [pend[:, 0], pend[:, 1]])
        assert np.all(filt.cert.box_contains(boxes.centre, boxes.half))
        rep = check_deployed_existence(filt, xs, pend)
        assert rep["points"] == len(xs) and rep["feasible"] >= least * rep["points"]


def test_the_report_and_its_bad_input():
    filt = robust_filter(Quadrotor2D(), latency=DT, latency_min=DT)
    rep = check_deployed_validity(filt, np.random.default_rng(6), states=10, draws=8, layer=200)
    assert rep.sound and rep.samples == 80 and 0 < rep.points
    assert 0.0 <= rep.summary()["existence"] <= 1.0
    text = format_deployed_report(rep)
    assert "SOUND on the draws" in text and "existence" in text
    with pytest.raises(ValueError, match="latency or state_error"):
        check_deployed_validity(robust_filter(Quadrotor2D()))


def test_verify_check_barrier_covers_the_deployed_certificate(tmp_path, capsys):
    """``dobcbf verify --state-error E --check-barrier --no-sweep``: the deployed check, its
    summary in the JSON; the ideal-loop-only flags are refused by name."""
    import json

    from dobcbf.cli import main

    err = ",".join(map(str, SENSOR))
    argv = f"verify --state-error {err} --check-barrier --no-sweep --out".split()
    assert main([*argv, str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "deployed validity" in text and "SOUND on the draws" in text
    (path,) = tmp_path.glob("summary-*.json")
    val = json.loads(path.read_text())["validity"]
    assert val["sound"] and val["points"] > 0 and val["existence"] == 1.0
    assert json.loads(path.read_text())["results"] == []
    argv = "verify --latency 0.01 --disturbance loss60 --check-barrier --out".split()
    assert main([*argv, str(tmp_path)]) != 0
    assert "drop --disturbance" in capsys.readouterr().err
