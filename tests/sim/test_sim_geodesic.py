"""The unicycle's geodesic progress: shortest paths around discs, against closed forms; no stall
point but the goal; the reward it gives telescopes."""

import math
import subprocess
import sys

import numpy as np
import pytest

from dobcbf.sim import UnicycleEnv
from dobcbf.sim.envs.geodesic import DiscGeodesic


def around_one_disc(a, b, r):
    """Closed form: the shortest path from ``a`` to ``b`` outside the disc of radius ``r`` at
    the origin, when the segment between them cuts it: tangent, arc, tangent."""
    la, lb = np.hypot(*a), np.hypot(*b)
    between = math.acos(np.clip(np.dot(a, b) / (la * lb), -1, 1))
    arc = between - math.acos(r / la) - math.acos(r / lb)
    assert arc > 0  # the segment is blocked
    return math.sqrt(la**2 - r**2) + math.sqrt(lb**2 - r**2) + r * arc


@pytest.mark.parametrize("angle", [math.pi, 2.8, 2.4])
def test_around_one_disc_matches_tangent_arc_tangent(angle):
    b = np.array([2.0, 0.0])
    a = 3.0 * np.array([math.cos(angle), math.sin(angle)])
    g = DiscGeodesic([(0.0, 0.0, 1.0)], b)
    exact = around_one_disc(a, b, 1.0)
    # the polygon's corners lie outside the disc: never shorter, at most 1/cos(pi/96) longer
    assert exact <= g.distance(a) <= exact / math.cos(math.pi / 96) + 1e-12


def test_straight_line_where_nothing_is_in_the_way():
    g = DiscGeodesic([(0.0, 0.0, 1.0)], (2.0, 0.0))
    for p in [(2.0, 3.0), (-1.5, 2.5), (5.0, -4.0), (2.0, 0.0)]:
        assert g.distance(p) == pytest.approx(math.hypot(p[0] - 2.0, p[1]), rel=1e-12)


def test_the_three_disc_arena_has_no_stall_point_but_the_goal():
    """From 60 random free points, steepest descent in 0.05 m steps (24 directions) reaches the
    goal: the distance has no local minimum (the Euclidean one stalls in front of the disc)."""
    env = UnicycleEnv(distance="geodesic")
    g = env._geodesic
    rng = np.random.default_rng(0)
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    probe = 0.05 * np.column_stack([np.cos(angles), np.sin(angles)])
    starts = [p for p in rng.uniform(-3, 3, (80, 2)) if not g.inside(p[None]).any()][:60]
    for p in starts:
        for _ in range(400):
            d = g.distance(p)
            if d < 0.06:
                break
            cand = [c for c in p + probe if not g.inside(c[None]).any()]
            nxt = min(cand, key=g.distance)
            assert g.distance(nxt) < d - 0.03, f"stalled at {p.tolist()} (distance {d:.3f})"
            p = nxt
        assert d < 0.06
    # the straight-line distance does stall: in front of the central disc, on the route
    front = np.array([0.45, -0.45]) - 0.85 * np.array([1, 1]) / math.sqrt(2)
    to_goal = env.model.goal - front
    assert g.distance(front) > np.hypot(*to_goal) + 0.3


def test_geodesic_reward_telescopes_and_the_goal_pays_best():
    """Progress measured in the geodesic distance sums to ``10 (D(start) - D(end) + 1)`` at the
    goal; stopping in front of the central disc earns only what the path round it has left."""
    from dobcbf.filter import DobCbfFilter
    from dobcbf.sim.envs.unicycle_arena import GAP_ROUTES, follow_waypoints

    env = UnicycleEnv(distance="geodesic", disturbance=False)
    g, k = env._geodesic, env.reward_scale
    route = follow_waypoints(env.model, DobCbfFilter.for_model(env.model), GAP_ROUTES["upper gap"])
    env.reset(options={"state": env.model.start})
    total, start = 0.0, g.distance(env.model.start[:2])
    for x in route["path"][1 : route["goal_step"] + 1]:
        env.state = np.array(x)
        r, done, why = env._reward_and_termination(None, None)
        total += r
    assert done and why == "goal"
    assert total == pytest.approx(k * (start - g.distance(env.state[:2]) + 1.0), rel=1e-12)
    filt = DobCbfFilter.for_model(env.model)
    stuck = follow_waypoints(env.model, filt, [tuple(env.model.goal)])["path"][-1, :2]
    assert total > k * (start - g.distance(stuck)) + 30.0


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="unknown distance 'manhattan'"):
        UnicycleEnv(distance="manhattan")
    with pytest.raises(ValueError, match="goal .* inside a disc"):
        DiscGeodesic([(0.0, 0.0, 1.0)], (0.5, 0.0))
    with pytest.raises(ValueError, match="nodes_per_disc"):
        DiscGeodesic([(0.0, 0.0, 1.0)], (2.0, 0.0), nodes_per_disc=4)
    with pytest.raises(ValueError, match="disc radii"):
        DiscGeodesic([(0.0, 0.0, -1.0)], (2.0, 0.0))
    with pytest.raises(ValueError, match="p"):
        DiscGeodesic([(0.0, 0.0, 1.0)], (2.0, 0.0)).distance((np.nan, 0.0))


def test_progress_figure_is_written_by_the_arena_script(tmp_path):
    """``python -m dobcbf.sim.envs.unicycle_arena --figure progress PATH`` writes the PNG."""
    path = tmp_path / "fig" / "progress.png"
    cmd = [sys.executable, "-m", "dobcbf.sim.envs.unicycle_arena", "--figure", "progress"]
    res = subprocess.run([*cmd, str(path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = subprocess.run([*cmd[:3], "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "progress" in res.stdout
