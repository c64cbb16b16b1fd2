"""Goal reach of saved unicycle policies (``dobcbf.sim.experiments.goal_reach``)."""

import json

import pytest

from dobcbf.sim.experiments.goal_reach import goal_reach, policies, snapshot_name
from dobcbf.sim.rl.train import TrainConfig, train

TINY = dict(net_arch=(16, 16), learning_starts=20, batch_size=16, tensorboard=False, progress=False)


def _tiny_unicycle_run(out, episodes: int, steps: int):
    """A DOB-CBF unicycle run of ``episodes`` episodes of ``steps`` steps, a 16x16 policy."""
    cfg = TrainConfig(
        env="unicycle",
        filter="dob-cbf",
        episodes=episodes,
        seed=0,
        out=str(out),
        env_params={"max_episode_steps": steps},
        **TINY,
    )
    return train(cfg)


def test_policies_lists_snapshots_by_episode_then_the_final_one(tmp_path):
    for name in (snapshot_name(100), snapshot_name(60), "model.zip", "policy_epX.zip"):
        (tmp_path / name).write_bytes(b"")
    assert list(policies(tmp_path)) == ["ep60", "ep100", "final"]


def test_goal_reach_evaluates_each_saved_policy_from_fixed_and_noisy_starts(tmp_path):
    res = _tiny_unicycle_run(tmp_path, episodes=2, steps=20)
    (tmp_path / snapshot_name(1)).write_bytes(res.model.read_bytes())
    reach = goal_reach(tmp_path, episodes=2, start_noise=0.2)
    assert list(reach) == ["ep1", "final"]
    for starts in reach.values():
        assert starts["fixed_start"]["start_noise"] == 0.0
        assert starts["noisy_start"]["start_noise"] == 0.2
        for r in starts.values():
            assert r["episodes"] == 2 and 0.0 <= r["goal_rate"] <= 1.0
            assert r["mean_length"] == 20  # 20 steps of a 16x16 policy do not reach the goal
            assert r["violating"] == 0  # behind the DOB-CBF filter


def test_goal_reach_is_a_unicycle_measure(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"env": "quadrotor2d", "filter": "none"}))
    with pytest.raises(ValueError, match="unicycle measure"):
        goal_reach(tmp_path)


def test_a_frozen_gp_state_neither_records_nor_refits():
    import numpy as np

    from dobcbf.models import Unicycle
    from dobcbf.sim.envs.filter_wrapper import make_filter
    from dobcbf.sim.experiments.goal_reach import frozen
    from dobcbf.sim.rl.train import _filter_state, _restore_filter

    model = Unicycle()
    gp = make_filter("gp-cbf", model)
    gp.reset(model.start)
    x = model.start.copy()
    for _ in range(5):
        gp.step(x, np.array([1.0, 0.2]))
        x = x + 0.05
    state = _filter_state(gp)
    assert frozen(None) is None and frozen(state)["episodes"] > 10**6
    evaluated = make_filter("gp-cbf", model)
    _restore_filter(evaluated, frozen(state))
    assert not evaluated.learning
    evaluated.reset(model.start)  # no refit, and the steps add no data
    for _ in range(3):
        evaluated.step(x, np.array([1.0, 0.0]))
    assert len(evaluated._X) == len(state["_X"]) and evaluated._gps is None


def test_standstill_reports_the_episode_end_and_the_critic_around_the_mean_action(tmp_path):
    """One deterministic episode of a saved policy (its run's env and filter), then the actor
    and the critic at its last observation: the Q grid is the critic's own value at those
    actions, and the action taken is the tanh of the actor's mean."""
    import numpy as np
    import torch

    from dobcbf.sim.experiments.standstill import main, standstill
    from dobcbf.sim.rl.evaluate import load_policy

    res = _tiny_unicycle_run(tmp_path, episodes=1, steps=15)
    out = standstill(res.model, grid=3)
    assert out["steps"] == 15 and out["termination"] == "time_limit"
    assert len(out["state"]) == 3 and 0 <= out["interventions"] <= 15
    assert np.allclose(np.tanh(out["pre_tanh_mean"]), out["action"], atol=1e-6)
    assert out["q_axis"] == [-1.0, 0.0, 1.0] and np.array(out["q"]).shape == (3, 3)
    assert all(s > 0 for s in out["std"])
    model = load_policy(res.model)
    obs = torch.as_tensor([out["observation"]], dtype=torch.float32)
    with torch.no_grad():
        for (i, a0), (j, a1) in [((0, -1.0), (2, 1.0)), ((1, 0.0), (1, 0.0))]:
            q = torch.min(*model.critic(obs, torch.tensor([[a0, a1]]))).item()
            assert out["q"][i][j] == pytest.approx(q, abs=1e-4)  # rounded to 4 decimals
        q = torch.min(*model.critic(obs, torch.tensor([out["action"]]))).item()
    assert out["q_at_action"] == pytest.approx(q, rel=1e-6)  # unicycle: scaled = applied
    with pytest.raises(ValueError, match="grid must be an integer >= 2"):
        standstill(res.model, grid=1)
    with pytest.raises(SystemExit):
        main([str(tmp_path / "nowhere" / "model.zip")])
