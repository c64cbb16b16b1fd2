"""``dobcbf demo``: closed-loop runs of both systems under commands that leave the safe set,
without a filter, with the nominal-model CBF and with the DOB-CBF filters; prints violations."""

from __future__ import annotations

import argparse
import time

import numpy as np

from dobcbf.controllers import QuadrotorOutward, QuadrotorPdTracker, UnicycleAdversarial
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step

# (label, DobCbfFilter.for_model config or None for no filter)
PAPER_FILTERS = (("none", None), ("dob-cbf nominal", "nominal"), ("dob-cbf", "paper"))
ROBUST_FILTERS = (("none", None), ("dob-cbf paper", "paper"), ("dob-cbf robust", "robust"))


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


def rollout(model, filt, controller, x0: np.ndarray, steps: int, safe_value=None) -> dict:
    """One closed-loop run: the smallest ``safe_value(x)`` along it (default
    ``model.safe_value``: the signed distance in m to the edge of the model's safe set; the
    filter tests pass the filter's own barrier) and whether it went below 0 (a violation)."""
    value = model.safe_value if safe_value is None else safe_value
    x = x0.copy()
    if filt is not None:
        filt.reset(x)
    worst = float(value(x))
    interventions = 0
    for k in range(steps):
        u = controller(k * model.dt, x)
        if filt is not None:
            u, info = filt.step(x, u)
            interventions += bool(info["intervened"])
        x = simulate_step(model, x, u)
        worst = min(worst, float(value(x)))
    return {"min_h": worst, "violated": worst < 0.0, "interventions": interventions}


def demo_systems():
    """The demo's scenarios: (label, model, controller factory, initial-state sampler, steps,
    filters). A violation is a state outside the model's safe set (``model.safe_value < 0``).

    1. The unicycle driven at full speed at the nearest obstacle (slip it does not model).
    2. The quadrotor tracking the paper's reference, which leaves the keep-in circle near its
       top, under an updraft the nominal model does not know: the paper's contrast.
    3. The quadrotor pushed outward with 20 degrees of tilt (default disturbance: thrust loss,
       drag, side wind): the paper's position-only barrier cannot stop it, the robust one can.
    """
    uni = Unicycle()
    quad_updraft = Quadrotor2D(wind=(0.0, 2.5))
    quad = Quadrotor2D()

    return [
        (
            "unicycle, full speed at the nearest obstacle",
            uni,
            lambda: UnicycleAdversarial(uni),
            unicycle_initial_state,
            60,
            PAPER_FILTERS,
        ),
        (
            "quadrotor2d, tracking a reference that leaves the circle, updraft",
            quad_updraft,
            lambda: QuadrotorPdTracker(quad_updraft),
            quadrotor_initial_state,
            400,
            PAPER_FILTERS,
        ),
        (
            "quadrotor2d, pushed outward with 20 deg tilt",
            quad,
            lambda: QuadrotorOutward(quad),
            quadrotor_initial_state,
            200,
            ROBUST_FILTERS,
        ),
    ]


def run_demo(episodes: int, seed: int, out=print) -> dict:
    """Run every scenario with every filter from the same initial states; returns the number of
    violating runs per (scenario index, filter label)."""
    results = {}
    for i, (label, model, controller, sample, steps, filters) in enumerate(demo_systems()):
        out(f"{label}: {episodes} runs of {steps} steps (dt = {model.dt} s)")
        rng = np.random.default_rng(seed)
        x0s = [sample(model, rng) for _ in range(episodes)]
        for name, config in filters:
            t0 = time.perf_counter()
            runs = []
            for x0 in x0s:
                filt = None if config is None else DobCbfFilter.for_model(model, config=config)
                runs.append(rollout(model, filt, controller(), x0, steps))
            violated = sum(r["violated"] for r in runs)
            worst = min(r["min_h"] for r in runs)
            results[(i, name)] = violated
            secs = time.perf_counter() - t0
            out(
                f"  {name:<15} violating runs {violated:>3}/{episodes}   "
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
