"""Training: the replay buffer holds u_safe, every filter choice trains and logs, runs resume."""

import csv
import shutil

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

import dobcbf.sim  # noqa: F401
from dobcbf.sim import FILTER_CHOICES, SafetyFilterWrapper
from dobcbf.sim.rl.episode_log import CSV_COLUMNS, _EpisodeAccumulator, read_episodes
from dobcbf.sim.rl.safe_sac import SafeSAC
from dobcbf.sim.rl.train import TrainConfig, train, violation_rates

TINY = dict(
    net_arch=(16, 16),
    learning_starts=50,
    batch_size=16,
    tensorboard=False,
    progress=False,
    buffer_size=5000,
)


class _Record(BaseCallback):
    def __init__(self):
        super().__init__()
        self.infos, self.rewards = [], []

    def _on_step(self):
        self.infos.append(dict(self.locals["infos"][0]))
        self.rewards.append(float(self.locals["rewards"][0]))
        return True


def _sac(env, net_arch=(16, 16), buffer_size=5000, **kw) -> SafeSAC:
    """A small SafeSAC on the CPU (seed 0, batches of 16)."""
    return SafeSAC(
        "MlpPolicy",
        env,
        batch_size=16,
        policy_kwargs={"net_arch": list(net_arch)},
        seed=0,
        device="cpu",
        buffer_size=buffer_size,
        **kw,
    )


def _learn(env, steps, learning_starts=1000):
    model = _sac(DummyVecEnv([lambda: env]), learning_starts=learning_starts)
    rec = _Record()
    model.learn(steps, callback=rec)
    return model, rec.infos


def test_replay_buffer_holds_u_safe_not_u_rl():
    env = SafetyFilterWrapper(gym.make("dobcbf/Quadrotor2D-v0"), "dob-cbf")
    model, infos = _learn(env, 300)
    buf = model.replay_buffer.actions[: len(infos), 0, :]
    u_safe = np.array([i["u_safe"] for i in infos])
    u_rl = np.array([i["u_rl"] for i in infos])
    np.testing.assert_allclose(buf, model.policy.scale_action(u_safe), atol=1e-6)
    changed = np.array([i["intervened"] for i in infos])
    assert changed.sum() >= 5, "the filter should have acted on random thrust commands"
    assert np.all(np.abs(buf[changed] - model.policy.scale_action(u_rl[changed])).max(1) > 1e-4)


class _ConstantFilter:
    """Replaces every command by one outside the policy's box (the plant's wider box)."""

    def reset(self, x0):
        pass

    def step(self, x, u_rl):
        return np.array([1.5, -0.7]), {"intervened": True}


def test_buffer_stores_applied_actions_outside_the_policy_box_unclipped():
    env = SafetyFilterWrapper(gym.make("dobcbf/Unicycle-v0"), _ConstantFilter())
    model, infos = _learn(env, 120, learning_starts=60)  # includes gradient steps
    np.testing.assert_allclose(
        model.replay_buffer.actions[:120, 0, :], np.tile([1.5, -0.7], (120, 1)), atol=1e-6
    )


def _learn_with_penalty(env, steps, beta):
    model = _sac(DummyVecEnv([lambda: env]), learning_starts=steps + 1, intervention_penalty=beta)
    rec = _Record()
    model.learn(steps, callback=rec)
    return model, rec


def test_intervention_penalty_also_stores_each_replaced_proposal_with_a_lower_reward():
    env = SafetyFilterWrapper(gym.make("dobcbf/Unicycle-v0"), _ConstantFilter())
    model, rec = _learn_with_penalty(env, 50, beta=0.5)
    buf = model.replay_buffer
    assert buf.pos == 100  # every step replaced: the applied row, then the proposal's
    u_rl = np.array([i["u_rl"] for i in rec.infos])  # the unicycle's policy box is [-1, 1]^2
    np.testing.assert_allclose(buf.actions[0:100:2, 0], np.tile([1.5, -0.7], (50, 1)), atol=1e-6)
    np.testing.assert_allclose(buf.actions[1:100:2, 0], u_rl, atol=1e-6)
    gap = np.sum((u_rl - [1.5, -0.7]) ** 2, axis=1)
    np.testing.assert_allclose(buf.rewards[0:100:2, 0], rec.rewards, rtol=1e-6)
    np.testing.assert_allclose(
        buf.rewards[1:100:2, 0], np.array(rec.rewards) - 0.5 * gap, rtol=1e-5, atol=1e-6
    )
    # Both rows share the observation, the real next observation and the done flag.
    for field in ("observations", "next_observations", "dones"):
        arr = getattr(buf, field)
        np.testing.assert_array_equal(arr[0:100:2], arr[1:100:2])


def test_intervention_penalty_adds_nothing_where_the_filter_let_the_proposal_through():
    env = SafetyFilterWrapper(gym.make("dobcbf/Unicycle-v0"), "none")
    model, rec = _learn_with_penalty(env, 60, beta=1.0)
    assert model.replay_buffer.pos == 60


def test_intervention_penalty_with_vectorized_envs_duplicates_the_unfiltered_env_row():
    envs = [
        lambda: SafetyFilterWrapper(gym.make("dobcbf/Unicycle-v0"), _ConstantFilter()),
        lambda: SafetyFilterWrapper(gym.make("dobcbf/Unicycle-v0"), "none"),
    ]
    model = _sac(DummyVecEnv(envs), (16,), 500, learning_starts=100, intervention_penalty=2.0)
    model.learn(40)  # 20 vector steps, each with a filtered env: 2 rows per vector step
    buf = model.replay_buffer
    assert buf.pos == 40
    applied, extra = slice(0, 40, 2), slice(1, 40, 2)
    # env 1 (no filter): the extra row is its own transition again, reward unchanged
    np.testing.assert_array_equal(buf.actions[applied, 1], buf.actions[extra, 1])
    np.testing.assert_array_equal(buf.rewards[applied, 1], buf.rewards[extra, 1])
    # env 0 (always replaced): the extra row is the proposal, with a lower reward
    assert np.all(buf.rewards[extra, 0] < buf.rewards[applied, 0])


@pytest.mark.parametrize("beta", [-0.1, float("nan"), float("inf")])
def test_bad_intervention_penalty_is_rejected(tmp_path, beta):
    with pytest.raises(ValueError, match="intervention_penalty"):
        TrainConfig(out=str(tmp_path), intervention_penalty=beta).validate()
    with pytest.raises(ValueError, match="intervention_penalty"):
        _sac(gym.make("dobcbf/Unicycle-v0"), (8,), 100, intervention_penalty=beta)


def test_a_resumed_run_keeps_its_intervention_penalty(tmp_path):
    base = dict(
        env="unicycle",
        filter="dob-cbf",
        seed=0,
        out=str(tmp_path),
        checkpoint_every=1,
        env_params={"max_episode_steps": 30},
        **TINY,
    )
    train(TrainConfig(episodes=1, intervention_penalty=0.3, **base))
    assert SafeSAC.load(tmp_path / "checkpoint" / "model.zip").intervention_penalty == 0.3
    with pytest.raises(ValueError, match="different intervention_penalty"):
        train(TrainConfig(episodes=2, intervention_penalty=0.0, **base))
    assert train(TrainConfig(episodes=2, intervention_penalty=0.3, **base)).episodes == 2


def test_ent_coef_reaches_sac_is_checked_and_kept_on_resume(tmp_path):
    """``ent_coef`` in stable-baselines3's forms: a learned coefficient starts where asked, a
    fixed one stays; bad values are refused naming the option (config and CLI); a resumed run
    refuses another coefficient."""
    import argparse
    import math

    from dobcbf.sim.rl.train_cli import ent_coef_argument

    base = dict(env="unicycle", filter="dob-cbf", seed=0, checkpoint_every=1, **TINY)
    base["env_params"] = {"max_episode_steps": 30}
    out = tmp_path / "learned"
    train(TrainConfig(episodes=1, ent_coef="auto_0.1", out=str(out), **base))
    model = SafeSAC.load(out / "checkpoint" / "model.zip")
    assert model.ent_coef == "auto_0.1"
    assert math.exp(model.log_ent_coef.item()) == pytest.approx(0.1, rel=0.05)  # a few updates
    with pytest.raises(ValueError, match="different ent_coef 'auto_0.1'"):
        train(TrainConfig(episodes=2, out=str(out), **base))  # default "auto"
    fixed = tmp_path / "fixed"
    train(TrainConfig(episodes=1, ent_coef=0.05, out=str(fixed), **base))
    fixed_coef = SafeSAC.load(fixed / "checkpoint" / "model.zip").ent_coef_tensor.item()
    assert fixed_coef == pytest.approx(0.05, rel=1e-7)  # float32
    for bad in ("auto_", "auto_-1", "0", "nan", "inf", "often"):
        with pytest.raises(ValueError, match="ent_coef must be 'auto', 'auto_X' or a number"):
            TrainConfig(out=str(tmp_path), ent_coef=bad).validate()
        with pytest.raises(argparse.ArgumentTypeError, match="--ent-coef must be"):
            ent_coef_argument(bad)
    assert ent_coef_argument("auto_.1") == "auto_0.1" and ent_coef_argument("0.2") == 0.2


def test_safe_sac_refuses_an_env_without_u_safe():
    model = _sac(gym.make("dobcbf/Unicycle-v0"), (8,), 100, learning_starts=10)
    with pytest.raises(RuntimeError, match="u_safe"):
        model.learn(5)


@pytest.mark.parametrize("filt", FILTER_CHOICES)
def test_each_filter_trains_a_few_hundred_steps_and_writes_the_csv(tmp_path, filt):
    cfg = TrainConfig(
        env="unicycle",
        filter=filt,
        episodes=4,
        seed=0,
        out=str(tmp_path),
        env_params={"max_episode_steps": 60},
        **TINY,
    )
    res = train(cfg)
    assert res.episodes == 4 and res.total_steps == 240 and res.model.exists()
    with open(res.csv) as fh:
        header = next(csv.reader(fh))
    assert header == CSV_COLUMNS
    rows = read_episodes(res.csv)
    assert [r["episode"] for r in rows] == [1, 2, 3, 4]
    assert all(r["length"] == 60 for r in rows)
    assert all(r["violated"] in (0.0, 1.0) for r in rows)
    assert all(np.isfinite(r["est_error"]) for r in rows)  # the true disturbance is known
    if filt == "none":
        assert all(r["interventions"] == 0 and r["mean_du"] == 0 for r in rows)
        assert all(r["infeasible_steps"] == 0 for r in rows)
    # Uniform random warm-up actions almost never sit at a corner of the policy box.
    assert all(0.0 <= r["rl_at_corner"] <= 0.05 for r in rows)


def test_corner_share_counts_proposals_at_a_corner_of_the_policy_box_only():
    acc = _EpisodeAccumulator(np.array([0.0, -1.0]), np.array([1.0, 1.0]))
    corners = ([1.0, -1.0], [0.995, 0.99], [0.0, 1.0])  # within 2 % of the span of a bound
    others = ([1.0, 0.0], [0.5, 0.5], [0.9, -1.0])  # an edge, the middle, 10 % off a bound
    for u_rl in corners + others:
        acc.add(0.0, {"u_rl": np.array(u_rl)})
    assert acc.at_corner == 3 and acc.length == 6


def test_infeasible_steps_count_the_steps_whose_barrier_rows_were_not_all_met():
    acc = _EpisodeAccumulator()
    for status in ("unchanged", "solved", "infeasible_relaxed", "solver_failed", "solved"):
        acc.add(0.0, {"filter_status": status})
    assert acc.infeasible == 2


def test_quadrotor_trains_with_dob_cbf(tmp_path):
    cfg = TrainConfig(
        env="quadrotor2d",
        filter="dob-cbf",
        episodes=3,
        out=str(tmp_path),
        env_params={"max_episode_steps": 80},
        **TINY,
    )
    rows = read_episodes(train(cfg).csv)
    assert len(rows) == 3
    assert all(0 <= r["infeasible_steps"] <= r["length"] for r in rows)


def test_run_resumes_from_its_checkpoint_and_skips_when_done(tmp_path):
    base = dict(
        env="unicycle",
        filter="gp-cbf",
        seed=1,
        out=str(tmp_path),
        checkpoint_every=2,
        env_params={"max_episode_steps": 40},
        **TINY,
    )
    first = train(TrainConfig(episodes=2, **base))
    assert first.episodes == 2 and (tmp_path / "checkpoint" / "replay.pkl").exists()
    second = train(TrainConfig(episodes=5, **base))  # continues at episode 3
    rows = read_episodes(second.csv)
    assert [r["episode"] for r in rows] == [1, 2, 3, 4, 5]
    assert second.total_steps == 200
    again = train(TrainConfig(episodes=5, **base))  # finished: returns at once
    assert again.total_steps == 200 and len(read_episodes(again.csv)) == 5
    with pytest.raises(ValueError, match="different filter"):
        train(TrainConfig(episodes=5, **{**base, "filter": "dob-cbf"}))


def test_a_finished_run_kept_without_its_checkpoint_is_not_trained_again(tmp_path):
    """As committed (model, CSV, config; the 116 MB replay buffer left out), a finished run is
    finished: reproduce over a results folder must not retrain it, nor delete its CSV. An
    unfinished CSV without a checkpoint is kept aside before a fresh start, never deleted."""
    base = dict(
        env="unicycle",
        filter="none",
        seed=3,
        out=str(tmp_path),
        checkpoint_every=2,
        env_params={"max_episode_steps": 30},
        **TINY,
    )
    first = train(TrainConfig(episodes=2, **base))
    shutil.rmtree(tmp_path / "checkpoint")
    csv_before = first.csv.read_text()
    model_before = first.model.read_bytes()
    again = train(TrainConfig(episodes=2, **base))
    assert (again.episodes, again.total_steps) == (2, first.total_steps) == (2, 60)
    assert again.csv.read_text() == csv_before and again.model.read_bytes() == model_before
    with pytest.raises(ValueError, match="finished run of 2 episodes without its checkpoint"):
        train(TrainConfig(episodes=3, **base))
    assert again.csv.read_text() == csv_before  # refused before touching anything

    first.model.unlink()  # an interrupted run's CSV, its checkpoint lost
    with pytest.warns(UserWarning, match="kept as episodes.1.csv"):
        fresh = train(TrainConfig(episodes=1, **base))
    assert (tmp_path / "episodes.1.csv").read_text() == csv_before
    assert len(read_episodes(fresh.csv)) == 1


def test_gp_filter_data_survives_a_resume(tmp_path):
    from dobcbf.models import Unicycle
    from dobcbf.sim.envs.filter_wrapper import make_filter
    from dobcbf.sim.rl.train import _filter_state, _restore_filter

    model = Unicycle()
    gp = make_filter("gp-cbf", model)
    gp.reset(model.start)
    x = model.start.copy()
    for _ in range(5):
        u, _ = gp.step(x, np.array([1.0, 0.2]))
        x = x + 0.1
    state = _filter_state(gp)
    fresh = make_filter("gp-cbf", model)
    _restore_filter(fresh, state)
    assert len(fresh._X) == len(gp._X) == 4 and fresh.episodes == gp.episodes


def test_violation_rates_per_block():
    rows = [{"violated": v} for v in [1, 0, 0, 0, 1, 1, 0, 0]]
    assert violation_rates(rows, 4) == [0.25, 0.5]


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"env": "cartpole"}, "unknown env"),
        ({"filter": "cbf"}, "unknown filter"),
        ({"episodes": 0}, "episodes"),
        ({"net_arch": ()}, "net_arch"),
    ],
)
def test_bad_config_is_rejected(tmp_path, kw, msg):
    with pytest.raises(ValueError, match=msg):
        TrainConfig(out=str(tmp_path), **kw).validate()


def test_tensorboard_logs_are_written(tmp_path):
    pytest.importorskip("tensorboard")  # a dev dependency
    cfg = TrainConfig(
        env="unicycle",
        episodes=2,
        out=str(tmp_path),
        env_params={"max_episode_steps": 40},
        **{**TINY, "tensorboard": True, "learning_starts": 10},
    )
    train(cfg)
    events = list((tmp_path / "tb").rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0


def test_eval_of_a_gp_cbf_run_keeps_the_gp_it_learned(tmp_path):
    from dobcbf.sim.rl.evaluate import evaluate, learned_filter_state

    cfg = TrainConfig(
        env="unicycle",
        filter="gp-cbf",
        episodes=2,
        out=str(tmp_path),
        env_params={"max_episode_steps": 30},
        **TINY,
    )
    res = train(cfg)
    state = learned_filter_state(tmp_path, "gp-cbf")
    assert state is not None and len(state["_X"]) > 0 and state["_gps"] is not None
    assert learned_filter_state(tmp_path, "dob-cbf") is None  # another filter: nothing to load
    rec = evaluate(
        res.model,
        "unicycle",
        "gp-cbf",
        episodes=1,
        filter_state=state,
        env_params={"max_episode_steps": 5},
    )[0]
    assert np.abs(rec["d_hat"]).max() > 0  # the trained GP, not an empty one
    blank = evaluate(
        res.model, "unicycle", "gp-cbf", episodes=1, env_params={"max_episode_steps": 5}
    )[0]
    assert np.abs(blank["d_hat"]).max() == 0


def test_resuming_a_run_whose_csv_predates_a_column_keeps_one_table(tmp_path):
    base = dict(
        env="unicycle",
        filter="none",
        seed=0,
        out=str(tmp_path),
        checkpoint_every=2,
        env_params={"max_episode_steps": 30},
        **TINY,
    )
    first = train(TrainConfig(episodes=2, **base))
    with open(first.csv, newline="") as fh:
        old = [{k: v for k, v in r.items() if k != "rl_at_corner"} for r in csv.DictReader(fh)]
    old_columns = [c for c in CSV_COLUMNS if c != "rl_at_corner"]
    with open(first.csv, "w", newline="") as fh:  # the layout an older version wrote
        writer = csv.DictWriter(fh, fieldnames=old_columns)
        writer.writeheader()
        writer.writerows(old)
    second = train(TrainConfig(episodes=4, **base))
    with open(second.csv, newline="") as fh:
        lines = list(csv.reader(fh))
    assert lines[0] == old_columns
    assert all(len(line) == len(old_columns) for line in lines)
    assert [r["episode"] for r in read_episodes(second.csv)] == [1, 2, 3, 4]
