"""The figures of ``dobcbf reproduce`` (PNG, matplotlib Agg): training curves, trajectories of the
trained policies with the safe set, estimation error and computation time through training."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = {"DOB-CBF": "tab:blue", "GP-CBF": "tab:orange", "GP-CBF (w/ pre-training)": "tab:green"}


def _color(label: str) -> str:
    return COLORS.get(label, "tab:purple")


def training_curves(system: str, curves: dict[str, dict], protocol: str, path: Path) -> Path:
    """Mean return over the seeds per episode (thin), its moving mean (bold, a window of about
    1/80 of the run, so single-episode crashes do not hide the trend) and +- one std band."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    window = 1
    for label, c in curves.items():
        mean, std = np.array(c["mean"]), np.array(c["std"])
        ep = np.arange(1, len(mean) + 1)
        window = max(1, len(mean) // 80)
        smooth = np.convolve(mean, np.ones(window) / window, mode="valid")
        ax.plot(ep, mean, color=_color(label), lw=0.5, alpha=0.35)
        ax.fill_between(ep, mean - std, mean + std, color=_color(label), alpha=0.15)
        ax.plot(ep[window - 1 :], smooth, color=_color(label), lw=2, label=label)
    ax.set_xlabel("episode")
    ax.set_ylabel("episode return")
    counts = {label: max(c.get("seeds_per_episode", [0]) or [0]) for label, c in curves.items()}
    seeds = ", ".join(f"{label}: {n}" for label, n in counts.items())
    ax.set_title(f"{system}: return (bold: {window}-episode moving mean of the seed mean; band: "
                 f"+- std over seeds)\nseeds run: {seeds}\n{protocol}", fontsize=8)  # fmt: skip
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trajectories(system: str, env, paths: dict[str, np.ndarray], protocol: str, path: Path):
    """``env``: an unwrapped benchmark env (draws its safe set); ``paths``: states per method."""
    fig, ax = plt.subplots(figsize=(5, 5))
    env._draw(ax)
    for label, states in paths.items():
        ax.plot(states[:, 0], states[:, 1], color=_color(label), lw=1.8, label=label)
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title(f"{system}: trained policies (seed 0), filter on\n{protocol}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _marks_plot(series: dict[str, dict], ylabel: str, title: str, path: Path, scale=1.0):
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, s in series.items():
        steps = np.array(s["steps"], dtype=float)
        mean = np.array([np.nan if v is None else v for v in s["mean"]], dtype=float) * scale
        std = np.array([np.nan if v is None else v for v in s["std"]], dtype=float) * scale
        ax.errorbar(steps, mean, yerr=std, color=_color(label), marker="o", capsize=3, label=label)
        lo = np.array([np.nan if v is None else v for v in s["min"]], dtype=float) * scale
        hi = np.array([np.nan if v is None else v for v in s["max"]], dtype=float) * scale
        ax.fill_between(steps, lo, hi, color=_color(label), alpha=0.15)
    ax.set_xlabel("training step")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def estimation_error(system: str, series: dict[str, dict], protocol: str, path: Path):
    return _marks_plot(series, "disturbance estimation error [%] (capped at 100)",
                       f"{system}: ||d_hat - d|| / ||d||, mean +- std, box = min..max\n{protocol}",
                       path, scale=100.0)  # fmt: skip


def computation_time(system: str, series: dict[str, dict], protocol: str, path: Path):
    return _marks_plot(series, "wall time per 1000 training steps [s]",
                       f"{system}: computation time per 1000 steps\n{protocol}", path)  # fmt: skip
