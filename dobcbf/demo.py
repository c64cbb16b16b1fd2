"""``dobcbf demo``: closed-loop runs of both systems under a command that leaves the safe set,
without a filter, with the nominal-model CBF and with the DOB-CBF filter; prints violations."""

from __future__ import annotations

import argparse
import time

import numpy as np

from dobcbf.controllers import QuadrotorPdTracker, UnicycleAdversarial
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step

FILTERS = ("none", "nominal-cbf", "dob-cbf")


def unicycle_initial_state(model: Unicycle, rng: np.random.Generator, margin: float = 1.2):
    """A random pose in the arena at least 0.1 m clear of every obstacle's safety margin."""
    obs = model.obstacles
    while True:
        x = np.array([*rng.uniform(model.x_min[:2], model.x_max[:2]), rng.uniform(-np.pi, np.pi)])
        clear = np.hypot(obs[:, 0] - x[0], obs[:, 1] - x[1]) - margin * obs[:, 2]
        if np.all(clear > 0.1):
            return x


def quadrotor_initial_state(model: Quadrotor2D, rng: np.random.Generator):
    """Near the bottom of the reference circle, at rest."""
    return np.array([rng.uniform(-0.2, 0.2), rng.uniform(0.05, 0.3), 0.0, 0.0, 0.0, 0.0])


def make_filter(name: str, model):
    if name == "none":
        return None
    if name == "nominal-cbf":
        return DobCbfFilter.for_model(model, config="nominal")
    if name == "dob-cbf":
        return DobCbfFilter.for_model(model)
    raise ValueError(f"unknown filter {name!r}; choose one of {', '.join(FILTERS)}")


def rollout(model, filt, controller, x0: np.ndarray, steps: int, safe_value) -> dict:
    """One closed-loop run; ``safe_value(x)`` is the safety margin (< 0 means violated)."""
    x = x0.copy()
    if filt is not None:
        filt.reset(x)
    worst = float(safe_value(x))
    interventions = 0
    for k in range(steps):
        u = controller(k * model.dt, x)
        if filt is not None:
            u, info = filt.step(x, u)
            interventions += bool(info["intervened"])
        x = simulate_step(model, x, u)
        worst = min(worst, float(safe_value(x)))
    return {"min_h": worst, "violated": worst < 0.0, "interventions": interventions}


def demo_systems(seed: int = 0):
    """The two demo set-ups: (label, model, controller factory, initial-state sampler, steps,
    safety margin function). The quadrotor flies its reference under an updraft the nominal
    model does not know; the reference leaves the keep-in circle near its top."""
    uni = Unicycle()
    quad = Quadrotor2D(wind=(0.0, 2.5))
    margin = 1.2

    def uni_safe(x):
        obs = uni.obstacles
        return np.min(np.hypot(obs[:, 0] - x[0], obs[:, 1] - x[1]) - margin * obs[:, 2])

    def quad_safe(x):
        return quad.safe_radius - np.hypot(x[0], x[1])

    return [
        (
            "unicycle, full speed at the nearest obstacle",
            uni,
            lambda: UnicycleAdversarial(uni),
            unicycle_initial_state,
            60,
            uni_safe,
        ),
        (
            "quadrotor2d, tracking a reference that leaves the circle, updraft",
            quad,
            lambda: QuadrotorPdTracker(quad),
            quadrotor_initial_state,
            400,
            quad_safe,
        ),
    ]


def run_demo(episodes: int, seed: int, out=print) -> dict:
    results = {}
    for label, model, controller, sample, steps, safe in demo_systems(seed):
        out(f"{label}: {episodes} runs of {steps} steps (dt = {model.dt} s)")
        rng = np.random.default_rng(seed)
        x0s = [sample(model, rng) for _ in range(episodes)]
        for name in FILTERS:
            t0 = time.perf_counter()
            runs = [
                rollout(model, make_filter(name, model), controller(), x0, steps, safe)
                for x0 in x0s
            ]
            violated = sum(r["violated"] for r in runs)
            worst = min(r["min_h"] for r in runs)
            results[(model.__class__.__name__, name)] = violated
            secs = time.perf_counter() - t0
            out(
                f"  {name:<12} violating runs {violated:>3}/{episodes}   "
                f"closest approach {worst * 100:+7.2f} cm   ({secs:.1f} s)"
            )
    return results


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="closed-loop demo of both systems: violations with and without the filter",
        description=__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--episodes", type=int, default=10, help="runs per system and filter")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial states")
    p.set_defaults(func=_main)


def _main(args) -> int:
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    run_demo(args.episodes, args.seed)
    return 0
