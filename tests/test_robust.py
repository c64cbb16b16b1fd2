"""The robust quadrotor configuration: dispatch, certified set, minimal modification, validity."""

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from dobcbf import parameters
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step
from dobcbf.robust import (
    DisturbanceClass,
    PointCertificate,
    RobustParams,
    RobustQuadrotorFilter,
    filter_inputs,
    sample_certified_states,
)
from dobcbf.unicycle_robust import RobustUnicycleFilter
from dobcbf.validity import boundary_layer, check_validity, random_boundary_layer


@pytest.fixture(scope="module")
def quad():
    return Quadrotor2D()


@pytest.fixture(scope="module")
def robust(quad):
    return DobCbfFilter.for_model(quad, config="robust", backend="python")


def test_dispatch_default_is_robust_for_the_quadrotor_only(quad):
    assert isinstance(DobCbfFilter.for_model(quad, backend="python"), RobustQuadrotorFilter)
    paper = DobCbfFilter.for_model(quad, config="paper", backend="python")
    assert type(paper) is DobCbfFilter and paper.observer is not None
    assert type(DobCbfFilter.for_model(Unicycle(), backend="python")) is DobCbfFilter
    uni = DobCbfFilter.for_model(Unicycle(), config="robust", backend="python")
    assert type(uni) is RobustUnicycleFilter
    # the default backend: the compiled core, the same configurations
    for model, config in (
        (quad, None),
        (quad, "paper"),
        (Unicycle(), None),
        (Unicycle(), "robust"),
    ):
        filt = DobCbfFilter.for_model(model, config=config)
        assert filt.backend == "c" and filt.config == (
            config or ("robust" if model is quad else "paper")
        )
    with pytest.raises(ValueError, match="robust"):
        DobCbfFilter.for_model(quad, config="magic")
    with pytest.raises(ValueError, match="unknown robust parameter"):
        DobCbfFilter.for_model(quad, config="robust", gamma=3.0)


def test_default_disturbance_is_in_the_certified_class(quad):
    dc = DisturbanceClass()
    assert dc.contains(quad)
    assert not dc.contains(Quadrotor2D(thrust_loss=0.3))
    m = dc.sample(np.random.default_rng(0), 100)
    assert np.all(m["thrust_loss"] <= dc.thrust_loss_max) and np.all(np.abs(m["wind"]) <= 1.0)


def test_certified_set_membership(robust, quad):
    r = quad.safe_radius
    assert robust.certified_set(np.zeros(6))
    assert robust.certified_set([0.0, 0.3, 0.1, 0.3, -0.2, 1.0])
    assert not robust.certified_set([0.0, 0.9, 0.0, 0.0, 0.0, 0.0])  # outside the disc
    assert not robust.certified_set([0.75, 0.0, 0.0, 1.5, 0.0, 0.0])  # cannot brake in time
    assert not robust.certified_set([0.0, 0.0, 0.7, 0.0, 0.0, 0.0])  # beyond the tilt envelope
    assert not robust.certified_set([0.0, 0.0, 0.4, 0.0, 0.0, 10.0])  # cannot stop the rotation
    # The certified set lies inside the inscribed polygon, hence inside the disc.
    xs = sample_certified_states(robust.cert, np.random.default_rng(1), 2000, speed=2.0)
    assert np.all(np.hypot(xs[:, 0], xs[:, 1]) <= r)
    assert np.all(robust.cert.contains(xs))
    with pytest.raises(ValueError, match="x must have shape"):
        robust.certified_set(np.zeros(5))


def test_paper_configs_certify_their_barrier_set(quad):
    paper = DobCbfFilter.for_model(quad, config="paper")
    assert paper.certified_set([0.0, 0.5, 0.0, 5.0, 0.0, 0.0])  # h >= 0 only: no velocity bound
    assert not paper.certified_set([0.0, 0.9, 0.0, 0.0, 0.0, 0.0])
    uni = DobCbfFilter.for_model(Unicycle())
    assert not uni.certified_set([0.0, 0.0, 0.0])  # inside the central obstacle
    assert uni.certified_set([-2.5, -0.2, 0.0])


def test_safe_command_is_returned_unchanged(robust, quad):
    x = np.array([0.0, 0.4, 0.0, 0.0, 0.0, 0.0])
    robust.reset(x)
    hover = np.full(2, quad.hover_thrust)
    u, info = robust.step(x, hover)
    assert np.array_equal(u, hover) and info["status"] == "unchanged" and not info["intervened"]
    # Any command whose worst-case successor is certified passes bit for bit.
    rng = np.random.default_rng(2)
    xs = sample_certified_states(robust.cert, rng, 300)
    us = rng.uniform(quad.u_min, quad.u_max, (300, 2))
    t, m = robust.cert.inputs_to_tm(us)
    ok = robust.cert.successor_value(xs, t, m) <= robust.cert.rho
    out, status, _ = filter_inputs(robust, xs, us)
    assert ok.any() and (~ok).any()
    assert np.array_equal(out[ok], us[ok]) and np.all(status[ok] == "unchanged")
    assert np.all(status[~ok] != "unchanged")


def test_filtered_command_is_certified_and_in_the_box(robust, quad):
    rng = np.random.default_rng(3)
    xs = sample_certified_states(robust.cert, rng, 500, speed=1.5)
    us = rng.uniform(-0.5, 2.5, (500, 2))  # some outside the box on purpose
    out, status, slack = filter_inputs(robust, xs, us)
    assert np.all(out >= quad.u_min) and np.all(out <= quad.u_max)
    t, m = robust.cert.inputs_to_tm(out)
    assert np.all(robust.cert.successor_value(xs, t, m) <= robust.cert.rho)
    assert np.all(status != "infeasible_relaxed") and np.all(slack == 0.0)


def test_step_matches_the_batch_decision_and_reports(robust, quad):
    rng = np.random.default_rng(4)
    x = sample_certified_states(robust.cert, rng, 1)[0]
    robust.reset(x)
    for _ in range(5):
        u_rl = rng.uniform(quad.u_min, quad.u_max)
        u, info = robust.step(x, u_rl)
        ub, _, _ = filter_inputs(robust, x[None], u_rl[None])
        assert np.array_equal(u, ub[0])
        assert set(info) >= {"h", "d_hat", "bound", "intervened", "slack", "status", "solve_us"}
        assert info["h"].shape == (2,) and np.all(np.isfinite(u))
        # the plant moves (a frozen state under random thrust is out of class: the monitor
        # would rightly switch to recovery)
        x = simulate_step(quad, x, u)


def test_one_state_path_decides_like_the_batch_bit_for_bit(robust, quad):
    """``step`` searches in plain floats with early exits; ``filter_inputs`` in numpy. Same
    inputs out, exactly, inside and outside the certified set and for commands off the box."""
    rng = np.random.default_rng(8)
    inside = sample_certified_states(robust.cert, rng, 250, speed=2.0, tilt=0.55, rate=15.0)
    outside = np.column_stack(
        [
            rng.uniform(-0.85, 0.85, (150, 2)),
            rng.uniform(-0.7, 0.7, 150),
            rng.uniform(-2, 2, (150, 2)),
            rng.uniform(-8, 8, 150),
        ]
    )
    xs = np.vstack([inside, outside])
    us = rng.uniform(-0.3, 2.3, (len(xs), 2))
    ub, sb, slb = filter_inputs(robust, xs, us)
    seen = set()
    for x, u, want, want_status, want_slack in zip(xs, us, ub, sb, slb):
        robust.reset(x)
        got, info = robust.step(x, u)
        assert np.array_equal(got, want) and info["status"] == want_status
        assert info["slack"] == want_slack
        seen.add(info["status"])
    assert seen == {"unchanged", "solved", "infeasible_relaxed"}


def test_outside_the_certified_set_it_degrades_gracefully(robust):
    x = np.array([0.8, 0.0, -0.5, 3.0, 0.0, 0.0])  # cannot be saved
    robust.reset(x)
    u, info = robust.step(x, np.array([2.0, 0.0]))
    assert np.all(np.isfinite(u)) and info["status"] == "infeasible_relaxed" and info["slack"] > 0


def test_bad_input_is_rejected(robust):
    robust.reset(np.zeros(6))
    with pytest.raises(ValueError, match="u_rl must be finite"):
        robust.step(np.zeros(6), np.array([np.nan, 0.1]))
    with pytest.raises(ValueError, match="x must have shape"):
        robust.step(np.zeros(4), np.zeros(2))
    with pytest.raises(ValueError, match="tilt_max"):
        RobustParams(tilt_max=2.0)
    with pytest.raises(ValueError, match="thrust_loss_max"):
        DisturbanceClass(thrust_loss_max=1.5)
    with pytest.raises(ValueError, match="Quadrotor2D"):
        RobustQuadrotorFilter(Unicycle())
    with pytest.raises(RuntimeError, match="before reset"):
        RobustQuadrotorFilter(Quadrotor2D()).step(np.zeros(6), np.zeros(2))


def _with(params: RobustParams, path: str, value) -> RobustParams:
    """``params`` with the field at ``path`` (a parameter-table path: ``alpha_rot``,
    ``brake_thrusts[1]``, ``disturbance.wind_max[0]``) set to ``value``, built anew (checked)."""
    head, _, rest = path.partition(".")
    if rest:  # disturbance.<field>
        return replace(params, **{head: _with(getattr(params, head), rest, value)})
    name, _, index = head.partition("[")
    if index:
        seq = list(getattr(params, name))
        seq[int(index[:-1])] = value
        value = tuple(seq)
    return replace(params, **{name: value})


def test_parameters_outside_the_table_range_are_refused_naming_them_and_the_range():
    """RobustParams and DisturbanceClass take their ranges from the one parameter table
    (fmu_variables.csv, which the FMUs and the bridge read too): the nearest value outside
    each row's range is refused with the field and the range named, its ends are accepted."""
    table = parameters.by_reference("DobCbfQuadrotor2D", "robust:params.")
    assert {"alpha_rot", "brake_thrusts[1]", "disturbance.wind_max[1]"} <= set(table)
    base = RobustParams()
    for path, var in table.items():
        name = path.rpartition(".")[2]
        integer = var.kind == "integer"
        for edge in (var.lo, var.hi):
            _with(base, path, int(edge) if integer else edge)  # the range's ends are in it
        outside = (
            (var.lo - 1, var.hi + 1)
            if integer
            else (np.nextafter(var.lo, -np.inf), np.nextafter(var.hi, np.inf))
        )
        for bad in outside:
            with pytest.raises(ValueError) as err:
                _with(base, path, int(bad) if integer else float(bad))
            msg = str(err.value)
            assert msg.startswith(f"{name} must be"), msg
            assert f"({var.name} in fmu_variables.csv)" in msg, msg
            lo, hi = re.search(r"in \[(\S+), (\S+)\]", msg).groups()
            assert (float(lo), float(hi)) == (var.lo, var.hi), msg
    # what the C port cannot hold is refused where the reference is built
    with pytest.raises(ValueError, match=r"facets must be an integer in \[6, 64\]"):
        RobustParams(facets=65)
    with pytest.raises(ValueError, match=r"facets must be an integer in \[6, 64\].*got 16.0"):
        RobustParams(facets=16.0)
    with pytest.raises(ValueError, match=r"wind_max\[1\] must be in \[0, 1000000\]"):
        DisturbanceClass(wind_max=(1.0, -0.5))
    with pytest.raises(ValueError, match=r"first_pass must be an integer >= 1"):
        RobustParams(first_pass=0)  # not in the table: the reference's own check


def test_the_weight_may_be_an_array_and_is_checked(quad):
    """``P`` as a float array (the hot path's quick finiteness check took only vectors: a
    matrix raised TypeError)."""
    P = np.array([[2.0, 0.1], [0.1, 1.0]])
    np.testing.assert_array_equal(RobustQuadrotorFilter(quad, P=P).P, P)
    with pytest.raises(ValueError, match="P must be finite"):
        RobustQuadrotorFilter(quad, P=np.array([[1.0, np.nan], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="P must be symmetric positive definite"):
        RobustQuadrotorFilter(quad, P=-np.eye(2))


def test_rotation_time_decreases_along_full_acceleration(robust):
    """The alignment time of the certificate is a hitting time: one step of the full-rate
    rotation towards the arc shortens it by at least dt (up to the O(dt^2) integration)."""
    cert = robust.cert
    a, dt = cert.params.alpha_rot, cert.dt
    for i in cert.partial:
        side, edge = cert.side[i], cert.edge[i]
        th = edge - side * 0.3  # outside the arc, at rest
        t0 = cert.rotation_time(np.array(th), np.array(0.0))[i]
        th1, om1 = th + side * 0.5 * a * dt * dt, side * a * dt
        t1 = cert.rotation_time(np.array(th1), np.array(om1))[i]
        assert t0 > 0 and t1 <= t0 - dt + 1e-9


def test_rotation_time_is_continuous_across_the_alignment_boundary(robust):
    """In the arc but rotating out of it, with the stopping point just past the arc's edge:
    the time counts only the excursion outside the arc, so it vanishes at the boundary (a jump
    of |omega| / alpha_rot there made the worst thrust loss an interior one)."""
    cert, point = robust.cert, robust.point
    a = cert.params.alpha_rot
    for i in cert.partial:
        side, edge = cert.side[i], cert.edge[i]
        psi = 0.05  # inside the arc
        w_edge = math.sqrt(2 * a * psi)  # rate (away from the arc) that stops exactly at the edge
        ts = []
        for w in (w_edge * (1 - 1e-6), w_edge * (1 + 1e-6)):
            th, om = np.array(edge + side * psi), np.array(-side * w)
            ts.append(cert.rotation_time(th, om)[i])
            assert point.value([0.0, 0.0, float(th), 0.0, 0.0, float(om)]) == pytest.approx(
                float(cert.value(np.array([0.0, 0.0, th, 0.0, 0.0, om]))), abs=1e-12
            )
        assert ts[0] == 0.0 and 0.0 < ts[1] < 1e-4


def test_validity_check_on_a_coarse_grid(robust):
    """Gridded check of the boundary layer: from every grid point (the attitude envelope's
    corners included) the filter's own fallback search finds an input whose worst-case
    successor is certified."""
    xs = boundary_layer(robust, directions=12, speeds=5, attitudes=5, rates=5)
    assert len(xs) > 3000
    assert np.all(robust.cert.contains(xs))
    rep = check_validity(robust, states=xs)
    assert rep.points == len(xs)
    assert rep.feasible == rep.points and rep.valid
    assert rep.worst_excess <= 0.0 and math.isfinite(rep.worst_excess)


def test_validity_check_on_random_boundary_states(robust):
    """Between the grid's nodes: random states on the boundary layer, all with a certified
    input (this is where a travel bound that ignored a mid-rotation peak failed)."""
    xs = random_boundary_layer(robust, np.random.default_rng(7), 6000)
    assert len(xs) > 3000 and np.all(robust.cert.contains(xs))
    w = robust.cert.value(xs)
    assert np.all(w >= robust.cert.rho - 2e-3 - 1e-9)  # on the layer
    rep = check_validity(robust, states=xs)
    assert rep.valid and rep.worst_excess <= 0.0


def test_travel_bound_covers_a_peak_during_the_rotation(robust):
    """A facet whose rotation phase pulls the vehicle back (gravity) still counts the
    outward travel before the turn-around: W >= n.p + v_n^2 / (2 |A|) > n.p."""
    cert = robust.cert
    i = next(j for j in cert.partial if cert.accel_rot[j] < 0)
    n = np.array([cert.nx[i], cert.nz[i]])
    th = cert.edge[i] - cert.side[i] * 0.2  # outside the arc: must rotate first
    vn, pull = 0.04, -cert.accel_rot[i]  # drag only weakens the pull
    x = np.array([*(0.5 * n), th, *(vn * n), 0.0])
    t = cert.rotation_time(np.array(th), np.array(0.0))[i]
    assert t > vn / pull > 0  # the turn-around happens during the rotation
    assert cert.facet_values(x)[i] >= 0.5 + vn**2 / (2 * pull) - 1e-12
    assert robust.point.value(x) == pytest.approx(cert.value(x), abs=1e-12)


def test_scalar_fast_path_equals_the_vectorised_certificate(robust, quad):
    """``step`` tests the command with the plain-float version of the same math."""
    cert = robust.cert
    rng = np.random.default_rng(5)
    xs = sample_certified_states(cert, rng, 500, speed=2.0)
    t, m = cert.inputs_to_tm(rng.uniform(quad.u_min, quad.u_max, (500, 2)))
    vec = cert.successor_value(xs, t, m)
    point = PointCertificate(cert)
    sca = np.array([point.successor_value(x, a, b) for x, a, b in zip(xs, t, m)])
    assert np.array_equal(np.isfinite(vec), np.isfinite(sca))
    fin = np.isfinite(vec)
    np.testing.assert_allclose(sca[fin], vec[fin], rtol=0, atol=1e-12)
    np.testing.assert_allclose([point.value(x) for x in xs], cert.value(xs), atol=1e-12)


def _successor_at(cert, lam):
    """The certificate's successor value for one fixed thrust loss (a zero-width loss interval:
    the bound collapses to the value itself)."""
    import copy

    one = copy.copy(cert)
    one._loss_factors, one._loss_step = np.array([1.0 - lam, 1.0 - lam]), 0.0
    return one.successor_value


def test_successor_bound_covers_every_thrust_loss_in_the_interval(robust, quad):
    """The loss enters the successor nonlinearly (attitude, thrust direction): the two extremes
    alone are not a bound, the interval bound is (41 losses, boundary-layer states, random and
    fallback inputs)."""
    cert = robust.cert
    rng = np.random.default_rng(11)
    xs = random_boundary_layer(robust, rng, 6000)
    pick = rng.integers(0, len(robust.candidates), len(xs))
    u = np.vstack([rng.uniform(quad.u_min, quad.u_max, (len(xs), 2)), robust.candidates[pick]])
    xs = np.vstack([xs, xs])
    t, m = cert.inputs_to_tm(u)
    values = np.array(
        [_successor_at(cert, lam)(xs, t, m) for lam in np.linspace(0.0, cert.lam_max, 41)]
    )
    worst, ends = values.max(0), np.maximum(values[0], values[-1])
    fin = np.isfinite(worst)
    assert fin.sum() > 2000
    assert np.max(worst[fin] - ends[fin]) > 1e-5  # an interior loss is worse than both ends
    bound = cert.successor_value(xs, t, m)
    assert np.array_equal(np.isfinite(bound), fin)
    assert np.all(bound[fin] >= worst[fin])
    # More pieces: a tighter bound, still a bound.
    finer = RobustQuadrotorFilter(quad, RobustParams(loss_intervals=3)).cert
    b3 = finer.successor_value(xs, t, m)
    assert np.all(b3[fin] >= worst[fin]) and np.all(b3[fin] <= bound[fin] + 1e-12)


def test_rotation_time_is_monotone_in_the_thrust_loss(robust):
    """The interval bound takes the larger end of the rotation time: along the segment a loss
    moves the successor's attitude on, the time must be monotone (it is non-increasing in
    the distance into the arc and in the rate towards it)."""
    cert = robust.cert
    rng = np.random.default_rng(12)
    n = 4000
    th = rng.uniform(-0.55, 0.55, n)
    om = rng.uniform(-12.0, 12.0, n)
    km = rng.uniform(-1.0, 1.0, n) * cert.k_rot * 2.0
    lam = np.linspace(0.0, cert.lam_max, 26)
    a = km[:, None] * (1.0 - lam)
    dt = cert.dt
    th1, om1 = th[:, None] + om[:, None] * dt + 0.5 * dt * dt * a, om[:, None] + a * dt
    t = cert.rotation_time(th1, om1)
    inside = np.all(cert.envelope(th1, om1) <= 0, -1)
    d = np.diff(t[inside], axis=1)  # (states, steps, facets)
    tol = 1e-9
    monotone = np.all(d <= tol, 1) | np.all(d >= -tol, 1)
    assert inside.sum() > 1000
    assert np.all(monotone)
