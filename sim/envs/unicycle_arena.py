"""The unicycle arenas (obstacle layouts of ``dobcbf/Unicycle-v0`` and the draft one), their
reward scales, and the figure that documents them
(``python -m dobcbf.sim.envs.unicycle_arena docs/fig_unicycle_arenas.png``).

``three``: the paper's three obstacles (section 4.1; their positions are ours): a disc of radius
0.7 whose 1.2x margin cuts the straight route from start ``(-2.5, -2.5)`` to goal ``(2.5, 2.5)``
(its centre 0.64 m off the route, inside the 0.84 m margin), and two of radius 0.5 beside it on
the anti-diagonal. The gaps between 1.2x margins are 1.18 m (upper) and 0.89 m (lower), so the
route passes with room to spare for the DOB-CBF filter's stand-off (the robust term holds the
look-ahead point at about ``h = 0.26`` outside a margin, 0.27-0.34 m here). The central disc
sits off the route so that the vehicle meets its margin obliquely, where moving along the margin
already brings it closer to the goal; heading straight at the goal still stops in front of it,
which the policy has to learn to avoid. Reward scale 10 (docs/rl.md says why).

``draft``: the authors' draft code, five unit discs whose margins overlap and close the diagonal
(``dobcbf.models.Unicycle``'s default, kept for comparison as ``dobcbf/UnicycleDraft-v0``), with
the paper's reward unscaled, as before.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

# Obstacle discs (x, y, radius) in metres; None: the model's default (the draft code's five discs).
ARENAS: dict[str, tuple | None] = {
    "three": ((0.45, -0.45, 0.7), (-1.4, 1.4, 0.5), (2.1, -2.1, 0.5)),
    "draft": None,
}
# The reward's scale per arena: the paper's reward (progress, +1 at the goal) times this.
REWARD_SCALES = {"three": 10.0, "draft": 1.0}

# Waypoints through each gap of the ``three`` arena (before the centre of the gap, the centre,
# then on to the goal): what a scripted follower takes through the DOB-CBF filter (tested).
GAP_ROUTES = {
    "upper gap": ((-0.81, 0.31), (-0.56, 0.56), (0.3, 1.1), (2.5, 2.5)),
    "lower gap": ((1.11, -1.61), (1.36, -1.36), (1.7, -0.5), (2.5, 2.5)),
}


def arena_obstacles(name: str):
    """The obstacle rows of arena ``name`` (None: the model's default); ValueError naming the
    choices for an unknown name."""
    if name not in ARENAS:
        raise ValueError(f"unknown unicycle arena {name!r}; choose one of {', '.join(ARENAS)}")
    return ARENAS[name]


def follow_waypoints(model, filt, waypoints, steps: int = 400, reach: float = 0.25) -> dict:
    """Drive ``model`` from its start through ``waypoints`` (heading controller, speed
    ``cos(heading error)``) with every command passed through ``filt``. Returns the path, the
    step the goal was reached (None if not), the smallest barrier value and the interventions."""
    from dobcbf.models import simulate_step

    x = np.array(model.start, dtype=float)
    filt.reset(x)
    points = [np.asarray(w, dtype=float) for w in waypoints]
    i, path, h_min, interventions = 0, [x.copy()], np.inf, 0
    for k in range(steps):
        if i < len(points) - 1 and np.hypot(*(points[i] - x[:2])) < reach:
            i += 1
        e = points[i] - x[:2]
        err = (np.arctan2(e[1], e[0]) - x[2] + np.pi) % (2 * np.pi) - np.pi
        u_rl = np.array([max(0.0, np.cos(err)), np.clip(3.0 * err, -1.0, 1.0)])
        u, info = filt.step(x, u_rl)
        interventions += bool(info.get("intervened", False))
        x = simulate_step(model, x, u)
        path.append(x.copy())
        h_min = min(h_min, min(float(b.h(x)) for b in filt.barriers))
        if np.hypot(*(model.goal - x[:2])) <= model.goal_radius:
            return {
                "path": np.array(path),
                "goal_step": k + 1,
                "h_min": h_min,
                "interventions": interventions,
            }
    return {
        "path": np.array(path),
        "goal_step": None,
        "h_min": h_min,
        "interventions": interventions,
    }


def arena_figure(path) -> Path:
    """Both arenas side by side: discs, their 1.2x CBF margins, start, goal and the straight
    route; on ``three`` also the scripted follower's paths through the DOB-CBF filter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    from dobcbf.filter import DobCbfFilter
    from dobcbf.sim.envs.unicycle import UnicycleEnv

    fig, axes = plt.subplots(1, 2, figsize=(10, 6))
    titles = {
        "three": "dobcbf/Unicycle-v0 (three discs, ours)",
        "draft": "dobcbf/UnicycleDraft-v0 (draft code, five discs)",
    }
    for ax, name in zip(axes, ("three", "draft")):
        env = UnicycleEnv(arena=name)
        env._draw(ax)
        for cx, cy, r in env.model.obstacles:
            ax.add_patch(mpatches.Circle((cx, cy), 1.2 * r, fill=False, ls="--", color="k", lw=0.8))
        (sx, sy), (gx, gy) = env.model.start[:2], env.model.goal
        ax.plot([sx, gx], [sy, gy], ":", color="tab:red", lw=1, label="straight route")
        ax.plot([], [], "--", color="k", lw=0.8, label="1.2x CBF margin")
        if name == "three":
            filt = DobCbfFilter.for_model(env.model)
            for (label, route), style in zip(GAP_ROUTES.items(), ("-", "-.")):
                res = follow_waypoints(env.model, filt, route)
                p = res["path"]
                tag = f"{res['goal_step']} steps" if res["goal_step"] else "goal not reached"
                ax.plot(
                    p[:, 0],
                    p[:, 1],
                    style,
                    color="tab:blue",
                    lw=1.5,
                    label=f"waypoints, {label}, DOB-CBF ({tag})",
                )
            res = follow_waypoints(env.model, filt, [tuple(env.model.goal)])
            p = res["path"]
            tag = f"{res['goal_step']} steps" if res["goal_step"] else "stops"
            ax.plot(
                p[:, 0],
                p[:, 1],
                color="tab:purple",
                lw=2.5,
                label=f"straight at the goal, DOB-CBF ({tag})",
            )
        ax.set_aspect("equal")
        ax.set_title(titles[name], fontsize=9)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=2)
    return _save_png(fig, path)


def progress_figure(path, resolution: float = 0.05) -> Path:
    """The two progress distances of ``dobcbf/Unicycle-v0`` side by side, as contours over the
    arena: the straight-line one, whose level lines wrap the central disc's margin (its stall
    point), and the geodesic one, whose level lines all lead round it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    from dobcbf.sim.envs.unicycle import UnicycleEnv

    env = UnicycleEnv(distance="geodesic")
    g, model = env._geodesic, env.model
    axis = np.arange(-3.0, 3.0 + resolution / 2, resolution)
    px, py = np.meshgrid(axis, axis)
    pts = np.column_stack([px.ravel(), py.ravel()])
    fields = {
        "straight-line distance to the goal (the paper's)": np.hypot(*(model.goal - pts).T),
        "geodesic distance round the 1.2x margins (distance:geodesic)": np.array(
            [g.distance(p) for p in pts]
        ),
    }
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.4))
    for ax, (title, d) in zip(axes, fields.items()):
        d = d.reshape(px.shape)
        d[g.inside(pts).reshape(px.shape)] = np.nan
        cs = ax.contour(px, py, d, levels=np.arange(0.5, 9.0, 0.5), cmap="viridis", linewidths=1)
        ax.clabel(cs, cs.levels[::2], fontsize=6)
        for cx, cy, r in model.obstacles:
            ax.add_patch(mpatches.Circle((cx, cy), r, color="0.6"))
            ax.add_patch(mpatches.Circle((cx, cy), 1.2 * r, fill=False, ls="--", color="k", lw=0.8))
        ax.plot(*model.start[:2], "o", color="tab:red", label="start")
        ax.add_patch(mpatches.Circle(tuple(model.goal), model.goal_radius, color="gold"))
        ax.set_aspect("equal")
        ax.set_xlim(-3, 3)
        ax.set_ylim(-3, 3)
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=7, loc="upper left")
    return _save_png(fig, path)


def _save_png(fig, path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


FIGURES = {"arenas": arena_figure, "progress": progress_figure}

if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description="Draw a figure of the unicycle arenas (PNG): both arenas with the scripted "
        "paths (arenas), or the three-disc arena's two progress distances as contours (progress)."
    )
    parser.add_argument("path", nargs="?", help="default: docs/fig_unicycle_<figure>.png")
    parser.add_argument("--figure", choices=sorted(FIGURES), default="arenas")
    args = parser.parse_args()
    print(FIGURES[args.figure](args.path or f"docs/fig_unicycle_{args.figure}.png"))
