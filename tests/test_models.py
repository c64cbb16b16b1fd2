"""Models: shapes, torch/numpy agreement, parameters, bad input."""

import numpy as np
import pytest
import torch

from dobcbf.models import Quadrotor2D, Unicycle, simulate_step


@pytest.mark.parametrize("model", [Unicycle(), Quadrotor2D()])
def test_numpy_torch_and_batch_agree(model):
    rng = np.random.default_rng(0)
    xs = rng.uniform(model.x_min, model.x_max, size=(7, model.n))
    fx, gx = model.f(xs), model.g(xs)
    assert fx.shape == (7, model.n) and gx.shape == (7, model.n, model.m)
    for i in range(7):
        np.testing.assert_allclose(model.f(xs[i]), fx[i])
        t = torch.tensor(xs[i], dtype=torch.float64)
        np.testing.assert_allclose(model.g(t).numpy(), gx[i])
        np.testing.assert_allclose(model.f(t).numpy(), fx[i])


def test_quadrotor_equations_match_the_paper():
    q = Quadrotor2D(disturbance=False)
    x = np.array([0.1, 0.5, 0.3, 0.2, -0.1, 1.0])
    u = np.array([0.2, 0.3])
    xd = q.dynamics(x, u)
    np.testing.assert_allclose(xd[:3], x[3:])
    np.testing.assert_allclose(xd[3], -np.sin(0.3) * 0.5 / q.mass)
    np.testing.assert_allclose(xd[4], np.cos(0.3) * 0.5 / q.mass - q.gravity)
    np.testing.assert_allclose(xd[5], 0.1 * q.arm / q.inertia)
    assert np.isclose(q.hover_thrust, 0.027 * 9.81 / 2)


def test_disturbances_are_the_documented_ones():
    uni = Unicycle()
    x = np.array([0.0, 0.0, 0.7])
    d = uni.true_disturbance(x, np.zeros(2))
    np.testing.assert_allclose(d, -0.4 * np.cos(0.7) * np.array([np.cos(0.7), np.sin(0.7), 0]))
    q = Quadrotor2D(drag=0.0, wind=(0.0, 0.0))
    u = np.array([0.2, 0.1])
    d = q.true_disturbance(np.zeros(6), u)
    np.testing.assert_allclose(d[4], -0.15 * 0.3 / q.mass)
    np.testing.assert_allclose(d[5], -0.15 * (0.1 - 0.2) * q.arm / q.inertia)


def test_rk4_matches_closed_form_on_the_unicycle():
    uni = Unicycle(disturbance=False)
    x = simulate_step(uni, np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.5]), dt=1.0, substeps=50)
    # exact arc: radius v / omega = 2
    np.testing.assert_allclose(x, [2 * np.sin(0.5), 2 * (1 - np.cos(0.5)), 0.5], atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"u_min": (1.0, 0.0), "u_max": (0.0, 1.0)}, "u_min"),
        ({"u_min": (np.nan, 0.0)}, "u_min"),
        ({"dt": 0.0}, "dt"),
        ({"obstacles": [[0, 0, -1.0]]}, "radii"),
        ({"obstacles": [[0, 0]]}, "obstacles"),
    ],
)
def test_unicycle_bad_parameters_name_the_argument(kwargs, word):
    with pytest.raises(ValueError, match=word):
        Unicycle(**kwargs)


@pytest.mark.parametrize(
    "kwargs, word",
    [({"mass": -1}, "mass"), ({"thrust_loss": 1.5}, "thrust_loss"), ({"safe_radius": 0}, "safe")],
)
def test_quadrotor_bad_parameters_name_the_argument(kwargs, word):
    with pytest.raises(ValueError, match=word):
        Quadrotor2D(**kwargs)


def test_arena_and_keep_in_radius_are_model_data():
    uni = Unicycle(obstacles=[[1.0, 2.0, 0.5]])
    assert uni.obstacles.shape == (1, 3)
    assert Unicycle().obstacles.shape == (5, 3)
    assert Quadrotor2D(safe_radius=0.9).safe_radius == 0.9


@pytest.mark.parametrize("model", [Unicycle(), Quadrotor2D()])
def test_nominal_rate_fast_path_equals_f_plus_g_u(model):
    rng = np.random.default_rng(4)
    xs = rng.uniform(model.x_min, model.x_max, size=(9, model.n))
    u = rng.uniform(model.u_min, model.u_max)
    np.testing.assert_allclose(model.nominal_rate(xs, u), model.f(xs) + model.g(xs) @ u, atol=1e-12)


def test_quadrotor_disturbance_fast_path_equals_generic():
    q = Quadrotor2D()
    rng = np.random.default_rng(5)
    xs = rng.uniform(q.x_min, q.x_max, size=(9, 6))
    u = rng.uniform(q.u_min, q.u_max)
    generic = q.true_disturbance(torch.tensor(xs), torch.tensor(np.tile(u, (9, 1)))).numpy()
    np.testing.assert_allclose(q.true_disturbance(xs, u), generic, atol=1e-12)
