"""Median and p99 of one ``step`` of the robust quadrotor filter under three commands, beside
the paper configuration in the same process (ratio = robust / paper). Prints the machine's load
average before and after: the figures only mean something next to it.

``--backend c`` (default): the compiled core, what ``DobCbfFilter.for_model`` returns;
``--backend python``: the numpy reference (``dobcbf.robust``, ``dobcbf.filter``)."""

from __future__ import annotations

import argparse
import os

import numpy as np

from dobcbf.controllers import QuadrotorOutward, QuadrotorPdTracker, RandomCommand
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, simulate_step


def closed_loop_step_times(
    config: str, controller, steps: int = 400, runs: int = 5, backend: str = "c"
) -> np.ndarray:
    model = Quadrotor2D()
    times = []
    for run in range(runs):
        filt = DobCbfFilter.for_model(model, config=config, backend=backend)
        x = np.array([0.02 * run, 0.05, 0.0, 0.0, 0.0, 0.0])
        filt.reset(x)
        for k in range(steps):
            u, info = filt.step(x, controller(k * model.dt, x))
            times.append(info["step_us"])
            x = simulate_step(model, x, u)
    return np.array(times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=("c", "python"), default="c")
    backend = ap.parse_args(argv).backend
    model = Quadrotor2D()
    ctrls = {
        "tracking": QuadrotorPdTracker(model),
        "outward": QuadrotorOutward(model),
        "random": RandomCommand(model, seed=0),
    }
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"backend {backend}")
    print(f"{'command':<9} {'robust med':>10} {'p99':>8} {'paper med':>10} {'p99':>8} {'ratio':>6}")
    for name, ctrl in ctrls.items():
        r = closed_loop_step_times("robust", ctrl, backend=backend)
        p = closed_loop_step_times("paper", ctrl, backend=backend)
        print(
            f"{name:<9} {np.median(r):10.1f} {np.percentile(r, 99):8.1f} "
            f"{np.median(p):10.1f} {np.percentile(p, 99):8.1f} "
            f"{np.median(r) / np.median(p):6.2f}"
        )
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
