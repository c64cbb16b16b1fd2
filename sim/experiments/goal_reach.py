"""Does a trained unicycle policy reach its goal? Deterministic evaluation of a run's saved
policies (the final one and any ``policy_ep<N>.zip`` snapshot, e.g. the episode-60 one the
paper's "converged within 60 episodes" is about), behind the filter it trained with.

``goal_reach(run_dir)`` returns, per policy file, the share of ``episodes`` deterministic
episodes that end at the goal, their violations and mean length, from the env's fixed start and
from noisy starts (``start_noise``, redrawn inside the filter's certified set): from the fixed
start a deterministic policy and plant repeat one episode, so the noisy starts are what tell a
policy that has learned the task from one that has learned a path.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

SNAPSHOT = re.compile(r"policy_ep(\d+)\.zip$")


def frozen(filter_state):
    """A learning filter's state (GP-CBF's data and fit) marked as done learning, so that an
    evaluation neither adds its own transitions nor refits: the filter as training left it
    (a run of 200 episodes is past GP-CBF's 100 learning episodes anyway; a short or unfinished
    one would otherwise refit on a growing data set at every evaluation episode)."""
    if isinstance(filter_state, dict) and "episodes" in filter_state:
        return {**filter_state, "episodes": 10**9}
    return filter_state


def snapshot_name(episode: int) -> str:
    """The file a run's policy after ``episode`` training episodes is kept in."""
    return f"policy_ep{int(episode)}.zip"


def policies(run_dir) -> dict[str, Path]:
    """``{"ep60": path, ..., "final": path}`` of a run folder's saved policies."""
    run_dir = Path(run_dir)
    found = {}
    matches = ((SNAPSHOT.search(p.name), p) for p in run_dir.glob("policy_ep*.zip"))
    snapshots = {int(m[1]): p for m, p in matches if m}
    for episode in sorted(snapshots):
        found[f"ep{episode}"] = snapshots[episode]
    if (run_dir / "model.zip").exists():
        found["final"] = run_dir / "model.zip"
    return found


def goal_reach(
    run_dir,
    episodes: int = 20,
    seed: int = 1000,
    start_noise: float = 0.3,
    which: list[str] | None = None,
) -> dict:
    """Goal-reach statistics of each saved policy of the run in ``run_dir`` (see module doc)."""
    from dobcbf.sim.rl.evaluate import evaluate, learned_filter_state

    run_dir = Path(run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    if not cfg["env"].startswith("unicycle"):
        raise ValueError(f"{run_dir}: goal reach is a unicycle measure, the run is {cfg['env']}")
    found = policies(run_dir)
    if which is not None:
        found = {k: v for k, v in found.items() if k in which}
    out = {}
    state = frozen(learned_filter_state(run_dir, cfg["filter"]))
    for name, path in found.items():
        res = {}
        for start, noise in (("fixed_start", 0.0), ("noisy_start", start_noise)):
            env_params = {**cfg.get("env_params", {}), "start_noise": noise}
            recs = evaluate(
                path,
                cfg["env"],
                cfg["filter"],
                episodes=episodes,
                seed=seed,
                env_params=env_params,
                filter_state=state,
                filter_params=cfg.get("filter_params") or {},
                latency=float(cfg.get("latency", 0.0)),
            )
            goals = [r["termination"] == "goal" for r in recs]
            res[start] = {
                "episodes": episodes,
                "start_noise": noise,
                "goal_rate": sum(goals) / len(recs),
                "violating": int(sum(r["violated"] for r in recs)),
                "mean_length": sum(r["length"] for r in recs) / len(recs),
                "mean_return": sum(r["return"] for r in recs) / len(recs),
            }
        out[name] = res
    return out


def write_goal_reach(run_dir, **kw) -> Path:
    """:func:`goal_reach` of ``run_dir`` into ``run_dir/goal_reach.json``."""
    path = Path(run_dir) / "goal_reach.json"
    path.write_text(json.dumps(goal_reach(run_dir, **kw), indent=2))
    return path


if __name__ == "__main__":
    import sys

    for arg in sys.argv[1:]:
        print(write_goal_reach(arg))
