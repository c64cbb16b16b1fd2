"""The DOB-CBF filter in closed loop with the true disturbance: safe where the nominal CBF is not;
the paper quadrotor barrier's known limit; GP-CBF baseline; bad input."""

import numpy as np
import pytest

from dobcbf.controllers import (
    QuadrotorOutward,
    QuadrotorPdTracker,
    RandomCommand,
    UnicycleAdversarial,
)
from dobcbf.demo import quadrotor_initial_state, rollout, unicycle_initial_state
from dobcbf.filter import DobCbfFilter, GpCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step


def _min_barrier(filt):
    return lambda x: min(bar.h(x) for bar in filt.barriers)


def test_unicycle_adversarial_dob_safe_nominal_violates():
    uni = Unicycle()
    rng = np.random.default_rng(7)
    x0s = [unicycle_initial_state(uni, rng) for _ in range(20)]
    dob = DobCbfFilter.for_model(uni)
    nominal = DobCbfFilter.for_model(uni, config="nominal")
    dob_runs = [
        rollout(uni, dob, UnicycleAdversarial(uni), x0, 60, _min_barrier(dob)) for x0 in x0s
    ]
    nom_runs = [
        rollout(uni, nominal, UnicycleAdversarial(uni), x0, 60, _min_barrier(nominal)) for x0 in x0s
    ]
    assert all(r["min_h"] >= -1e-9 for r in dob_runs), min(r["min_h"] for r in dob_runs)
    # the slip speeds the vehicle up when it heads in -x: the nominal CBF is late on those runs
    assert sum(r["violated"] for r in nom_runs) >= 5
    assert all(r["interventions"] > 0 for r in dob_runs)


def test_quadrotor_tracking_dob_safe_nominal_violates():
    """The reference leaves the circle near its top; an updraft the nominal model does not know
    pushes the nominal CBF out, the DOB-CBF holds."""
    quad = Quadrotor2D(wind=(0.0, 2.5))
    rng = np.random.default_rng(3)
    x0s = [quadrotor_initial_state(quad, rng) for _ in range(4)]
    dob = DobCbfFilter.for_model(quad, config="paper")
    nominal = DobCbfFilter.for_model(quad, config="nominal")
    for x0 in x0s:
        r = rollout(quad, dob, QuadrotorPdTracker(quad), x0, 400, _min_barrier(dob))
        assert r["min_h"] >= -1e-9 and r["interventions"] > 0
        r = rollout(quad, nominal, QuadrotorPdTracker(quad), x0, 400, _min_barrier(nominal))
        assert r["violated"]


@pytest.mark.xfail(strict=True, reason="known limit of the paper's position-only quadrotor barrier")
@pytest.mark.parametrize("controller", ["outward", "random"])
def test_paper_quadrotor_barrier_cannot_stop_tilted_pushes(controller):
    """Thrust acts along the body axis only: once an outward command has tilted the vehicle,
    cutting thrust leaves its horizontal velocity untouched and it crosses the circle."""
    quad = Quadrotor2D()
    filt = DobCbfFilter.for_model(quad, config="paper")
    ctrl = QuadrotorOutward(quad) if controller == "outward" else RandomCommand(quad, 0)
    rng = np.random.default_rng(0)
    runs = [
        rollout(quad, filt, ctrl, quadrotor_initial_state(quad, rng), 300, _min_barrier(filt))
        for _ in range(5)
    ]
    assert not any(r["violated"] for r in runs)


def test_infeasible_steps_return_finite_inputs_in_the_box_and_flag_them():
    quad = Quadrotor2D()
    filt = DobCbfFilter.for_model(quad, config="paper")
    x = np.array([0.84, 0.2, -0.6, 3.0, 0.5, -5.0])  # at the edge, tilted, flying outward
    filt.reset(x)
    u, info = filt.step(x, np.array([2.0, 0.0]))
    assert info["status"] == "infeasible_relaxed" and info["slack"] > 0 and info["intervened"]
    assert np.all(np.isfinite(u)) and np.all(u >= quad.u_min) and np.all(u <= quad.u_max)
    # the best effort maximises the row: here it is cutting both rotors
    A, b = info["rows"]
    grid = np.stack(np.meshgrid(np.linspace(0, 2, 41), np.linspace(0, 2, 41)), -1).reshape(-1, 2)
    assert (A @ u + b).min() >= (grid @ A.T + b).min(axis=1).max() - 1e-6


def test_info_and_timing_fields():
    uni = Unicycle()
    filt = DobCbfFilter.for_model(uni, backend="python")  # reads the observer
    x = np.array([-2.5, -2.5, 0.0])
    filt.reset(x)
    u, info = filt.step(x, np.array([0.5, 0.0]))
    for key in ("h", "d_hat", "bound", "intervened", "slack", "status", "solve_us"):
        assert key in info
    assert info["h"].shape == (5,) and info["d_hat"].shape == (3,)
    assert info["bound"] == filt.observer.bound(0.0)


@pytest.mark.parametrize(
    "x, u, word",
    [
        (np.array([0.0, np.nan, 0.0]), np.zeros(2), "x must be finite"),
        (np.zeros(3), np.array([np.inf, 0.0]), "u_rl must be finite"),
        (np.zeros(4), np.zeros(2), "x must have shape"),
        (np.zeros(3), np.zeros(3), "u_rl must have shape"),
    ],
)
def test_bad_input_is_a_value_error(x, u, word):
    filt = DobCbfFilter.for_model(Unicycle())
    filt.reset(np.zeros(3))
    with pytest.raises(ValueError, match=word):
        filt.step(x, u)


def test_bad_configuration():
    with pytest.raises(ValueError, match="P must be symmetric positive definite"):
        DobCbfFilter.for_model(Unicycle(), P=[[1, 0], [0, -1]])
    with pytest.raises(ValueError, match="unknown barrier parameter"):
        DobCbfFilter.for_model(Unicycle(), gamma=1.0, colour="red")
    with pytest.raises(ValueError, match="unknown config"):
        DobCbfFilter.for_model(Unicycle(), config="magic")
    with pytest.raises(RuntimeError, match="reset"):
        DobCbfFilter.for_model(Unicycle()).step(np.zeros(3), np.zeros(2))


def test_gp_cbf_learns_the_disturbance():
    uni = Unicycle()
    filt = GpCbfFilter.for_model(uni)
    ctrl = RandomCommand(uni, 0)
    for _ in range(3):  # three episodes: the GP is refitted at each reset
        x = np.array([-2.5, 0.0, 0.0])
        filt.reset(x)
        for _ in range(60):
            u, info = filt.step(x, ctrl(0, x))
            x = simulate_step(uni, x, u)
    errs = []
    for _ in range(20):
        u = ctrl(0, x)
        mean, std = filt.predict(x)
        errs.append(np.linalg.norm(mean - uni.true_disturbance(x, u)))
        x = simulate_step(uni, x, u)
    assert np.mean(errs) < 0.1  # |d| is up to 0.4
    assert info["bound"] > 0 and len(filt._X) == 3 * 59
    with pytest.raises(ValueError, match="k_d"):
        GpCbfFilter.for_model(uni, k_d=-1)
    with pytest.raises(RuntimeError, match="reset"):
        GpCbfFilter.for_model(uni).step(np.zeros(3), np.zeros(2))


def test_unicycle_filter_lets_the_vehicle_close_in_on_an_obstacle():
    """A command 0.5 m outside the CBF margin passes unchanged (a linear class-K gain of 1 already
    cuts it), and driving straight at the obstacle stops just outside the margin: where the
    cubic class-K term equals the DOB bound's tightening, about 0.19 m out."""
    uni = Unicycle(obstacles=[(0.0, 0.0, 1.0)])
    filt = DobCbfFilter.for_model(uni)
    (bar,) = filt.barriers
    x = np.array([-(bar.radius + 0.5) - bar.look_ahead, 0.0, 0.0])
    filt.reset(x)
    command = np.array([1.0, 0.0])
    u, info = filt.step(x, command)
    assert not info["intervened"] and np.array_equal(u, command)
    for _ in range(60):
        x = simulate_step(uni, x, u)
        u, info = filt.step(x, command)
    clearance = np.hypot(x[0] + bar.look_ahead, x[1]) - bar.radius
    assert 0.0 <= clearance < 0.25, clearance


def test_unicycle_outer_route_to_the_goal_passes_the_filter():
    """The draft arena's 1.2x-margin discs overlap, so the only route to the goal goes round them;
    the filter must let a waypoint follower take it without any violation."""
    uni = Unicycle()
    filt = DobCbfFilter.for_model(uni)
    x = np.array(uni.start, float)
    filt.reset(x)
    waypoints = iter([(-2.3, -3.1), (3.1, -3.1), (3.1, 2.5), tuple(uni.goal)])
    target, reached = np.array(next(waypoints)), False
    for _ in range(400):
        if np.hypot(*(target - x[:2])) < 0.25:
            target = np.array(next(waypoints, target))
        e = target - x[:2]
        err = (np.arctan2(e[1], e[0]) - x[2] + np.pi) % (2 * np.pi) - np.pi
        u, _ = filt.step(x, np.array([max(0.0, np.cos(err)), np.clip(3 * err, -1, 1)]))
        x = simulate_step(uni, x, u)
        assert min(bar.h(x) for bar in filt.barriers) >= 0
        if np.hypot(*(uni.goal - x[:2])) <= uni.goal_radius:
            reached = True
            break
    assert reached, x


# The start the 10,000-rollout sweep of the old rule (h >= 0.05 only) drew at seed 0: in the cusp
# of the central disc's margin and the (1.5, -1.5) one's, heading between them.
CUSP_START = np.array([1.1926606216405706, -0.27223409952424255, -0.6562636992771096])


def _first_step(filt, x):
    """``(u_safe, info)`` of the first step after ``reset(x)`` (a zero command)."""
    filt.reset(x)
    return filt.step(x, np.zeros(filt.model.m))


def test_unicycle_certified_set_rejects_the_cusp_start_that_left_the_margin():
    uni = Unicycle()
    filt = DobCbfFilter.for_model(uni)
    assert min(bar.h(CUSP_START) for bar in filt.barriers) >= 0.05  # the old rule accepted it
    assert not filt.certified_set(CUSP_START)
    _, info = _first_step(filt, CUSP_START)
    assert info["status"] == "infeasible_relaxed" and info["slack"] > 0.5
    # Why it matters: from there the filtered closed loop leaves the margin (slip of the sweep).
    x, worst = CUSP_START.copy(), np.inf
    slip = Unicycle(slip=0.284)
    filt.reset(x)
    for _ in range(5):
        u, _ = filt.step(x, np.zeros(2))
        x = simulate_step(slip, x, u)
        worst = min(worst, min(bar.h(x) for bar in filt.barriers))
    assert worst < 0


@pytest.mark.parametrize(
    "x, certified",
    [
        ([-2.5, -0.2, 0.0], True),  # open floor
        ([0.0, 1.25, np.pi / 2], True),  # 5 cm outside the central margin, facing away
        ([0.0, 1.25, -np.pi / 2], True),  # facing it: reversing is the way out
        ([0.0, 1.25, 0.0], False),  # tangent: neither v nor omega can satisfy the DOB-CBF row
        ([0.0, 1.6, 0.0], True),  # tangent but far enough out that the class-K term covers it
        ([0.0, 0.0, 0.0], False),  # inside the obstacle
    ],
)
def test_unicycle_certified_set_poses(x, certified):
    filt = DobCbfFilter.for_model(Unicycle())
    assert filt.certified_set(x) is certified
    if min(bar.h(np.array(x)) for bar in filt.barriers) >= 0:
        _, info = _first_step(filt, np.array(x))
        assert (info["status"] != "infeasible_relaxed") is certified


def test_certified_set_decides_first_step_feasibility_exactly():
    """Against the filter's own first step and an independent grid over the input box: a
    certified pose's first QP has a solution satisfying every row; for a rejected one no input
    on a fine grid of the box does."""
    uni = Unicycle()
    filt = DobCbfFilter.for_model(uni)
    rng = np.random.default_rng(5)
    xs = np.column_stack(
        [rng.uniform(-2.7, 2.7, 600), rng.uniform(-2.7, 2.7, 600), rng.uniform(-np.pi, np.pi, 600)]
    )
    xs = xs[[min(bar.h(x) for bar in filt.barriers) >= 0 for x in xs]]
    grid = np.stack(np.meshgrid(np.linspace(-1.5, 1.5, 121), np.linspace(-1.5, 1.5, 121)), -1)
    grid = grid.reshape(-1, 2)
    verdicts = []
    for x in xs:
        ok = filt.certified_set(x)
        u, info = _first_step(filt, x)
        A, b = info["rows"]
        if ok:
            assert info["status"] in ("unchanged", "solved")
            assert (A @ u + b).min() >= -1e-8
        else:
            assert info["status"] == "infeasible_relaxed"
            assert (grid @ A.T + b).min(axis=1).max() < 0
        verdicts.append(ok)
    assert 0.5 < np.mean(verdicts) < 0.95  # both verdicts are exercised


def test_certified_set_of_the_paper_quadrotor_and_without_observer():
    quad = Quadrotor2D()
    paper = DobCbfFilter.for_model(quad, config="paper")
    assert paper.certified_set(np.zeros(6))
    assert paper.certified_set([0.5, 0.0, 0.0, 1.0, 0.0, 0.0])
    # inside the disc but flying out at 2 m/s level: no thrust pair brakes a horizontal velocity
    fast = np.array([0.7, 0.0, 0.0, 2.0, 0.0, 0.0])
    assert paper.barriers[0].h(fast) > 0 and not paper.certified_set(fast)
    assert _first_step(paper, fast)[1]["status"] == "infeasible_relaxed"
    # the nominal configuration (no observer, no tightening) certifies the tangent unicycle pose
    nominal = DobCbfFilter.for_model(Unicycle(), config="nominal")
    assert nominal.certified_set([0.0, 1.25, 0.0])
    with pytest.raises(ValueError, match="x must have shape"):
        paper.certified_set(np.zeros(3))
    with pytest.raises(ValueError, match="x must be finite"):
        paper.certified_set([0.0, np.nan, 0.0, 0.0, 0.0, 0.0])
