"""The figures of ``dobcbf reproduce`` (PNG, matplotlib Agg): training curves, trajectories of the
trained policies with the safe set, estimation error and computation time through training."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = {
    "DOB-CBF": "tab:blue",
    "GP-CBF": "tab:orange",
    "GP-CBF (w/ pre-training)": "tab:green",
    "DOB-CBF (robust)": "tab:purple",
}
# Each method its own line style and marker as well, so that a line drawn exactly over another
# (e.g. two methods that never needed the filter) still shows.
STYLES = [("-", "o"), ("--", "s"), (":", "^"), ("-.", "D")]
SMOKE_NOTE = "SMOKE RUN: a pipeline check on 30-step episodes, these numbers are no result"


def _color(label: str) -> str:
    return COLORS.get(label, "tab:red")


def _style(i: int) -> dict:
    ls, marker = STYLES[i % len(STYLES)]
    return {"ls": ls, "marker": marker}


def _smoke(ax, protocol: str) -> None:
    """Stamp a smoke run's figure, so that its numbers are not read as results."""
    if protocol.startswith("SMOKE RUN"):
        ax.text(
            0.5,
            0.5,
            SMOKE_NOTE,
            transform=ax.transAxes,
            ha="center",
            va="center",
            fontsize=8,
            color="tab:red",
            alpha=0.8,
            wrap=True,
            bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "tab:red"},
        )


def training_curves(system: str, curves: dict[str, dict], protocol: str, path: Path) -> Path:
    """Mean return over the seeds per episode (thin), its moving mean (bold, a window of about
    1/80 of the run, so single-episode crashes do not hide the trend) and +- one std band."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    window = 1
    for i, (label, c) in enumerate(curves.items()):
        mean, std = np.array(c["mean"]), np.array(c["std"])
        ep = np.arange(1, len(mean) + 1)
        window = max(1, len(mean) // 80)
        smooth = np.convolve(mean, np.ones(window) / window, mode="valid")
        ax.plot(ep, mean, color=_color(label), lw=0.5, alpha=0.35)
        ax.fill_between(ep, mean - std, mean + std, color=_color(label), alpha=0.15)
        style = _style(i)
        ax.plot(
            ep[window - 1 :],
            smooth,
            color=_color(label),
            lw=2,
            ls=style["ls"],
            marker=style["marker"],
            markevery=max(1, len(smooth) // 12),
            label=label,
        )
    ax.set_xlabel("episode")
    ax.set_ylabel("episode return")
    counts = {label: max(c.get("seeds_per_episode", [0]) or [0]) for label, c in curves.items()}
    seeds = ", ".join(f"{label}: {n}" for label, n in counts.items())
    ax.set_title(
        f"{system}: return (bold: {window}-episode moving mean of the seed mean; band: "
        f"+- std over seeds)\nseeds run: {seeds}\n{protocol}",
        fontsize=8,
    )
    ax.legend(fontsize=8)
    _smoke(ax, protocol)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _safe_set_legend(ax, env) -> list:
    """Legend entries for what ``env._draw`` put on the axes (it draws them unlabelled), plus the
    unicycle's 1.2x CBF margins, drawn here."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch

    model = env.model
    if hasattr(model, "obstacles"):
        for cx, cy, r in model.obstacles:
            ax.add_patch(Circle((cx, cy), 1.2 * r, fill=False, ls="--", color="k", lw=0.8))
        return [
            Patch(color="tab:gray", alpha=0.6, label="obstacle"),
            Line2D([], [], ls="--", color="k", lw=0.8, label="1.2x CBF margin"),
            Patch(color="gold", alpha=0.8, label="goal"),
            Line2D([], [], ls="", marker="o", color="tab:red", label="start"),
        ]
    return [
        Line2D(
            [], [], color="tab:red", lw=1.5, label=f"keep-in circle r = {model.safe_radius:g} m"
        ),
        Line2D([], [], color="tab:gray", lw=1.0, label="reference"),
    ]


def trajectories(
    system: str,
    env,
    paths: dict[str, np.ndarray],
    protocol: str,
    path: Path,
    title: str = "trained policies (seed 0), filter on",
) -> Path:
    """``env``: an unwrapped benchmark env (draws its safe set); ``paths``: states per method,
    one array or a list of arrays (e.g. one per seed)."""
    fig, ax = plt.subplots(figsize=(5.5, 6))
    env._draw(ax)
    handles = _safe_set_legend(ax, env)
    for i, (label, states) in enumerate(paths.items()):
        runs = states if isinstance(states, list) else [states]
        style = _style(i)
        for k, run in enumerate(runs):
            (line,) = ax.plot(
                run[:, 0],
                run[:, 1],
                color=_color(label),
                lw=1.8,
                ls=style["ls"],
                label=label if k == 0 else None,
            )
            ax.plot(run[-1, 0], run[-1, 1], marker=style["marker"], color=_color(label))
            if k == 0:
                handles.append(line)
    ax.set_aspect("equal")
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    _smoke(ax, protocol)
    ax.set_title(f"{system}: {title}\n{protocol}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")  # the legend sits below the axes
    plt.close(fig)
    return path


def _marks_plot(series: dict[str, dict], ylabel: str, title: str, path: Path, scale=1.0):
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (label, s) in enumerate(series.items()):
        steps = np.array(s["steps"], dtype=float)
        mean = np.array([np.nan if v is None else v for v in s["mean"]], dtype=float) * scale
        std = np.array([np.nan if v is None else v for v in s["std"]], dtype=float) * scale
        style = _style(i)
        ax.errorbar(
            steps,
            mean,
            yerr=std,
            color=_color(label),
            capsize=3,
            label=label,
            ls=style["ls"],
            marker=style["marker"],
            mfc="none" if i % 2 else None,
        )
        lo = np.array([np.nan if v is None else v for v in s["min"]], dtype=float) * scale
        hi = np.array([np.nan if v is None else v for v in s["max"]], dtype=float) * scale
        ax.fill_between(steps, lo, hi, color=_color(label), alpha=0.15)
    ax.set_xlabel("training step")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend()
    _smoke(ax, title.split("\n")[-1])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def estimation_error(system: str, series: dict[str, dict], protocol: str, path: Path):
    return _marks_plot(
        series,
        "disturbance estimation error [%] (capped at 100)",
        f"{system}: ||d_hat - d|| / ||d||, mean +- std, box = min..max\n{protocol}",
        path,
        scale=100.0,
    )


def computation_time(system: str, series: dict[str, dict], protocol: str, path: Path):
    return _marks_plot(
        series,
        "wall time per 1000 training steps [s]",
        f"{system}: computation time per 1000 steps\n{protocol}",
        path,
    )
