"""Barriers: autodiff Lie derivatives equal the analytic ones; the row is the exact phi_dot."""

import numpy as np
import pytest
import torch

from dobcbf.barriers import AutodiffBarrier, ClassK, KeepInDisc, KeepOutDisc, dob_cbf_row
from dobcbf.models import Quadrotor2D, Unicycle


def _keep_in_h(x):
    return 0.5 * (0.85**2 - x[0] ** 2 - x[1] ** 2)


def _keep_out_h(x, c=(0.3, -0.2), r=1.2, lp=0.03):
    qx = x[0] + lp * torch.cos(x[2]) - c[0]
    qy = x[1] + lp * torch.sin(x[2]) - c[1]
    return 0.5 * (qx**2 + qy**2 - r**2)


CASES = [
    (Quadrotor2D(), lambda m: KeepInDisc(m, 0.85, class_k=(20.0, 7.0)), _keep_in_h, 2, (20.0, 7.0)),
    (Unicycle(), lambda m: KeepOutDisc(m, (0.3, -0.2), 1.2, 0.03, 2.0), _keep_out_h, 1, (2.0,)),
]


@pytest.mark.parametrize("model, make, h_fn, degree, gains", CASES)
def test_autodiff_equals_analytic(model, make, h_fn, degree, gains):
    bar = make(model)
    auto = AutodiffBarrier(model, h_fn, degree, class_k=gains)
    rng = np.random.default_rng(1)
    for x in rng.uniform(model.x_min, model.x_max, size=(50, model.n)):
        h1, p1, g1 = bar.top(x, model.f(x))
        h2, p2, g2 = auto.top(x, model.f(x))
        assert abs(p1 - p2) <= 1e-9 and abs(h1 - h2) <= 1e-12
        np.testing.assert_allclose(g1, g2, atol=1e-9, rtol=0)
        assert abs(bar.h(x) - auto.h(x)) <= 1e-12


def test_autodiff_general_class_k_and_degree_three():
    """A relative-degree-3 output (integrator chain) with nonlinear class-K functions: phi_i by
    autodiff equals the hand derivation."""

    class Chain:
        n, m = 3, 1

        def f(self, x):
            return (
                torch.stack([x[1], x[2], torch.zeros_like(x[0])])
                if torch.is_tensor(x)
                else (np.array([x[1], x[2], 0.0]))
            )

    model = Chain()
    cubic = ClassK(lambda s: s + s**3)
    bar = AutodiffBarrier(model, lambda x: 1.0 - x[0], 3, class_k=(cubic, 2.0, 3.0))
    x = np.array([0.3, -0.4, 0.2])
    h, hd = 1 - x[0], -x[1]
    phi1 = hd + h + h**3
    phi1_dot = -x[2] + (1 + 3 * h**2) * hd
    phi2 = phi1_dot + 2.0 * phi1
    assert abs(bar.phi(1, x) - phi1) < 1e-12
    assert abs(bar.phi(2, x) - phi2) < 1e-12


def test_row_is_phi_dot_plus_class_k_with_exact_disturbance():
    """With delta = 0 and d_hat = d, a.u + b equals d/dt phi_1 + beta_2(phi_1), checked by
    finite differences along the true dynamics."""
    q = Quadrotor2D()
    bar = KeepInDisc(q, 0.85, class_k=(20.0, 20.0))
    x = np.array([0.3, 0.6, 0.2, 0.5, -0.3, 1.0])
    u = np.array([0.1, 0.2])
    d = q.true_disturbance(x, u)
    mask = np.zeros(6)
    mask[[3, 4, 5]] = 1
    a, b, _ = dob_cbf_row(bar, x, q.f(x), q.g(x), d, 0.0, None, mask)
    eps = 1e-6
    xd = q.dynamics(x, u)
    phi = lambda y: bar.top(y, q.f(y))[1]  # noqa: E731
    phi_dot = (phi(x + eps * xd) - phi(x - eps * xd)) / (2 * eps)
    assert abs(a @ u + b - (phi_dot + 20.0 * phi(x))) < 1e-6


def test_tightening_uses_the_channel_bound():
    q = Quadrotor2D()
    bar = KeepInDisc(q, 0.85)
    x = np.array([0.3, 0.6, 0.0, 0.0, 0.0, 0.0])
    mask = np.array([0, 0, 0, 1.0, 1.0, 1.0])
    _, b0, _ = dob_cbf_row(bar, x, q.f(x), q.g(x), np.zeros(6), 0.0, None, mask)
    _, b1, _ = dob_cbf_row(bar, x, q.f(x), q.g(x), np.zeros(6), 2.0, None, mask)
    assert np.isclose(b0 - b1, 2.0 * np.hypot(0.3, 0.6))  # ||[L_f h]_x|| delta
    vec = np.array([0, 0, 0, 1.0, 3.0, 1e6])
    _, b2, _ = dob_cbf_row(bar, x, q.f(x), q.g(x), np.zeros(6), 0.0, vec, mask)
    assert np.isclose(b0 - b2, 0.3 * 1.0 + 0.6 * 3.0)  # the omega channel does not enter


@pytest.mark.parametrize("bad", [-1.0, 0.0, float("nan")])
def test_bad_gain_is_rejected(bad):
    with pytest.raises(ValueError, match="class_k"):
        KeepInDisc(Quadrotor2D(), 0.85, class_k=bad)


def test_class_k_must_vanish_at_zero():
    with pytest.raises(ValueError, match="beta\\(0\\)"):
        ClassK(lambda s: s + 1.0)


def test_power_class_k_is_odd_and_its_derivative_matches_finite_differences():
    beta = ClassK(20.0, power=3.0)
    for s in (-0.7, -0.1, 0.05, 0.4, 1.3):
        assert beta(s) == pytest.approx(20.0 * s**3)
        fd = (beta(s + 1e-6) - beta(s - 1e-6)) / 2e-6
        assert beta.derivative(s) == pytest.approx(fd, rel=1e-6)
    assert beta(0.0) == 0.0 and beta.derivative(0.0) == 0.0
    np.testing.assert_allclose(beta(np.array([-0.5, 0.5])), [-2.5, 2.5])


@pytest.mark.parametrize("power", [0.0, -2.0, float("nan")])
def test_bad_power_is_rejected(power):
    with pytest.raises(ValueError, match="power"):
        ClassK(1.0, power=power)


def test_power_with_a_callable_is_rejected():
    with pytest.raises(ValueError, match="power"):
        ClassK(lambda s: s, power=3.0)
