"""Training in the loop as deployed: the env's commands act ``latency`` after their measurement
(the plant of dobcbf.deployed), the filter is built for that latency, runs record it."""

import json
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import dobcbf.sim  # noqa: F401  (registers the envs)
from dobcbf.deployed import delayed_step
from dobcbf.filter import DobCbfFilter
from dobcbf.sim import SafetyFilterWrapper
from dobcbf.sim.envs.filter_wrapper import loop_filter_params
from dobcbf.sim.experiments.protocol import PAPER
from dobcbf.sim.experiments.reproduce_cli import check_latency_methods
from dobcbf.sim.rl.evaluate import evaluate, run_latency
from dobcbf.sim.rl.train import TrainConfig, make_env, train

QUAD = "dobcbf/Quadrotor2D-v0"
DT = 0.01  # the quadrotor's sampling period
FLIP = np.array([1.0, 0.0])  # one rotor full (in the policy's box), the other off: a tumble


@pytest.mark.parametrize(
    "env_name, latency", [(QUAD, DT), (QUAD, 0.015), (QUAD, 2 * DT), ("dobcbf/Unicycle-v0", 0.1)]
)
def test_delayed_env_is_the_delayed_step_loop(env_name, latency):
    env = gym.make(env_name, latency=latency).unwrapped
    model = env.model
    rng = np.random.default_rng(3)
    mid, half = env.hold_command, 0.3 * (model.u_max - model.u_min)
    commands = np.clip(mid + rng.uniform(-half, half, (60, model.m)), model.u_min, model.u_max)
    env.reset(seed=5)
    x = env.state.copy()
    pending = [env.hold_command, env.hold_command]
    for k, u in enumerate(commands):
        _, _, _, _, info = env.step(u)
        cmds = [u, *pending]
        x = delayed_step(model, x, cmds, latency, disturbance=True)
        pending = cmds[:2]
        np.testing.assert_array_equal(env.state, x)
        np.testing.assert_array_equal(info["state"], x)
        np.testing.assert_array_equal(info["u_applied"], u)
        if latency == DT:  # the whole period is the previous command's
            prev = commands[k - 1] if k else env.hold_command
            np.testing.assert_allclose(info["u_acting"], prev, rtol=0, atol=1e-15)


def test_delayed_env_passes_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(QUAD, latency=DT).unwrapped, skip_render_check=True)


def test_latency_zero_is_the_ideal_loop_and_dt_delays_by_one_command():
    """The same commands at latency 0 and dt: the delayed state is the ideal loop's one step
    late (the hold command first), not the ideal loop itself."""
    ideal = gym.make(QUAD, disturbance=False).unwrapped
    late = gym.make(QUAD, disturbance=False, latency=DT).unwrapped
    start = {"state": ideal.reference[0]}
    ideal.reset(options=start)
    late.reset(options=start)
    late.step(late.hold_command)  # hover from a hovering start: the state barely moves
    ideal.reset(options={"state": late.state})
    u = np.array([0.9, 0.3])
    ideal.step(u)
    late.step(u)  # the hold command still acts here
    assert not np.allclose(late.state, ideal.state)
    late.step(u)  # now u acts; ideal takes its second step with u from where it was
    ideal.step(u)
    assert np.linalg.norm(late.state - ideal.state) < np.linalg.norm(ideal.state - start["state"])


def _flights(filt, env, actions, episodes=3, steps=200):
    """Episodes of ``filt`` in front of the bare ``env`` from the env's own starts, flown on
    past a crash (the plant keeps its state): ``(left the safe set, crashed, monitor
    flagged)``, counted in episodes."""
    violated = crashed = flagged = 0
    for ep in range(episodes):
        env.reset(seed=ep)
        filt.reset(env.state.copy(), u_applied=env.hold_command)
        bad = crash = flag = False
        for _ in range(steps):
            u, finfo = filt.step(env.state.copy(), actions())
            _, _, term, _, info = env.step(np.clip(u, env.model.u_min, env.model.u_max))
            bad |= bool(info["cost"])
            crash |= term
            flag |= finfo["status"] == "out_of_class"
        violated, crashed, flagged = violated + bad, crashed + crash, flagged + flag
    return violated, crashed, flagged


def test_at_latency_dt_the_aware_filter_keeps_the_circle_and_the_ideal_loop_one_does_not():
    """Flip commands from the env's starts, commands acting dt after their measurement: the
    filter built for latency dt keeps every episode in the circle and in the task. The one
    certified for the ideal loop feeds its observer the wrong command (the one it just
    returned, not the one acting), so its estimate leaves the class, its recovery cuts the
    thrust, the vehicle crashes (the env ends the episode) and, flown on, leaves the circle
    (measured: 5 of 6 starts)."""
    env = gym.make(QUAD, latency=DT).unwrapped
    aware = DobCbfFilter.for_model(env.model, "robust", latency=DT, latency_min=DT)
    ideal = DobCbfFilter.for_model(env.model, "robust")
    assert _flights(aware, env, lambda: FLIP) == (0, 0, 0)
    violated, crashed, flagged = _flights(ideal, env, lambda: FLIP)
    assert violated >= 2 and crashed >= violated and flagged >= violated


def test_wrapped_env_at_latency_dt_random_commands_never_violate():
    """What training runs: the wrapper builds dob-cbf for the env's latency; random policy
    commands from the env's starts never leave the circle."""
    wenv = SafetyFilterWrapper(gym.make(QUAD, latency=DT), "dob-cbf")
    assert (wenv.filter.latency, wenv.filter.latency_min) == (DT, DT)
    wenv.action_space.seed(0)
    violated = relaxed = 0
    for ep in range(3):
        _, info = wenv.reset(seed=10 + ep)
        for _ in range(200):
            _, _, term, trunc, info = wenv.step(wenv.action_space.sample())
            violated += info["cost"]
            relaxed += info["filter_status"] == "infeasible_relaxed"
            if term or trunc:
                break
    assert violated == 0
    assert relaxed == 0


def test_wrapper_refuses_a_filter_object_built_for_another_latency():
    env = gym.make(QUAD, latency=DT)
    ideal = DobCbfFilter.for_model(env.unwrapped.model, "robust")
    with pytest.raises(ValueError, match=r"latency = 0.01 s .* built for latency = 0.0"):
        SafetyFilterWrapper(env, ideal)
    window = DobCbfFilter.for_model(env.unwrapped.model, "robust", latency=2 * DT)
    assert SafetyFilterWrapper(env, window).filter is window  # [0, 2 dt] holds dt


@pytest.mark.parametrize("bad", [-0.01, 0.0201, float("nan"), float("inf"), "fast"])
def test_bad_latency_refused_naming_it(bad):
    with pytest.raises(ValueError, match="latency"):
        gym.make(QUAD, latency=bad)
    with pytest.raises(ValueError, match="latency"):
        TrainConfig(env="quadrotor2d", latency=bad).validate()


def test_cli_refuses_a_bad_latency(capsys):
    from dobcbf.cli import main

    with pytest.raises(SystemExit):
        main(["train", "--env", "quadrotor2d", "--out", "unused", "--latency", "-0.01"])
    assert "--latency must be seconds >= 0, got '-0.01'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "env, filt, params, named",
    [
        ("quadrotor2d", "gp-cbf", {}, "filter 'gp-cbf'"),
        ("quadrotor2d", "dob-cbf", {"config": "paper"}, "config 'paper'"),
        ("quadrotor2d", "dob-cbf", {"config": "nominal"}, "config 'nominal'"),
        ("unicycle", "dob-cbf", {}, "config 'paper'"),  # the unicycle's default
    ],
)
def test_filters_that_model_no_latency_are_refused_by_name(env, filt, params, named):
    cfg = TrainConfig(env=env, filter=filt, filter_params=params, latency=0.01)
    with pytest.raises(ValueError, match=f"{named} does not model latency"):
        cfg.validate()
    # at latency 0 the same configuration is fine
    TrainConfig(env=env, filter=filt, filter_params=params).validate()


def test_none_and_robust_run_in_a_delayed_loop_and_latency_stays_out_of_filter_params():
    model = make_env(TrainConfig(env="unicycle"), filtered=False).unwrapped.model
    assert loop_filter_params("none", model, 0.2) == {}
    robust = loop_filter_params("dob-cbf", model, 0.2, {"config": "robust"})
    assert robust == {"config": "robust", "latency": 0.2, "latency_min": 0.2}
    with pytest.raises(ValueError, match="'latency_min' is set from the plant's latency"):
        loop_filter_params("dob-cbf", model, 0.2, {"config": "robust", "latency_min": 0.1})
    with pytest.raises(ValueError, match="not env_params"):
        TrainConfig(env="unicycle", env_params={"latency": 0.1}).validate()


def test_reproduce_refuses_latency_for_methods_without_it_by_label():
    quad = PAPER["quadrotor2d"]
    with pytest.raises(ValueError, match="method 'DOB-CBF' of quadrotor2d: .*config 'paper'"):
        check_latency_methods([quad], DT)  # the paper barrier comes first
    gp = replace(quad, methods=tuple(m for m in quad.methods if m.filter == "gp-cbf"))
    with pytest.raises(ValueError, match="method 'GP-CBF' of quadrotor2d: .*filter 'gp-cbf'"):
        check_latency_methods([gp], DT)
    robust = [m for m in quad.methods if m.params.get("config") == "robust"]
    check_latency_methods([replace(quad, methods=tuple(robust))], DT)  # no error


def test_run_records_its_latency_and_a_resume_with_another_is_refused(tmp_path):
    out = tmp_path / "run"
    tiny = dict(
        env="quadrotor2d",
        filter="dob-cbf",
        episodes=1,
        out=str(out),
        net_arch=(16, 16),
        learning_starts=10,
        batch_size=8,
        buffer_size=500,
        tensorboard=False,
        progress=False,
        env_params={"max_episode_steps": 20},
    )
    res = train(TrainConfig(**tiny, latency=DT))
    assert res.episodes == 1
    assert json.loads((out / "config.json").read_text())["latency"] == DT
    assert run_latency(out) == DT
    with pytest.raises(ValueError, match=r"different latency 0.01 \(asked: 0.0\)"):
        train(TrainConfig(**tiny))
    short = {"max_episode_steps": 20}
    rec = evaluate(out, "quadrotor2d", "dob-cbf", 1, env_params=short, latency=run_latency(out))
    assert (rec[0]["length"], rec[0]["violated"]) == (20, False)
    with pytest.raises(ValueError, match="filter 'gp-cbf' does not model latency"):
        evaluate(out, "quadrotor2d", "gp-cbf", 1, env_params=short, latency=DT)
