"""The C port of the deployed loop (fmu_src/src/loop_bounds.c, robust.c) against
dobcbf.loop_bounds / dobcbf.robust: interval boxes, the box successor and containment, the
deployed decision with its look-ahead, the class monitor, recovery and the step's state machine
(random boxes, states, pending commands and loops; 1e-9, relative where large)."""

from __future__ import annotations

import numpy as np
import pytest
from qp_lib import CRobustDeployed, CRobustStepper

from dobcbf import loop_bounds as lb
from dobcbf.models import Quadrotor2D
from dobcbf.robust import filter_inputs, robust_filter
from dobcbf.verify import quadrotor_disturbance

DT = 0.01
TOL = {"rtol": 1e-9, "atol": 1e-12}
LOOPS = {
    "jacobi": {"latency": DT, "latency_min": DT},
    "up_to_dt": {"latency": DT},
    "two_steps": {"latency": 2 * DT, "latency_min": 0.5 * DT},
    "state_error": {"state_error": [1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2]},
    "both": {"latency": DT, "state_error": [1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2]},
}


@pytest.fixture(scope="module", params=sorted(LOOPS))
def pair(fmu_build, request):
    filt = robust_filter(Quadrotor2D(), **LOOPS[request.param])
    return filt, CRobustDeployed(fmu_build.qp_library, filt)


def _boxes(rng, n):
    c = np.column_stack(
        [
            rng.uniform(-0.8, 0.8, (n, 2)),
            rng.uniform(-0.6, 0.6, n),
            rng.uniform(-3, 3, (n, 2)),
            rng.uniform(-8, 8, n),
        ]
    )
    e = rng.uniform(0, 1, (n, 6)) * np.array([0.01, 0.01, 0.05, 0.1, 0.1, 2.0])
    return c, e


def test_interval_boxes_agree(pair):
    filt, c = pair
    model, rng, n = filt.model, np.random.default_rng(11), 400
    cls = filt.loop.disturbance_bounds()
    ctr, e = _boxes(rng, n)
    u = rng.uniform(-0.2, 2.2, (n, 3, 2))
    tm = np.stack([u[..., 0] + u[..., 1], u[..., 1] - u[..., 0]], -1)  # (n, 3, 2)
    lat = filt.loop.window
    for k in range(n):
        lo, hi = ctr[k] - e[k], ctr[k] + e[k]
        s = sorted(rng.uniform(0, 2 * DT, 2))
        want = lb.hold_box(model, lo, hi, *tm[k, 0], (s[0], s[1]), *cls)
        np.testing.assert_allclose(c.hold_box(lo, hi, *tm[k, 0], s), want, **TOL)
        got = c.hold_box(lo, hi, *tm[k, 0], (0.0, s[1]))
        want = lb.hold_box(model, lo, hi, *tm[k, 0], (0.0, s[1]), *cls)
        np.testing.assert_allclose(got, want, **TOL)
        sw = sorted(rng.uniform(0, DT, 2))
        got = c.two_phase_box(lo, hi, tm[k, 0], tm[k, 1], sw)
        want = lb.two_phase_box(model, lo, hi, tuple(tm[k, 0]), tuple(tm[k, 1]), sw, *cls)
        np.testing.assert_allclose(got, want, **TOL)
        pend = [tuple(tm[k, 1]), tuple(tm[k, 2])]
        got = c.command_start_box(lo, hi, pend, lat)
        want = lb.command_start_box(model, lo, hi, pend, lat, *cls)
        np.testing.assert_allclose(got, want, **TOL)
        got = c.next_measurement_box(lo, hi, tm[k, 0], pend, lat)
        want = lb.next_measurement_box(model, lo, hi, tuple(tm[k, 0]), pend, lat, *cls)
        np.testing.assert_allclose(got, want, **TOL)


def test_box_successor_containment_and_command_box_agree(pair):
    filt, c = pair
    cert, rng, n = filt.cert, np.random.default_rng(12), 3000
    ctr, e = _boxes(rng, n)
    e *= rng.uniform(0, 0.3, (n, 1))
    T, M = rng.uniform(0.0, 4.0, n), rng.uniform(-0.5, 0.5, n)
    want = cert.successor_value(ctr, T, M, err=e)
    got = np.array([c.box_successor_value(x, h, t, m) for x, h, t, m in zip(ctr, e, T, M)])
    assert np.array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    assert fin.sum() > 300
    np.testing.assert_allclose(got[fin], want[fin], **TOL)
    want = cert.box_contains(ctr, e)
    got = np.array([c.box_contains(x, h) for x, h in zip(ctr, e)])
    assert np.array_equal(got, want) and 0 < got.sum() < n
    want = cert.box_envelope(ctr[:, 2], ctr[:, 5], e[:, 2], e[:, 5])
    got = [c.box_envelope(x[2], x[5], h[2], h[5]) for x, h in zip(ctr, e)]
    np.testing.assert_allclose(got, want, **TOL)
    pend = rng.uniform(0, 2, (n, 2, 2))
    for k in range(200):
        bx = filt.deployed_boxes(ctr[k][None], [pend[k, 0], pend[k, 1]])
        got = c.command_box(ctr[k], pend[k])
        np.testing.assert_allclose(got[0], bx.centre[0], **TOL)
        np.testing.assert_allclose(got[1], bx.half[0], **TOL)


def test_deployed_decisions_agree(pair):
    """filter_inputs with boxes (look-ahead included) for one state at a time, on certified
    starts and random states, with random commands in the pipeline."""
    filt, c = pair
    rng = np.random.default_rng(13)
    n_cert, n_rand = 150, 150
    xs = np.vstack(
        [filt.sample_certified(rng, n_cert, speed=1.0, tilt=0.3, rate=2.0), _boxes(rng, n_rand)[0]]
    )
    hover = filt.model.hover_thrust
    pend = hover + rng.uniform(-0.05, 0.05, (len(xs), 2, 2))
    pend[n_cert // 2 : n_cert] = rng.uniform(0, 2, (n_cert - n_cert // 2, 2, 2))
    u_rl = rng.uniform(-0.5, 2.5, (len(xs), 2))
    u_rl[: n_cert // 2] = hover + rng.uniform(-0.02, 0.02, (n_cert // 2, 2))  # mostly passes
    seen = {}
    for x, p, u in zip(xs, pend, u_rl):
        bx = filt.deployed_boxes(x[None], [p[0], p[1]])
        u_ref, st_ref, sl_ref = filter_inputs(filt, bx.centre, u[None], boxes=bx)
        status, got, slack = c.filter_deployed(x, p, u)
        assert status == st_ref[0], (x, p, u)
        np.testing.assert_allclose(got, u_ref[0], **TOL)
        assert slack == pytest.approx(sl_ref[0], rel=1e-9, abs=1e-12) or slack == sl_ref[0]
        seen[status] = seen.get(status, 0) + 1
    assert seen.get("unchanged", 0) > 20 and seen.get("solved", 0) > 20, seen
    assert seen.get("infeasible_relaxed", 0) > 5, seen


def test_class_monitor_and_recovery_agree(pair):
    filt, c = pair
    rng = np.random.default_rng(14)
    gam = np.array([0, 0, 0, 0.3, 1.0, 150.0])
    flags = []
    for _ in range(2000):
        x = _boxes(rng, 1)[0][0]
        u = rng.uniform(0, 2, 2)
        d_hat = rng.normal(0, [0, 0, 0, 1.0, 2.0, 200.0])
        want = filt.class_consistency(x, d_hat, u, gam)
        got = c.class_consistency(x, d_hat, u, gam)
        assert got[0] == want[0]
        if want[0]:
            np.testing.assert_allclose(got[1], want[1], **TOL)
        flags.append(want[0])
        u_rl = rng.uniform(-0.5, 2.5, 2)
        got_u, got_s = c.recovery(x, u_rl)
        want_u, want_s = filt._recovery_command(x, u_rl)
        np.testing.assert_allclose(got_u, want_u, **TOL)
        assert got_s == pytest.approx(want_s, rel=1e-9, abs=1e-12) or got_s == want_s
    assert 200 < sum(flags) < 1800


@pytest.mark.parametrize("loop", ["jacobi", "state_error", "both"])
@pytest.mark.parametrize("loss", [0.1, 0.6], ids=["in_class", "out_of_class"])
def test_step_state_machine_agrees_in_closed_loop(fmu_build, loss, loop):
    """RobustQuadrotorFilter.step against robust_step, lock-step over a closed loop with one
    step of latency and/or measurements within state_error (the estimate and its bound handed
    to C): pipeline, observer input lag, monitor (with state_error its window over the last
    steps), latch and recovery. In class the monitor stays quiet, out of class it latches."""
    from dobcbf.deployed import delayed_step, measure

    filt = robust_filter(Quadrotor2D(), **LOOPS[loop])
    c = CRobustStepper(CRobustDeployed(fmu_build.qp_library, filt), [filt.model.hover_thrust] * 2)
    obs = filt.observer
    model = Quadrotor2D(thrust_loss=loss)
    rng = np.random.default_rng(15)
    lat = filt.latency
    x = filt.sample_certified(rng, 1, speed=0.5, tilt=0.2, rate=1.0)[0]
    filt.reset(x)
    cmds = [np.full(2, model.hover_thrust)] * 3
    seen = set()
    dist = quadrotor_disturbance(
        model,
        {"thrust_loss": np.array([loss]), "drag": np.array([0.1]), "wind": np.array([[0.3, 0.0]])},
    )
    for k in range(150):
        u_rl = rng.uniform(0, 2, 2) if k % 20 < 10 else np.array([2.0, 0.0])
        u_obs = c.observed_input()
        want_obs = filt._observed_input()
        assert (u_obs is None) == (want_obs is None)
        if u_obs is not None:
            np.testing.assert_array_equal(u_obs, want_obs)
        y = measure(x, filt.state_error, rng)
        u, info = filt.step(y, u_rl)
        gam = obs.bound_vector(obs.t)
        got, cinfo = c.step(y, u_rl, info["d_hat"], gam, u_obs, obs.a, obs.T)
        np.testing.assert_allclose(got, u, **TOL)
        for key in ("status", "disturbance_in_class", "out_of_class"):
            assert cinfo[key] == info[key], (k, key)
        seen.add(info["status"])
        cmds = [u, cmds[0], cmds[1]]
        x = delayed_step(model, x[None], [v[None] for v in cmds], lat, dist)[0]
    assert ("out_of_class" in seen) == (loss > 0.25), seen
