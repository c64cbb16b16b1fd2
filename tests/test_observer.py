"""Disturbance observer: Lemma 1's bound holds, the error shrinks with T, the paper's 5% claim,
and the shipped empirical bounds still cover what the observer does."""

import numpy as np
import pytest

from dobcbf.controllers import QuadrotorPdTracker, RandomCommand, UnicycleAdversarial
from dobcbf.filter import DEFAULT_BOUNDS
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step
from dobcbf.observer import DisturbanceObserver, empirical_bound


def _run(model, obs, controller, x0, steps, d_fn, sub_steps=1):
    """Errors ||d_hat - d(x, u)|| at each measurement (the estimate used over the next period)."""
    x = x0.copy()
    obs.reset(x)
    u_prev, errs, rel = None, [], []
    for k in range(steps):
        d_hat = obs.update(x, u_prev)
        u = controller(k * obs.T, x)
        d = d_fn(x, u) * obs.mask
        errs.append(np.linalg.norm(d_hat - d))
        rel.append(errs[-1] / max(np.linalg.norm(d), 1e-9))
        x = simulate_step(model, x, u, dt=obs.T, disturbance=d_fn, substeps=sub_steps * 4)
        u_prev = u
    return np.array(errs), np.array(rel)


def _uni_disturbances():
    return {
        "constant": lambda x, u: np.array([0.3, -0.2, 0.0]),
        "state": lambda x, u: -0.4 * np.cos(x[2]) * np.array([np.cos(x[2]), np.sin(x[2]), 0.0]),
        "input": lambda x, u: -0.2 * u[0] * np.array([np.cos(x[2]), np.sin(x[2]), 0.0]),
    }


def _quad_disturbances(q):
    return {
        "constant": lambda x, u: np.array([0, 0, 0, 0.5, -0.3, 2.0]),
        "state": lambda x, u: np.array([0, 0, 0, -0.2 * x[3] * abs(x[3]), -0.2 * x[4], 0.0]),
        "input": q.true_disturbance,
    }


@pytest.mark.parametrize("kind", ["constant", "state", "input"])
def test_unicycle_error_below_lemma_bound(kind):
    uni = Unicycle()
    # l_d, b_d cover each disturbance (input-dependent: |dd/dx| <= 0.2 * 1.5, |d| <= 0.3)
    obs = DisturbanceObserver(uni, l_d=0.4, b_d=0.4)
    errs, _ = _run(
        uni, obs, RandomCommand(uni, 0), np.array([0.0, 0.0, 0.3]), 150, _uni_disturbances()[kind]
    )
    assert np.all(errs[1:] <= obs.bound(obs.T))
    assert errs[0] <= obs.bound(0.0)


@pytest.mark.parametrize("kind", ["constant", "state", "input"])
def test_quadrotor_error_below_lemma_bound(kind):
    q = Quadrotor2D()
    obs = DisturbanceObserver(q, l_d=4.0, b_d=30.0)
    errs, _ = _run(
        q,
        obs,
        QuadrotorPdTracker(q),
        np.array([0, 0.3, 0, 0, 0, 0.0]),
        200,
        _quad_disturbances(q)[kind],
    )
    assert np.all(errs[1:] <= obs.bound(obs.T))
    assert errs[0] <= obs.bound(0.0)


@pytest.mark.parametrize("kind", ["state", "input"])
def test_error_shrinks_with_T(kind):
    """Same run measured at dt and dt / 4: the worst error after the first period shrinks, and
    so does Lemma 1's gamma(T)."""
    uni = Unicycle()
    d_fn = _uni_disturbances()[kind]

    def worst(T, steps):
        obs = DisturbanceObserver(uni, T=T)

        def ctrl(t, x):
            return np.array([1.0, np.sin(t)])

        errs, _ = _run(uni, obs, ctrl, np.array([0.0, 0.0, 0.3]), steps, d_fn)
        return errs[1:].max(), obs.bound(T)

    coarse, g_coarse = worst(0.2, 50)
    fine, g_fine = worst(0.05, 200)
    assert fine < 0.5 * coarse
    assert g_fine < g_coarse


@pytest.mark.parametrize("x0", [[0.0, 0.0, 0.0, np.pi / 4, 0.0, 0.0], [0.0, 0.1, 0, 0, 0, 0]])
def test_paper_quadrotor_relative_error_below_5_percent(x0):
    """Translational channels (the ones the keep-in barrier's rows see), from the reference's
    start and from rest below it, at every step after the first period. (The moment channel's
    relative error is larger for a few periods after a command step: the thrust loss is
    proportional to the rotor command, so it is known only one period late.)"""
    q = Quadrotor2D()
    x = np.array(x0)
    obs = DisturbanceObserver(q)
    obs.reset(x)
    ctrl, u_prev, rel = QuadrotorPdTracker(q), None, []
    for k in range(400):
        d_hat = obs.update(x, u_prev)
        u = ctrl(k * q.dt, x)
        d = q.true_disturbance(x, u)
        rel.append(np.linalg.norm((d_hat - d)[3:5]) / np.linalg.norm(d[3:5]))
        x = simulate_step(q, x, u)
        u_prev = u
    assert max(rel[1:]) < 0.05, max(rel[1:])


@pytest.mark.parametrize("alpha, tol", [(0.0, 1e-9), (2.0, 1e-3)])
def test_constant_disturbance_is_recovered_to_the_paper_law(alpha, tol):
    """For a constant d the PC law gives d_hat = exp(-aT) d (a property of eq. 8): exact when the
    state moves polynomially within a period (no rotation), to the accuracy of the linear
    interpolation of the measurements otherwise."""
    q = Quadrotor2D(disturbance=False)
    d = np.array([0, 0, 0, 0.5, -0.3, alpha])
    obs = DisturbanceObserver(q, a=1.0)
    x = np.array([0.0, 0.5, 0, 0, 0, 0])
    obs.reset(x)
    u = np.full(2, q.hover_thrust)
    obs.update(x, None)
    for _ in range(5):
        x = simulate_step(q, x, u, disturbance=lambda x, u: d, substeps=20)
        d_hat = obs.update(x, u)
    np.testing.assert_allclose(d_hat, np.exp(-obs.a * obs.T) * d, atol=tol, rtol=tol)


@pytest.mark.parametrize(
    "model, controllers, x0s, steps",
    [
        (Unicycle(), "uni", [[-2.5, -2.5, 0.0], [2.0, -2.5, 2.0], [0.0, 2.5, -1.0]], 100),
        (Quadrotor2D(), "quad", [[0, 0.3, 0, 0, 0, 0], [0.2, 0.5, 0.1, 0.5, 0, 0]], 300),
    ],
)
def test_shipped_empirical_bounds_cover_the_observer(model, controllers, x0s, steps):
    """Re-measure Remark 2's bound on the shipped disturbance: DEFAULT_BOUNDS must cover it."""
    if controllers == "uni":
        ctrls = [RandomCommand(model, 3), UnicycleAdversarial(model)]
    else:
        ctrls = [QuadrotorPdTracker(model)]
    shipped = DEFAULT_BOUNDS[type(model).__name__]
    for ctrl in ctrls:
        eb = empirical_bound(model, [model.true_disturbance], ctrl, x0s, steps, safety_factor=1.0)
        assert np.all(eb.gamma_vector <= np.array(shipped["gamma"]) + 1e-12), eb.gamma_vector
        assert np.all(eb.theta_vector <= np.array(shipped["theta"]) + 1e-12), eb.theta_vector


def test_bound_is_theta_then_gamma():
    obs = DisturbanceObserver(Unicycle())
    assert obs.bound(0.0) == obs.theta == obs.lemma_theta
    assert obs.bound(obs.T) == obs.gamma == obs.lemma_gamma
    assert obs.gamma < obs.theta * 2  # sanity: finite numbers of the right order


@pytest.mark.parametrize(
    "kwargs, word",
    [({"a": 0.0}, "a"), ({"T": -0.1}, "T"), ({"l_d": -1.0}, "l_d"), ({"gamma": [1, 2]}, "gamma")],
)
def test_bad_parameters(kwargs, word):
    with pytest.raises(ValueError, match=word):
        DisturbanceObserver(Unicycle(), **kwargs)


def test_bad_measurements():
    obs = DisturbanceObserver(Unicycle())
    with pytest.raises(RuntimeError, match="reset"):
        obs.update(np.zeros(3), None)
    obs.reset(np.zeros(3))
    with pytest.raises(ValueError, match="x must be finite"):
        obs.update(np.array([0.0, np.nan, 0.0]), None)
    with pytest.raises(ValueError, match="shape"):
        obs.update(np.zeros(4), None)
    with pytest.raises(ValueError, match="u_prev"):
        obs.update(np.zeros(3), np.array([np.inf, 0.0]))
