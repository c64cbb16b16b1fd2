"""The benchmark envs: gymnasium contract, seeding, task rules, info keys, rendering."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dobcbf.sim  # noqa: F401  (registers the ids)
from dobcbf.sim import Quadrotor2DEnv, UnicycleEnv

IDS = ["dobcbf/Unicycle-v0", "dobcbf/UnicycleDraft-v0", "dobcbf/Quadrotor2D-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", IDS)
def test_reset_is_seeded_and_info_has_safety_keys(env_id):
    a, b = gym.make(env_id), gym.make(env_id)
    oa, ia = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    np.testing.assert_array_equal(oa, ob)
    assert set(ia) >= {"cost", "h", "state"}
    u = (a.action_space.low + a.action_space.high) / 2
    _, _, _, _, info = a.step(u)
    assert set(info) >= {"cost", "h", "u_applied", "disturbance"}
    np.testing.assert_allclose(info["u_applied"], u)


def test_disturbance_is_on_by_default_and_off_by_keyword():
    on = gym.make("dobcbf/Unicycle-v0")
    off = gym.make("dobcbf/Unicycle-v0", disturbance=False)
    for env in (on, off):
        env.reset(seed=0)
    _, _, _, _, i_on = on.step(np.array([1.0, 0.0]))
    _, _, _, _, i_off = off.step(np.array([1.0, 0.0]))
    # heading 0: the loss of traction slows the unicycle by slip * cos^2(0) = 0.4 m/s
    assert i_on["state"][0] < i_off["state"][0] - 0.05
    assert np.all(i_off["disturbance"] == 0)
    assert i_on["disturbance"][0] == pytest.approx(-0.4)


def test_unicycle_reaches_goal_terminates_with_bonus():
    env = UnicycleEnv(disturbance=False)
    env.reset(seed=0)
    goal = env.model.goal
    _, _, _, _, _ = env.step(np.zeros(2))
    env.state = np.array([goal[0] - 0.35, goal[1], 0.0])
    env._on_reset()
    _, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0]))
    assert terminated and not truncated and info["termination"] == "goal"
    assert reward > 1.0


def test_unicycle_noisy_starts_lie_in_the_filters_certified_set():
    """The filter's guarantee starts from its certified set; the default start is in it, and
    noisy starts (draft arena: the nearest margin disc is 0.21 m away) are redrawn until they
    are."""
    from dobcbf.filter import DobCbfFilter

    env = UnicycleEnv(start_noise=0.6, arena="draft")
    filt = DobCbfFilter.for_model(env.model)
    assert filt.certified_set(env.model.start)
    starts = []
    for seed in range(40):
        env.reset(seed=seed)
        starts.append(env.state.copy())
        assert filt.certified_set(env.state)
    starts = np.array(starts)
    assert np.ptp(starts[:, 0]) > 0.5  # the noise is there
    # Without the redraw some of these draws would start outside it.
    rng = np.random.default_rng(0)
    raw = env.model.start + np.c_[rng.uniform(-0.6, 0.6, (200, 2)), np.zeros(200)]
    assert not all(filt.certified_set(x) for x in raw)


def test_unicycle_arenas_three_discs_by_default_and_the_draft_kept_under_its_own_id():
    from dobcbf.models import Unicycle

    three = gym.make("dobcbf/Unicycle-v0").unwrapped.model
    draft = gym.make("dobcbf/UnicycleDraft-v0").unwrapped.model
    assert three.obstacles.shape == (3, 3)
    np.testing.assert_array_equal(draft.obstacles, Unicycle().obstacles)  # the draft's five
    assert UnicycleEnv(arena="draft").model.obstacles.shape == (5, 3)
    # one disc's margin cuts the straight route start -> goal, the other two do not
    a, b = three.start[:2], three.goal
    t = np.clip([(c[:2] - a) @ (b - a) / ((b - a) @ (b - a)) for c in three.obstacles], 0, 1)
    dist = [np.hypot(*(a + ti * (b - a) - c[:2])) for ti, c in zip(t, three.obstacles)]
    blocked = [d < 1.2 * c[2] for d, c in zip(dist, three.obstacles)]
    assert blocked == [True, False, False]
    # room to pass between every two margins (and beyond the filter's stand-off of ~0.3 m each)
    for i in range(3):
        for j in range(i + 1, 3):
            ci, cj = three.obstacles[i], three.obstacles[j]
            assert np.hypot(*(ci[:2] - cj[:2])) - 1.2 * (ci[2] + cj[2]) > 0.85


def test_unicycle_reward_is_the_papers_times_the_arenas_scale():
    """Same step in both arenas (no disc nearby): the three-disc arena pays 10x the draft's."""
    rewards = {}
    for env_id in ("dobcbf/Unicycle-v0", "dobcbf/UnicycleDraft-v0"):
        env = gym.make(env_id, disturbance=False).unwrapped
        env.reset(options={"state": [-2.5, -2.5, np.pi / 4]})
        _, rewards[env_id], *_ = env.step(np.array([1.0, 0.0]))
    assert rewards["dobcbf/UnicycleDraft-v0"] == pytest.approx(0.2)  # 1 m/s for 0.2 s, at goal
    assert rewards["dobcbf/Unicycle-v0"] == pytest.approx(2.0)
    assert UnicycleEnv(reward_scale=1.0).reward_scale == 1.0
    with pytest.raises(ValueError, match="reward_scale"):
        UnicycleEnv(reward_scale=0.0)


def test_unicycle_step_cost_is_taken_off_every_step_standing_included():
    """``step_cost``: the same step pays ``scale * (progress - step_cost)``; standing still
    costs ``scale * step_cost`` a step (zero with the paper's reward), the goal still adds 1."""
    rewards = {}
    for cost in (0.0, 0.05):
        env = UnicycleEnv(disturbance=False, step_cost=cost)
        env.reset(options={"state": [-2.5, -2.5, np.pi / 4]})
        _, move, *_ = env.step(np.array([1.0, 0.0]))
        _, stand, *_ = env.step(np.array([0.0, 0.0]))
        env.reset(options={"state": [2.5 - 0.25, 2.5, 0.0]})
        _, goal, terminated, *_ = env.step(np.array([1.0, 0.0]))
        assert terminated
        rewards[cost] = (move, stand, goal)
    assert rewards[0.0][1] == 0.0
    assert rewards[0.05][0] == pytest.approx(rewards[0.0][0] - 0.5)  # scale 10
    assert rewards[0.05][1] == pytest.approx(-0.5)
    assert rewards[0.05][2] == pytest.approx(rewards[0.0][2] - 0.5) and rewards[0.0][2] > 10.0
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="step_cost must be a finite number >= 0"):
            UnicycleEnv(step_cost=bad)


def test_unicycle_body_frame_goal_appends_the_goal_ahead_and_to_the_left():
    """``body_frame_goal``: the observation gains the goal offset rotated into the vehicle's
    frame (ahead, left); the first six entries are unchanged, and the env passes check_env."""
    from gymnasium.utils.env_checker import check_env

    env = UnicycleEnv(body_frame_goal=True)
    plain = UnicycleEnv()
    for heading, (ahead, left) in ((0.0, (1.0, 2.0)), (np.pi / 2, (2.0, -1.0))):
        state = [1.5, 0.5, heading]  # the goal (2.5, 2.5) lies at (+1, +2) in the world
        obs, _ = env.reset(options={"state": state})
        ref, _ = plain.reset(options={"state": state})
        assert obs.shape == (8,) and np.array_equal(obs[:6], ref)
        assert obs[6:] == pytest.approx([ahead, left], abs=1e-6)
    check_env(env, skip_render_check=True)
    with pytest.raises(ValueError, match="body_frame_goal must be True or False"):
        UnicycleEnv(body_frame_goal="yes")


def test_unicycle_bad_arena_is_rejected():
    from dobcbf.models import Unicycle

    with pytest.raises(ValueError, match="unknown unicycle arena 'four'"):
        UnicycleEnv(arena="four")
    with pytest.raises(ValueError, match="arena= or obstacles="):
        UnicycleEnv(arena="draft", obstacles=[(0.0, 0.0, 1.0)])
    with pytest.raises(ValueError, match="not both"):
        UnicycleEnv(model=Unicycle(), arena="three")


def test_unicycle_goal_is_reachable_through_the_dob_cbf_filter_and_pays_best():
    """A scripted follower through either gap reaches the goal behind the DOB-CBF filter with
    every margin barrier >= 0; heading straight at the goal stops in front of the central disc.
    The progress reward telescopes, so the goal's return (distance + 1) beats stopping."""
    from dobcbf.filter import DobCbfFilter
    from dobcbf.sim.envs.unicycle_arena import GAP_ROUTES, follow_waypoints

    env = UnicycleEnv()
    filt = DobCbfFilter.for_model(env.model)
    start_dist = np.hypot(*(env.model.goal - env.model.start[:2]))
    for route in GAP_ROUTES.values():
        res = follow_waypoints(env.model, filt, route)
        assert res["goal_step"] is not None and res["goal_step"] < 80
        assert res["h_min"] >= 0
    stuck = follow_waypoints(env.model, filt, [tuple(env.model.goal)])
    assert stuck["goal_step"] is None and stuck["h_min"] >= 0
    stuck_return = start_dist - np.hypot(*(env.model.goal - stuck["path"][-1, :2]))
    goal_return = start_dist - env.model.goal_radius + 1.0  # at least this
    assert goal_return > stuck_return + 4.0


def test_unicycle_cost_inside_obstacle_and_truncation():
    env = UnicycleEnv(max_episode_steps=2)
    _, info = env.reset(options={"state": [0.0, 0.0, 0.0]})  # centre of an obstacle
    assert info["cost"] == 1.0 and info["h"][0] < 0
    _, _, term, trunc, _ = env.step(np.zeros(2))
    assert not term and not trunc
    _, _, term, trunc, _ = env.step(np.zeros(2))
    assert trunc and not term


def test_quadrotor_crash_ends_with_penalty_and_keep_in_cost():
    env = Quadrotor2DEnv()
    _, info = env.reset(seed=0)
    assert info["cost"] == 0.0
    _, info = env.reset(options={"state": [0.0, 0.9, 0, 0, 0, 0]})  # above the keep-in circle
    assert info["cost"] == 1.0
    env.reset(seed=0)
    for _ in range(100):  # no thrust: falls through the floor
        _, reward, term, _, info = env.step(np.zeros(2))
        if term:
            break
    assert term and reward == -100.0 and info["termination"] == "crash"


def test_quadrotor_reference_tracking_earns_reward():
    env = Quadrotor2DEnv(disturbance=False, start_noise=0.0)
    env.reset(seed=0)
    from dobcbf.controllers import QuadrotorPdTracker

    pd = QuadrotorPdTracker(env.model)
    rewards = []
    for k in range(50):
        _, r, term, _, _ = env.step(pd(k * env.model.dt, env.state))
        rewards.append(r)
        assert not term
    assert np.mean(rewards) > 0.9  # the reference is the PD tracker's own nominal flight


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0], [5.0, 0.0]])
def test_bad_actions_are_rejected_with_a_clear_error(bad):
    env = UnicycleEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array(bad))


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="render_mode"):
        UnicycleEnv(render_mode="human")
    with pytest.raises(ValueError, match="max_episode_steps"):
        Quadrotor2DEnv(max_episode_steps=0)
    with pytest.raises(ValueError, match="options"):
        UnicycleEnv().reset(options={"state": [0.0, np.inf, 0.0]})


@pytest.mark.parametrize("env_id", IDS)
def test_render_returns_rgb_array(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # not a blank image


@pytest.mark.parametrize("env_id", IDS)
def test_observation_at_rebuilds_the_step_observation_and_leaves_the_env_alone(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
    state, steps = env.state.copy(), env.steps
    other = env.observation_at(state + 0.01, 0)
    np.testing.assert_array_equal(env.observation_at(state), obs)
    assert not np.array_equal(other, obs)
    np.testing.assert_array_equal(env.state, state)
    assert env.steps == steps
    with pytest.raises(ValueError, match="x"):
        env.observation_at(np.full(env.model.n, np.nan))
    with pytest.raises(ValueError, match="step"):
        env.observation_at(state, -1)
