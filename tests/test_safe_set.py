"""One safe set per model (``model.safe_distances`` / ``safe_value`` / ``in_safe_set``): the
envs, the plant stub and the demo all read it, so they agree on which states are violations,
down to states a micrometre either side of the edge (issue 16)."""

from __future__ import annotations

import csv
import socket

import numpy as np
import pytest

from dobcbf.demo import rollout
from dobcbf.models import Quadrotor2D, Unicycle
from dobcbf.sim import Quadrotor2DEnv, UnicycleEnv
from dobcbf.sim.hil.plant import Plant

EPS = 1e-6  # m either side of the edge


def _unicycle_edge_states(model: Unicycle) -> tuple[np.ndarray, np.ndarray]:
    """Per obstacle, positions EPS inside and EPS outside its disc, in directions where no
    other disc is near (the arena's discs overlap); headings varied (they do not matter)."""
    inside, outside = [], []
    for k, (cx, cy, r) in enumerate(model.obstacles):
        for a in np.linspace(0.0, 2 * np.pi, 16, endpoint=False):
            e = np.array([np.cos(a), np.sin(a)])
            p_out, p_in = (cx, cy) + (r + EPS) * e, (cx, cy) + (r - EPS) * e
            others = np.delete(model.obstacles, k, axis=0)
            if np.all(np.hypot(*(p_out - others[:, :2]).T) - others[:, 2] > 1e-3):
                outside.append([*p_out, a])  # outside every disc: safe
                inside.append([*p_in, -a])  # inside disc k: a violation
    return np.array(outside), np.array(inside)


def _quadrotor_edge_states(model: Quadrotor2D) -> tuple[np.ndarray, np.ndarray]:
    """Positions EPS inside and EPS outside the keep-in circle, velocities varied."""
    a = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    e = np.stack([np.cos(a), np.sin(a)], -1)
    rest = np.random.default_rng(0).uniform(-1.0, 1.0, (len(a), 4))
    safe = np.hstack([(model.safe_radius - EPS) * e, rest])
    unsafe = np.hstack([(model.safe_radius + EPS) * e, rest])
    return safe, unsafe


CASES = {  # the model under test is the env's own
    "unicycle": (UnicycleEnv, {}, _unicycle_edge_states),
    "unicycle-draft": (UnicycleEnv, {"arena": "draft"}, _unicycle_edge_states),
    "quadrotor2d": (Quadrotor2DEnv, {}, _quadrotor_edge_states),
}


def _env_says_violated(env, x) -> bool:
    _, info = env.reset(options={"state": x})
    assert info["h"].shape == env.unwrapped.model.safe_distances(x).shape
    assert (info["cost"] == 1.0) == bool(np.any(info["h"] < 0))
    return info["cost"] == 1.0


def _plant_says_violated(model, x, tmp_path) -> bool:
    """The plant stub's first CSV row (the state it starts in) and its summary."""
    path = tmp_path / "plant.csv"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free loopback UDP port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"udpin:127.0.0.1:{port}"
    plant = Plant(model, x0=x, mavlink_address=address, can="off", csv_path=str(path))
    try:
        h_min = plant.summary()["h_min"]
    finally:
        plant.close()
    with open(path, newline="") as fh:
        row = next(csv.DictReader(fh))
    assert float(row["h_min"]) == pytest.approx(h_min, rel=1e-8, abs=1e-12)
    assert (h_min < 0) == (row["violation"] == "1")
    return row["violation"] == "1"


def _demo_says_violated(model, x) -> bool:
    run = rollout(model, None, lambda t, x: np.zeros(model.m), x, steps=0)
    return run["violated"]


@pytest.mark.parametrize("case", CASES)
def test_every_user_agrees_on_states_just_inside_and_just_outside(case, tmp_path):
    env_class, env_params, edge_states = CASES[case]
    env = env_class(**env_params)
    model = env.model
    safe, unsafe = edge_states(model)
    assert len(safe) >= 8 and len(unsafe) >= 8
    for x, violated in [*((x, False) for x in safe), *((x, True) for x in unsafe)]:
        value = model.safe_value(x)
        assert (value < 0) == violated and abs(abs(value) - EPS) < 1e-9, (x, value)
        assert model.in_safe_set(x) == (not violated)
        assert _env_says_violated(env, x) == violated, x
        assert _demo_says_violated(model, x) == violated, x
    for x, violated in ((safe[0], False), (unsafe[0], True)):  # real sockets: two states
        assert _plant_says_violated(model, x, tmp_path) == violated, x
    batch = np.vstack([safe, unsafe])
    np.testing.assert_array_equal(
        model.in_safe_set(batch), [True] * len(safe) + [False] * len(unsafe)
    )
    np.testing.assert_array_equal(model.safe_value(batch), [model.safe_value(x) for x in batch])


@pytest.mark.parametrize("model", [Unicycle(), Quadrotor2D()], ids=["unicycle", "quadrotor2d"])
def test_a_non_finite_state_is_never_safe_and_a_wrong_shape_is_named(model):
    x = np.zeros(model.n)
    x[0] = np.nan
    assert model.safe_value(x) == -np.inf and not model.in_safe_set(x)
    with pytest.raises(ValueError, match=f"x must be a state of {model.n} numbers"):
        model.safe_value(np.zeros(model.n + 1))


def test_the_safe_set_is_the_physical_one_without_filter_margins():
    uni = Unicycle(obstacles=[(1.0, 0.0, 0.5)])
    # 0.1 m outside the disc: inside the filter's 1.2x margin, yet no violation.
    assert uni.safe_value([1.6, 0.0, 0.0]) == pytest.approx(0.1, rel=1e-12)
    quad = Quadrotor2D(safe_radius=0.5)
    assert quad.safe_value([0.3, 0.4, 1.0, 5.0, 5.0, 0.0]) == pytest.approx(0.0, abs=1e-15)
    assert quad.in_safe_set([0.3, 0.4, 0.0, 0.0, 0.0, 0.0])  # the edge belongs to the set
