"""SafetyFilterWrapper: filter choices, observer reset, info keys, errors."""

import gymnasium as gym
import numpy as np
import pytest

import dobcbf.sim  # noqa: F401
from dobcbf.filter import DobCbfFilter, GpCbfFilter
from dobcbf.sim import FILTER_CHOICES, SafetyFilterWrapper
from dobcbf.sim.envs.filter_wrapper import NoFilter


def _wrapped(filter="dob-cbf", env_id="dobcbf/Unicycle-v0", **kw):
    return SafetyFilterWrapper(gym.make(env_id, **kw), filter)


def test_default_builds_dob_cbf_for_the_env_model():
    env = _wrapped()
    # the paper configuration, stepped by the compiled core (DobCbfFilter.for_model's default)
    assert env.filter.backend == "c" and env.filter.config == "paper"
    assert env.filter.model is env.unwrapped.model
    assert env.filter.reference.observer is not None
    ref = SafetyFilterWrapper(gym.make("dobcbf/Unicycle-v0"), "dob-cbf", backend="python").filter
    assert isinstance(ref, DobCbfFilter) and ref.observer is not None


@pytest.mark.parametrize("name", FILTER_CHOICES)
def test_every_filter_choice_steps_and_reports(name):
    env = _wrapped(name)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 0.5]))
    for key in ("u_rl", "u_safe", "d_hat", "intervened", "filter_status", "est_error", "cost"):
        assert key in info, key
    np.testing.assert_allclose(info["u_safe"], info["u_applied"])


def test_filter_classes_by_name():
    assert isinstance(_wrapped("none").filter, NoFilter)
    assert isinstance(_wrapped("gp-cbf").filter, GpCbfFilter)
    nominal = SafetyFilterWrapper(gym.make("dobcbf/Unicycle-v0"), "dob-cbf", config="nominal")
    assert nominal.filter.config == "nominal" and nominal.filter.reference.observer is None


def test_reset_resets_the_observer():
    env = _wrapped()
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([1.0, 0.0]))
    assert np.linalg.norm(info["d_hat"]) > 0.1  # the slip is being estimated
    env.reset(seed=1)
    # after reset the estimate starts again from zero, at the new initial state
    _, _, _, _, info = env.step(np.array([1.0, 0.0]))
    assert np.allclose(info["d_hat"], 0.0)


def test_reset_uses_the_plant_state_after_reset(monkeypatch):
    env = _wrapped()
    seen = []
    monkeypatch.setattr(env.filter, "reset", lambda x0: seen.append(np.array(x0)))
    env.reset(options={"state": [1.0, -2.5, 0.3]})
    np.testing.assert_allclose(seen[-1], [1.0, -2.5, 0.3])


def test_filter_keeps_unicycle_out_of_obstacle_under_adversarial_commands():
    from dobcbf.controllers import UnicycleAdversarial

    for name, expect_violation in (("none", True), ("dob-cbf", False)):
        env = _wrapped(name)
        env.reset(seed=0)
        ctl = UnicycleAdversarial(env.unwrapped.model, speed=1.0)
        violated = False
        for _ in range(150):
            u = np.clip(ctl(0.0, env.unwrapped.state), -1.0, 1.0)
            _, _, term, trunc, info = env.step(u)
            violated |= info["cost"] > 0
        assert violated == expect_violation, name


def test_action_space_is_the_policy_box_not_the_plant_box():
    env = _wrapped(env_id="dobcbf/Quadrotor2D-v0")
    np.testing.assert_array_equal(env.action_space.low, [0, 0])
    np.testing.assert_array_equal(env.action_space.high, [1, 1])
    np.testing.assert_array_equal(env.unwrapped.action_space.high, [2, 2])


def test_custom_filter_object_and_errors():
    env = gym.make("dobcbf/Unicycle-v0")
    custom = NoFilter(env.unwrapped.model)
    assert SafetyFilterWrapper(env, custom).filter is custom
    with pytest.raises(ValueError, match="unknown filter 'cbf'"):
        SafetyFilterWrapper(env, "cbf")
    with pytest.raises(ValueError, match="reset"):
        SafetyFilterWrapper(env, object())
    wrapped = SafetyFilterWrapper(env, "dob-cbf")
    wrapped.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        wrapped.step(np.array([np.nan, 0.0]))
