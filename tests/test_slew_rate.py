"""Slow actuators: outside the robust filter's claim, measured at its edge.

No filter models a slew limit (``DobCbfFilter.for_model`` refuses ``slew_rate``). The deployed
sweeps can put one in the plant (``dobcbf verify --slew-rate``); these tests check that plant
(the ramp is integrated within the step), that the guarantee fails at a slew rate the issue
measured (2 N/s) and that at a very fast one the sweep is the unlimited loop's, so the test can
fail both ways, and that the summary and the printed row say the loop is outside the claim.
"""

import json

import numpy as np
import pytest

from dobcbf.cli import main
from dobcbf.deployed import (
    check_slew_rate,
    delayed_step,
    slew_mean,
    slew_toward,
    slewed_batch,
    slewed_step,
)
from dobcbf.models import Quadrotor2D, simulate_step
from dobcbf.verify_deployed import deployed_tables, format_deployed_row, run_deployed_sweep

E = [1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2]
OUTSIDE = "outside: slew_rate not modelled"


def _batch(rng, n):
    x = np.column_stack(
        [
            rng.uniform(-0.5, 0.5, (n, 2)),
            rng.uniform(-0.3, 0.3, n),
            rng.uniform(-1.0, 1.0, (n, 3)),
        ]
    )
    return x, rng.uniform(0.0, 2.0, (n, 2)), [rng.uniform(0.0, 2.0, (n, 2)) for _ in range(3)]


def _fine_reference(model, x, a, cmds, latency, rate, pieces=1000):
    """The slewed period by brute force: the actuator sampled at the middle of each of
    ``pieces`` short pieces and held there (converges to the continuous ramp)."""
    dt = model.dt
    if latency <= dt:
        segments = [(cmds[1], latency), (cmds[0], dt - latency)]
    else:
        segments = [(cmds[2], latency - dt), (cmds[1], 2 * dt - latency)]
    total = np.zeros_like(a)
    for u, d in segments:
        n = int(round(pieces * d / dt))
        for k in range(n):
            um = slew_toward(a, u, rate, (k + 0.5) * d / n)
            x = simulate_step(model, x, um, dt=d / n, substeps=1)
            total += um * d / n
        if n:
            a = slew_toward(a, u, rate, d)
    return x, a, total / dt


@pytest.mark.parametrize("latency", [0.0, 0.004, 0.015])
def test_the_ramp_is_integrated_within_the_step(latency):
    """Against a brute-force integration of the continuous ramp: the state to 1e-5, the
    actuators' end exactly and their mean over the period to 1e-7; holding the actuators'
    value at the step's start instead (a ramp seen only at step boundaries) is 100x further off."""
    model, rng = Quadrotor2D(), np.random.default_rng(4)
    x, a, cmds = _batch(rng, 24)
    for rate in (2.0, [3.0, 50.0]):
        r = check_slew_rate(rate, 2)
        xn, _, a_end, a_mean = slewed_step(model, x, a, cmds, latency, rate)
        x_ref, a_ref, mean_ref = _fine_reference(model, x, a, cmds, latency, r)
        assert np.max(np.abs(xn - x_ref)) < 1e-5
        np.testing.assert_allclose(a_end, a_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a_mean, mean_ref, rtol=0, atol=1e-7)
        held = simulate_step(model, x, a)  # the ramp only at step boundaries
        assert np.max(np.abs(held - x_ref)) > 100 * np.max(np.abs(xn - x_ref))


def test_unlimited_slew_is_the_delayed_loop():
    """As the rate grows the slewed plant becomes the one without a limit (also at the switch),
    and the batch groups rows by latency as :func:`delayed_batch` does."""
    model, rng = Quadrotor2D(), np.random.default_rng(5)
    x, a, cmds = _batch(rng, 30)
    for latency in (0.0, 0.006, 0.012):
        want, want_sw = delayed_step(model, x, cmds, latency, return_switch=True)
        got, got_sw, a_end, _ = slewed_step(model, x, a, cmds, latency, 1e9)
        assert np.max(np.abs(got - want)) < 1e-4 and np.max(np.abs(got_sw - want_sw)) < 1e-4
        target = cmds[0] if latency < model.dt else cmds[1]
        np.testing.assert_allclose(a_end, target, atol=1e-12)
    lat = np.array([0.0, 0.006, 0.012])[np.arange(30) % 3]
    nxt, _, a_end, a_mean = slewed_batch(model, x, a, cmds, lat, 5.0, lambda j: True)
    for ell in (0.0, 0.006, 0.012):
        j = lat == ell
        one = slewed_step(model, x[j], a[j], [c[j] for c in cmds], ell, 5.0)
        np.testing.assert_array_equal(nxt[j], one[0])
        np.testing.assert_array_equal(a_mean[j], one[3])


def test_slew_mean_is_what_acts_in_the_commands_window():
    """The mean the filter is told (:func:`slew_mean`) is the plant's actuator mean over the
    period at latency 0, where a command's window is the period."""
    model, rng = Quadrotor2D(), np.random.default_rng(6)
    x, a, cmds = _batch(rng, 16)
    _, _, _, acted = slewed_step(model, x, a, cmds, 0.0, 4.0)
    np.testing.assert_allclose(acted, slew_mean(a, cmds[0], 4.0, model.dt), atol=1e-14)


@pytest.mark.parametrize(
    "bad", [0.0, -1.0, [1.0, 2.0, 3.0], float("nan"), float("inf"), "fast", [1.0, 0.0]]
)
def test_a_bad_slew_rate_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="slew_rate"):
        check_slew_rate(bad, 2)
    with pytest.raises(ValueError, match="slew_rate"):
        run_deployed_sweep("flip", 2, 2, progress=False, slew_rate=bad)


@pytest.mark.parametrize("loop", [{}, {"latency": 0.01, "latency_min": 0.01}])
def test_slow_actuators_break_the_guarantee(loop):
    """2 N/s, random commands from certified starts: the filter, which assumes thrust it can
    switch within a step, loses most rollouts (the issue: 200 of 200); without the limit the same
    starts and commands lose none. The summary says the loop is outside the claim."""
    runs = {
        rate: run_deployed_sweep("random", 30, 200, seed=3, progress=False, slew_rate=rate, **loop)
        for rate in (None, 2.0)
    }
    slow, free = runs[2.0], runs[None]
    assert free["violations"] == 0 and free["left_certified_set_at_switch"] == 0
    assert free["claim"] == "inside" and free["slew_rate"] is None
    assert slow["violations"] >= 15 and slow["worst_h"] < 0
    assert slow["left_certified_set_at_switch"] > 0
    assert slow["claim"] == OUTSIDE and slow["slew_rate"] == [2.0, 2.0]
    assert slow["actuator_lag_max"] > 1.0  # commands it could not follow
    row = format_deployed_row(slow)
    assert "OUTSIDE the filter's claim (slew_rate not modelled)" in row and "slew 2 N/s" in row
    assert "OUTSIDE" not in format_deployed_row(free)


@pytest.mark.parametrize("loop", [{}, {"latency": 0.01, "latency_min": 0.01}])
def test_very_fast_actuators_give_the_unlimited_sweep(loop):
    """At 1e6 N/s (a full-range swing in 2 us) the sweep is the one without a limit: no
    violation, no state outside S, the same decisions to within a step's rounding."""
    runs = {
        rate: run_deployed_sweep("flip", 30, 200, seed=3, progress=False, slew_rate=rate, **loop)
        for rate in (None, 1e6)
    }
    fast, free = runs[1e6], runs[None]
    assert fast["violations"] == free["violations"] == 0
    assert fast["left_certified_set_at_switch"] == free["left_certified_set_at_switch"] == 0
    assert fast["relaxed_steps"] == free["relaxed_steps"]
    assert abs(fast["intervention_rate"] - free["intervention_rate"]) < 0.01
    assert abs(fast["worst_h"] - free["worst_h"]) < 1e-3
    assert fast["actuator_lag_max"] < 1e-3
    assert fast["claim"] == OUTSIDE  # still outside: the filter does not know the limit


def test_slewed_sweeps_agree_between_backends():
    """The batched core, told through ``set_applied``, decides as the numpy reference given the
    same applied commands as its pending ones (a latency window reaching past dt, per-rotor
    rates, measurement error)."""
    got = {
        b: run_deployed_sweep(
            "random",
            12,
            40,
            seed=2,
            latency=0.015,
            latency_min=0.005,
            state_error=E,
            slew_rate=[2.0, 5.0],
            progress=False,
            backend=b,
        )
        for b in ("c", "python")
    }
    c, py = got["c"], got["python"]
    assert set(c) == set(py)
    for key in set(c) - {"sweep_seconds", "backend"}:
        if isinstance(py[key], str):  # the claim and other labels: the same words
            assert c[key] == py[key], key
        else:
            assert c[key] == pytest.approx(py[key], rel=1e-9, abs=1e-12), key
    assert c["intervention_rate"] > 0.1


def test_the_python_filter_cannot_be_told_per_rollout():
    with pytest.raises(ValueError, match="needs backend='c'.*set_applied"):
        run_deployed_sweep(
            "random", 2, 2, disturbance="loss45", slew_rate=2.0, progress=False, backend="python"
        )


def test_cli_slew_rate_reaches_summary_row_and_table(tmp_path, capsys):
    out = tmp_path / "slew"
    args = ["verify", "--samples", "6", "--steps", "60", "--policy", "random"]
    assert main([*args, "--slew-rate", "2,4", "--latency", "0.01", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "slew 2,4 N/s" in printed and "OUTSIDE the filter's claim" in printed
    (path,) = out.glob("summary-quadrotor2d-deployed-*.json")
    assert "slew2x4" in path.name
    data = json.loads(path.read_text())
    assert data["loop"]["slew_rate"] == [2.0, 4.0]
    (res,) = data["results"]
    assert res["slew_rate"] == [2.0, 4.0] and res["claim"] == OUTSIDE
    table = deployed_tables(tmp_path)
    (line,) = [ln for ln in table.splitlines() if "| random |" in ln]
    assert "| 2,4 |" in line and f"| {OUTSIDE} |" in line


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--model", "unicycle"], "apply to the quadrotor"),
        (["--adversarial", "10"], "adversarial search and --check-barrier"),
        (["--check-barrier", "--latency", "0.01"], "adversarial search and --check-barrier"),
    ],
)
def test_cli_refuses_slew_where_it_is_not_simulated(tmp_path, capsys, extra, message):
    args = ["verify", "--samples", "2", "--slew-rate", "10", *extra, "--out", str(tmp_path)]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("summary-*"))


@pytest.mark.parametrize("text", ["0", "-2", "1,2,3", "fast", "inf"])
def test_cli_refuses_a_bad_slew_rate(tmp_path, capsys, text):
    with pytest.raises(SystemExit):
        main(["verify", "--slew-rate", text, "--out", str(tmp_path)])
    assert "--slew-rate" in capsys.readouterr().err
