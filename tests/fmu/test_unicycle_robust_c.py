"""The C port of the robust unicycle (fmu_src/src/unicycle_robust.c) is the Python reference
(``dobcbf.unicycle_robust.RobustUnicycleFilter``): the certificate, the step's test and the
decision agree within 1e-9 (relative where large) over random states, commands, pending
commands and latency settings, and so do lock-step closed loops in a delayed plant; the C setup
refuses what the reference refuses, naming it."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from qp_lib import CUnicycleRobust, UniRobustParams

from dobcbf.controllers import UnicycleAdversarial
from dobcbf.deployed import delayed_step
from dobcbf.models import Unicycle
from dobcbf.unicycle_robust import RobustUnicycleFilter
from dobcbf.verify import unicycle_disturbance

TOL = 1e-9
CUSTOM = ((-1.0, -0.5, 0.6), (0.5, 1.0, 0.8), (1.5, -1.0, 0.5))

# (model keywords, filter keywords): the ideal loop, a Jacobi master's known latency, a latency
# window with measurement error, a short window, and a custom arena / box / grid.
SETTINGS = {
    "ideal": ({}, {}),
    "jacobi": ({}, {"latency": 0.2, "latency_min": 0.2}),
    "window_error": ({}, {"latency": 0.2, "latency_min": 0.0, "state_error": [0.02, 0.01, 0.02]}),
    "short_window": ({}, {"latency": 0.08, "latency_min": 0.03}),
    "custom": (
        {"obstacles": CUSTOM, "u_min": (-1.0, -2.0), "u_max": (1.2, 2.0)},
        {
            "latency": 0.1,
            "latency_min": 0.1,
            "margin": 1.1,
            "turn_rate": 1.5,
            "slip_max": 0.3,
            "grid": 7,
            "bisection_steps": 8,
        },
    ),
}


def _pair(fmu_build, name):
    model_kw, filt_kw = SETTINGS[name]
    filt = RobustUnicycleFilter(Unicycle(**model_kw), **filt_kw)
    return filt, CUnicycleRobust(fmu_build.qp_library, filt)


def _samples(filt, rng, n):
    """States over the arena (headings beyond +-pi too), commands inside and outside the box,
    pending commands in the box."""
    m = filt.model
    x = np.column_stack(
        [rng.uniform(-3.2, 3.2, n), rng.uniform(-3.2, 3.2, n), rng.uniform(-7.0, 7.0, n)]
    )
    lo, hi = np.asarray(m.u_min), np.asarray(m.u_max)
    u = rng.uniform(lo - 0.5, hi + 0.5, (n, 2))
    pending = rng.uniform(lo, hi, (n, 2))
    pending[: n // 8] = 0.0  # the first step's (0, 0)
    return x, u, pending


def _close(got, want, what):
    got, want = np.asarray(got, float), np.asarray(want, float)
    err = np.abs(got - want) / np.maximum(1.0, np.abs(want))
    assert np.all(err <= TOL), f"{what}: worst relative error {err.max():.3g}"
    return float(err.max())


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_certificate_and_step_test_match(fmu_build, name):
    filt, c = _pair(fmu_build, name)
    rng = np.random.default_rng(sorted(SETTINGS).index(name))
    x, u, pending = _samples(filt, rng, 1500)
    _close([c.travel_bound(t) for t in x[:, 2]], filt.travel_bound(x[:, 2]), "travel_bound")
    _close([c.clearance(p) for p in x[:, :2]], filt.clearance(x[:, :2]), "clearance")
    _close([c.value(xi) for xi in x], filt.value(x), "W")
    _close([c.backup(t) for t in x[:, 2]], filt.backup(x[:, 2]), "backup")
    wm = filt.worst_margin(x, u, pending)
    _close([c.worst_margin(*a) for a in zip(x, u, pending)], wm, "worst_margin")
    assert np.any(wm >= 0) and np.any(wm < 0)  # both sides of the test are exercised
    _close(
        [c.switch_value(a, p) for a, p in zip(x, pending)],
        filt.switch_value(x, pending),
        "switch_value",
    )
    for ua in (None, pending[0]):
        want = filt.certified_mask(x, ua)
        got = [c.certified(xi, ua) for xi in x]
        assert np.array_equal(got, want), name


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_decision_matches(fmu_build, name):
    filt, c = _pair(fmu_build, name)
    rng = np.random.default_rng(7 + sorted(SETTINGS).index(name))
    x, u_rl, pending = _samples(filt, rng, 600)
    # half the states certified, where the decision mostly moves the command
    x[::2] = filt.sample_certified(rng, len(x[::2]))
    u_py, st_py, sl_py = filt.decide(x, u_rl, pending)
    got = [c.decide(*a) for a in zip(x, u_rl, pending)]
    assert [g[1] for g in got] == list(st_py)
    _close([g[0] for g in got], u_py, "u_safe")
    _close([g[2] for g in got], sl_py, "slack")
    assert set(st_py) == {"unchanged", "solved", "infeasible_relaxed"}, set(st_py)


@pytest.mark.parametrize(
    "name, latency", [("ideal", 0.0), ("jacobi", 0.2), ("window_error", 0.1), ("custom", 0.1)]
)
def test_lock_step_closed_loop(fmu_build, name, latency):
    """The plant (slip at the class's ends and inside) driven by C's commands, delayed by
    ``latency``; the Python filter's step (observer included) and C's decide get the same
    measurements, each remembering its own last command: the commands agree every step."""
    filt, c = _pair(fmu_build, name)
    model = filt.model
    rng = np.random.default_rng(11)
    adversary = UnicycleAdversarial(model)
    worst = 0.0
    for j, (x0, slip) in enumerate(zip(filt.sample_certified(rng, 4), (0.0, 0.4, 0.2, 0.3))):
        x = x0.copy()
        filt.reset(x)
        pending_c = np.zeros(2)
        cmds = [np.zeros(2)] * 3
        statuses = set()
        for k in range(60):
            u_rl = adversary(k * model.dt, x) if j % 2 == 0 else rng.uniform(-1.5, 1.5, 2)
            u_py, info = filt.step(x, np.asarray(u_rl, float))
            u_c, status, slack = c.decide(x, u_rl, pending_c)
            assert status == info["status"], (name, j, k)
            worst = max(worst, _close(u_c, u_py, f"{name} start {j} step {k}"))
            assert abs(slack - info["slack"]) <= TOL * max(1.0, abs(info["slack"]))
            statuses.add(status)
            pending_c = u_c
            cmds = [u_c, cmds[0], cmds[1]]
            x = delayed_step(
                model,
                x[None],
                [cm[None] for cm in cmds],
                latency,
                unicycle_disturbance(np.array([slip])),
            )[0]
        assert "solved" in statuses  # the filter did act
    assert worst <= TOL


def _params(**changes) -> UniRobustParams:
    m = Unicycle()
    obst = (ctypes.c_double * 3 * 8)()
    for k, row in enumerate(m.obstacles):
        obst[k] = (ctypes.c_double * 3)(*row)
    p = UniRobustParams(
        m.dt,
        0.4,
        1.2,
        0.0,
        0.0,
        0.0,
        (ctypes.c_double * 3)(0, 0, 0),
        len(m.obstacles),
        obst,
        (ctypes.c_double * 2)(*m.u_min),
        (ctypes.c_double * 2)(*m.u_max),
        9,
        5,
    )
    for key, value in changes.items():
        if key == "state_error":
            value = (ctypes.c_double * 3)(*value)
        setattr(p, key, value)
    return p


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"latency": 0.25}, "latency must be at most dt"),
        ({"latency": 0.1, "latency_min": 0.2}, "latency_min must not exceed latency"),
        ({"state_error": (0.1, -0.1, 0.0)}, "state_error"),
        ({"turn_rate": 2.0}, "turn_rate"),
        ({"slip_max": 4.0}, "slip_max / 2"),
        ({"margin": 0.9}, "margin"),
        ({"grid": 1}, "grid"),
        ({"n_obstacles": 0}, "obstacles.count"),
    ],
)
def test_setup_refuses_by_name(fmu_build, changes, words):
    assert CUnicycleRobust.setup_error(fmu_build.qp_library, _params()) is None
    why = CUnicycleRobust.setup_error(fmu_build.qp_library, _params(**changes))
    assert why is not None and words in why, why
