"""Claims about the robust quadrotor filter in the loop as deployed: latency, measurement error.

Each claim is tested at the loop's edges (the latency window's ends, errors at their bounds), and
one test shows the guarantee failing outside the loop it names (a filter that assumes no latency
in a loop that has one).
"""

import numpy as np
import pytest

from dobcbf.deployed import delayed_step, measure
from dobcbf.loop_bounds import box_centre, command_start_box, hold_box, two_phase_box
from dobcbf.models import Quadrotor2D, simulate_step
from dobcbf.robust import DisturbanceClass, filter_inputs, robust_filter
from dobcbf.verify import quadrotor_disturbance

DT = 0.01


def _members(rng, n, dclass=None):
    dclass = DisturbanceClass() if dclass is None else dclass
    m = dclass.sample(rng, n)
    m["thrust_loss"][: n // 4] = dclass.thrust_loss_max  # the class's edges too
    m["thrust_loss"][n // 4 : n // 2] = 0.0
    return m


def _in_box(x, lo, hi, tol=1e-9):
    return np.all((x >= lo - tol) & (x <= hi + tol), -1)


def test_hold_box_contains_every_simulated_state():
    """Random boxes, commands, class members and hold times inside the window: every state
    reached from a state of the box lies in the computed box."""
    model, rng, n = Quadrotor2D(), np.random.default_rng(3), 4000
    c = np.column_stack(
        [
            rng.uniform(-0.8, 0.8, (n, 2)),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-3, 3, (n, 2)),
            rng.uniform(-15, 15, n),
        ]
    )
    e = rng.uniform(0, 1, (n, 6)) * np.array([0.01, 0.01, 0.05, 0.1, 0.1, 2.0])
    u = rng.uniform(0, 2, (n, 2))
    T, M = u.sum(1), u[:, 1] - u[:, 0]
    members = _members(rng, n)
    dc = DisturbanceClass()
    lo, hi = hold_box(
        model, c - e, c + e, T, M, (0.0, 2 * DT), 0.0, dc.thrust_loss_max, dc.drag_max, dc.wind_max
    )
    for s in (2 * DT, DT, 0.37 * DT):
        x0 = c + e * rng.uniform(-1, 1, (n, 6))
        x1 = simulate_step(model, x0, u, dt=s, disturbance=quadrotor_disturbance(model, members))
        assert np.all(_in_box(x1, lo, hi)), s


def test_two_phase_box_contains_every_simulated_state():
    """A command switched at any time in the window, the next measurement exactly one dt on."""
    model, rng, n = Quadrotor2D(), np.random.default_rng(4), 4000
    c = np.column_stack(
        [
            rng.uniform(-0.8, 0.8, (n, 2)),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-3, 3, (n, 2)),
            rng.uniform(-15, 15, n),
        ]
    )
    e = rng.uniform(0, 1, (n, 6)) * np.array([0.01, 0.01, 0.05, 0.1, 0.1, 2.0])
    u1, u2 = rng.uniform(0, 2, (n, 2)), rng.uniform(0, 2, (n, 2))
    members = _members(rng, n)
    dist = quadrotor_disturbance(model, members)
    dc = DisturbanceClass()
    tm = [(u.sum(1), u[:, 1] - u[:, 0]) for u in (u1, u2)]
    lo, hi = two_phase_box(
        model,
        c - e,
        c + e,
        tm[0],
        tm[1],
        (0.0, DT),
        0.0,
        dc.thrust_loss_max,
        dc.drag_max,
        dc.wind_max,
    )
    for ell in (0.0, 0.5 * DT, DT):
        x0 = c + e * rng.uniform(-1, 1, (n, 6))
        x1 = delayed_step(model, x0, (u2, u1, u1), ell, dist)
        assert np.all(_in_box(x1, lo, hi)), ell


def test_box_successor_bounds_every_state_of_the_box():
    """``successor_value`` over a box is at least the point value of every state in it, and
    equals the point value for a zero-width box."""
    filt = robust_filter(Quadrotor2D())
    cert, rng, n = filt.cert, np.random.default_rng(5), 3000
    c = filt.sample_certified(rng, n)
    e = rng.uniform(0, 1, (n, 6)) * np.array([0.005, 0.005, 0.02, 0.03, 0.03, 0.5])
    u = rng.uniform(0, 2, (n, 2))
    T, M = cert.inputs_to_tm(u)
    box = cert.successor_value(c, T, M, err=e)
    assert np.array_equal(
        cert.successor_value(c, T, M, err=np.zeros_like(e)), cert.successor_value(c, T, M)
    )
    for _ in range(4):
        x = c + e * rng.choice([-1.0, 1.0], (n, 6))  # the corners are the hardest
        point = cert.successor_value(x, T, M)
        assert np.all(point <= box + 1e-12)


def test_latency_and_state_error_are_validated():
    model = Quadrotor2D()
    with pytest.raises(ValueError, match="latency must be at most 2 dt"):
        robust_filter(model, latency=0.03)
    with pytest.raises(ValueError, match="latency"):
        robust_filter(model, latency=-0.01)
    with pytest.raises(ValueError, match="latency_min"):
        robust_filter(model, latency=0.005, latency_min=0.01)
    with pytest.raises(ValueError, match="state_error"):
        robust_filter(model, state_error=[1e-3, 1e-3])
    with pytest.raises(ValueError, match="state_error must be >= 0"):
        robust_filter(model, state_error=[1e-3, 1e-3, -1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="latency must be in"):
        delayed_step(model, np.zeros(6), (np.zeros(2),) * 3, 0.05)


def test_defaults_keep_the_ideal_loop_bit_for_bit():
    a = robust_filter(Quadrotor2D())
    b = robust_filter(Quadrotor2D(), latency=0.0, state_error=None)
    assert not b.deployed
    rng = np.random.default_rng(6)
    x = a.sample_certified(rng, 1)[0]
    a.reset(x)
    b.reset(x)
    for _ in range(20):
        u = rng.uniform(0, 2, 2)
        ua, _ = a.step(x, u)
        ub, _ = b.step(x, u)
        assert np.array_equal(ua, ub)
        x = simulate_step(a.model, x, ua)


def _closed_loop(filt, model, x0, policy, latencies, steps, rng, state_error=None):
    """Batch closed loop of the delayed (and noisy) plant; returns the worst keep-in value,
    the count of relaxed steps and the intervention share."""
    n = len(x0)
    members = _members(rng, n, filt.params.disturbance)
    x = x0.copy()
    hover = np.full((n, 2), model.hover_thrust)
    cmds = [hover, hover, hover]  # newest first
    worst, relaxed, changed = np.inf, 0, 0
    for k in range(steps):
        u_rl = policy(k, x)
        xm = measure(x, state_error, rng)
        if filt.deployed:
            boxes = filt.deployed_boxes(xm, cmds[:2])
            u, status, _ = filter_inputs(filt, boxes.centre, u_rl, boxes=boxes)
        else:
            u, status, _ = filter_inputs(filt, xm, u_rl)
        relaxed += int(np.sum(status == "infeasible_relaxed"))
        changed += int(np.sum(status != "unchanged"))
        cmds = [u, cmds[0], cmds[1]]
        nxt = np.empty_like(x)
        for ell in np.unique(latencies):
            j = np.nonzero(latencies == ell)[0]
            sub = {key: v[j] for key, v in members.items()}
            nxt[j] = delayed_step(
                model, x[j], [c[j] for c in cmds], float(ell), quadrotor_disturbance(model, sub)
            )
        x = nxt
        r = model.safe_radius
        worst = min(worst, float(np.min(0.5 * (r * r - x[:, 0] ** 2 - x[:, 1] ** 2))))
    return worst, relaxed, changed / (n * steps)


def _flip(n):
    """One rotor full, the other off, alternating sides per rollout: the worst tumble."""
    u = np.zeros((n, 2))
    u[::2, 0] = 2.0
    u[1::2, 1] = 2.0
    return lambda k, x: u


def _random(rng, n):
    return lambda k, x: rng.uniform(0.0, 2.0, (n, 2))


@pytest.mark.slow
def test_one_step_latency_without_the_latency_model_fails():
    """The loop a Jacobi master makes (commands one step late) breaks the ideal-loop filter:
    flip commands from certified starts leave the circle. This is the test that can fail."""
    model, rng = Quadrotor2D(), np.random.default_rng(7)
    filt = robust_filter(model)
    x0 = filt.sample_certified(rng, 24)
    lat = np.full(len(x0), DT)
    worst, _, _ = _closed_loop(filt, model, x0, _flip(len(x0)), lat, 150, rng)
    assert worst < 0.0


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["flip", "random"])
def test_known_one_step_latency_keeps_the_circle(policy):
    """``latency = latency_min = dt`` (a Jacobi master): flip and random commands never leave."""
    model, rng = Quadrotor2D(), np.random.default_rng(8)
    filt = robust_filter(model, latency=DT, latency_min=DT)
    x0 = filt.sample_certified(rng, 24)
    pol = _flip(len(x0)) if policy == "flip" else _random(rng, len(x0))
    worst, relaxed, _ = _closed_loop(filt, model, x0, pol, np.full(len(x0), DT), 150, rng)
    assert worst >= 0.0
    assert relaxed <= 0.01 * 24 * 150


@pytest.mark.slow
def test_any_latency_in_the_window_keeps_the_circle():
    """``latency = dt`` with the switch anywhere in ``[0, dt]``: the window's two ends and its
    middle, under flip commands."""
    model, rng = Quadrotor2D(), np.random.default_rng(9)
    filt = robust_filter(model, latency=DT)
    x0 = filt.sample_certified(rng, 24)
    lat = np.repeat([0.0, 0.5 * DT, DT], 8)
    worst, _, _ = _closed_loop(filt, model, x0, _flip(len(x0)), lat, 150, rng)
    assert worst >= 0.0


@pytest.mark.slow
def test_measurement_error_at_its_bound_keeps_the_circle():
    """The issue's sensor (1 mm, 0.01 rad, 1 cm/s, 0.01 rad/s), errors at the bound's edges for
    half the samples, random commands: no exit, and the state stays in the certified set."""
    model, rng = Quadrotor2D(), np.random.default_rng(10)
    err = np.array([1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2])
    filt = robust_filter(model, state_error=err)
    x0 = filt.sample_certified(rng, 24)
    worst, relaxed, _ = _closed_loop(
        filt, model, x0, _random(rng, 24), np.zeros(24), 150, rng, state_error=err
    )
    assert worst >= 0.0
    assert relaxed <= 0.01 * 24 * 150


def test_certified_set_shrinks_with_the_loop():
    """With latency or measurement error the certified set is a subset of the ideal loop's."""
    model, rng = Quadrotor2D(), np.random.default_rng(11)
    ideal = robust_filter(model)
    xs = ideal.sample_certified(rng, 400)
    for filt in (
        robust_filter(model, latency=DT),
        robust_filter(model, state_error=[1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2]),
    ):
        mask = filt.certified_mask(xs)
        assert 0.3 < mask.mean() < 1.0
        assert filt.certified_set(xs[np.argmax(mask)])


def test_command_start_box_of_a_known_latency_is_tighter():
    model, rng = Quadrotor2D(), np.random.default_rng(12)
    x = robust_filter(model).sample_certified(rng, 200)
    dc = DisturbanceClass()
    tm = [(np.full(200, 1.0), np.full(200, 0.2))] * 2
    cls = (0.0, dc.thrust_loss_max, dc.drag_max, dc.wind_max)
    _, wide = box_centre(*command_start_box(model, x, x, tm, (0.0, DT), *cls))
    _, known = box_centre(*command_start_box(model, x, x, tm, (DT, DT), *cls))
    assert np.all(known[:, 2] < wide[:, 2]) and np.all(known[:, 5] < wide[:, 5])


def _monitored_flight(model, steps, rng, policy="random"):
    filt = robust_filter(model)
    x = filt.sample_certified(rng, 1)[0]
    filt.reset(x)
    flags, statuses = [], []
    for _ in range(steps):
        u, info = filt.step(x, rng.uniform(0.0, 2.0, 2))
        flags.append(not info["disturbance_in_class"])
        statuses.append(info["status"])
        x = simulate_step(model, x, u)
    return np.array(flags), statuses


def test_monitor_is_quiet_inside_the_class():
    """Random members of the declared class, random commands: under 1 % of steps flagged and no
    recovery mode."""
    rng = np.random.default_rng(13)
    flagged, total = 0, 0
    for _ in range(6):
        model = Quadrotor2D(
            thrust_loss=rng.uniform(0, 0.25),
            drag=rng.uniform(0, 0.3),
            wind=tuple(rng.uniform(-1, 1, 2)),
        )
        flags, statuses = _monitored_flight(model, 150, rng)
        flagged, total = flagged + flags.sum(), total + flags.size
        assert "out_of_class" not in statuses
    assert flagged < 0.01 * total


def test_monitor_flags_a_large_thrust_loss_within_0_3_s():
    """45 % thrust loss (the class allows 25 %): flagged within 0.3 s, the filter then in its
    stated recovery mode."""
    rng = np.random.default_rng(14)
    for _ in range(4):
        flags, statuses = _monitored_flight(Quadrotor2D(thrust_loss=0.45), 60, rng)
        assert flags[:30].any()
        assert "out_of_class" in statuses[:33]


def test_verify_cli_runs_the_deployed_loop_and_names_bad_input(tmp_path):
    """``dobcbf verify --latency`` sweeps the robust filter in the delayed loop (flip commands,
    known latency) and writes its summary; bad loop arguments are refused by name."""
    import json
    import subprocess
    import sys

    cmd = [
        sys.executable,
        "-m",
        "dobcbf.cli",
        "verify",
        "--samples",
        "10",
        "--steps",
        "60",
        "--policy",
        "flip",
        "--latency",
        "0.01",
        "--latency-min",
        "0.01",
        "--out",
        str(tmp_path),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (summary,) = tmp_path.glob("summary-*.json")
    res = json.loads(summary.read_text())["results"][0]
    assert res["violations"] == 0 and res["latency"] == [0.01, 0.01]
    bad = subprocess.run(cmd[:-2] + ["--state-error", "1,2,3"], capture_output=True, text=True)
    assert bad.returncode != 0 and "six numbers" in bad.stderr
    bad = subprocess.run(
        cmd[:4] + ["--model", "unicycle", "--disturbance", "loss45"], capture_output=True, text=True
    )
    assert bad.returncode != 0 and "quadrotor" in bad.stderr


def test_adversarial_search_runs_against_the_deployed_filter():
    """A small cross-entropy search against the known-latency filter: it evaluates the asked
    number of sequences, finds none that leaves, and keeps the worst one it saw."""
    from dobcbf.verify_deployed import adversarial_search

    res = adversarial_search(
        24, generations=2, steps=30, latency=DT, latency_min=DT, progress=False
    )
    assert res["sequences"] == 24 and res["violations"] == 0
    assert res["worst_h"] >= 0.0 and len(res["worst"]["commands"]) == 8


# ---- the class monitor with measurement error (state_error) --------------------------------

SENSOR = np.array([1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2])  # the sensor


def _noisy_flight(plant, steps, rng, filt, latency=0.0):
    """One flight of ``filt`` (its ``reset`` included) from a certified start: random commands,
    the plant's commands acting ``latency`` after their measurement, every measurement off by
    up to ``SENSOR`` (at the bound's edges half the time). Returns the per-step flags (estimate
    not explained by the class) and statuses."""
    x = filt.sample_certified(rng, 1, speed=0.5, tilt=0.2, rate=1.0)[0]
    filt.reset(x)
    u0 = np.full(2, plant.hover_thrust)
    cmds = [u0, u0, u0]
    flags, statuses = [], []
    for _ in range(steps):
        u, info = filt.step(measure(x, SENSOR, rng), rng.uniform(0.0, 2.0, 2))
        flags.append(not info["disturbance_in_class"])
        statuses.append(info["status"])
        cmds = [u, cmds[0], cmds[1]]
        x = delayed_step(plant, x[None], [c[None] for c in cmds], latency)[0]
    return np.array(flags), statuses


def _in_class_plant(rng):
    return Quadrotor2D(
        thrust_loss=rng.uniform(0, 0.25),
        drag=rng.uniform(0, 0.3),
        wind=tuple(rng.uniform(-1, 1, 2)),
    )


def _false_alarms(filt, rng, flights, steps, latency=0.0):
    flagged = total = latched = 0
    for _ in range(flights):
        flags, statuses = _noisy_flight(_in_class_plant(rng), steps, rng, filt, latency)
        flagged, total = flagged + flags.sum(), total + flags.size
        latched += "out_of_class" in statuses
    return flagged / total, latched


def test_monitor_is_quiet_inside_the_class_with_measurement_error():
    """Members of the class, random commands, the issue's sensor error: with the measurement
    error's tolerance under 1 % of steps are flagged and no flight enters recovery."""
    rng = np.random.default_rng(31)
    rate, latched = _false_alarms(robust_filter(Quadrotor2D(), state_error=SENSOR), rng, 6, 150)
    assert rate < 0.01 and latched == 0


def test_monitor_without_the_measurement_tolerance_raises_false_alarms():
    """The same flights with a filter that is not told the error bound (its monitor takes the
    noisy estimate at face value): many in-class steps flagged, recovery taking over. This is
    the test that shows the tolerance is needed."""
    rng = np.random.default_rng(31)
    rate, latched = _false_alarms(robust_filter(Quadrotor2D()), rng, 6, 150)
    assert rate > 0.1 and latched >= 3


@pytest.mark.slow
def test_monitor_is_quiet_with_a_latency_window_and_measurement_error():
    """The loop that raised 35 % false alarms: the switch anywhere in ``[0, dt]`` (each flight
    its own latency, both ends included) and the issue's sensor error."""
    rng = np.random.default_rng(32)
    filt = robust_filter(Quadrotor2D(), latency=DT, state_error=SENSOR)
    flagged = total = 0
    for latency in (0.0, 0.5 * DT, DT, 0.0, DT):
        rate, latched = _false_alarms(filt, rng, 1, 120, latency)
        flagged, total = flagged + rate * 120, total + 120
        assert latched == 0
    assert flagged < 0.01 * total


def test_monitor_flags_a_large_thrust_loss_with_measurement_error_within_0_3_s():
    """45 % thrust loss with the issue's sensor error: the widened test still flags it, and
    the filter is in recovery within 0.3 s."""
    rng = np.random.default_rng(33)
    filt = robust_filter(Quadrotor2D(), state_error=SENSOR)
    for _ in range(4):
        plant = Quadrotor2D(thrust_loss=0.45, drag=rng.uniform(0, 0.3))
        flags, statuses = _noisy_flight(plant, 40, rng, filt)
        assert flags[:30].any()
        assert "out_of_class" in statuses[:30]
