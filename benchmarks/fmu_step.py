"""Speed of one filter step: the C filter FMU (through its FMI 2.0 interface: set inputs, read
u_safe, doStep) against the Python reference ``DobCbfFilter.step``, on the same inputs, in the
same run.

    python benchmarks/fmu_step.py            # builds the FMUs first (dobcbf fmu build)

The inputs are a closed loop of the Python reference (quadrotor: PD tracking of the paper's
reference under an updraft, with the default "robust" configuration and with "paper"; unicycle:
full speed at the obstacles, it intervenes on every step); the C harness (fmu_step.c) replays
the same (x, u_rl) sequence. Target: C median <= 2 us for the quadrotor.

The second table times the latency-aware robust step (``latency = latency_min = dt``: a Jacobi
master's one step) against today's ideal-loop step, two instances of the same FMU stepped
alternately in one process, each on the rows of its own closed loop (the ideal loop; the loop
with one step of latency, ``dobcbf.deployed.delayed_step``) with the in-class plant: PD tracking
and random commands (uniform over the input box, a new one every step). Replaying one loop's
states to the other filter would be no loop at all: its observer would see motion its commands
do not explain and its class monitor would (rightly) switch to recovery. Target: within 2x.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from dobcbf.controllers import QuadrotorPdTracker, UnicycleAdversarial
from dobcbf.filter import DobCbfFilter
from dobcbf.fmu_build import build
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step


def loop_trace(policy: str, latency: float, steps: int = 400, seed: int = 0):
    """Closed loop of the robust filter with ``latency = latency_min`` (0: the ideal loop) in the
    loop it certifies, in-class plant; ``policy``: "tracking" (PD tracker) or "random" (uniform
    over the input box every step). Returns the model and the (x, u_rl) rows."""
    from dobcbf.deployed import delayed_step
    from dobcbf.robust import robust_filter

    model = Quadrotor2D()
    rng = np.random.default_rng(seed)
    filt = robust_filter(model, latency=latency, latency_min=latency)
    tracker = QuadrotorPdTracker(model)
    x = np.array([0.05, 0.1, 0.0, 0.0, 0.0, 0.0])
    filt.reset(x)
    cmds = [np.full(2, model.hover_thrust)] * 3
    rows = []
    for k in range(steps):
        if policy == "tracking":
            u_rl = np.asarray(tracker(k * model.dt, x), dtype=float)
        else:
            u_rl = rng.uniform(model.u_min, model.u_max)
        u, _ = filt.step(x, u_rl)
        rows.append([*x, *u_rl])
        cmds = [u, cmds[0], cmds[1]]
        x = delayed_step(model, x, cmds, latency)
    return model, np.array(rows)


def python_trace(system: str, passes: int, config: str | None = None):
    """Closed loop with the reference filter; returns the (x, u_rl) inputs of every step, the
    per-step time of ``DobCbfFilter.step`` (us) and the share of steps it intervened."""
    if system == "quadrotor":
        model, x0, steps = Quadrotor2D(wind=(0.0, 2.5)), [0.05, 0.1, 0, 0, 0, 0], 400
        make_controller = QuadrotorPdTracker
    else:
        model, x0, steps = Unicycle(), [-2.5, -2.5, 0.3], 120
        make_controller = UnicycleAdversarial
    inputs, times, intervened = [], [], 0
    for _ in range(passes):
        filt = DobCbfFilter.for_model(model, config=config)
        controller = make_controller(model)
        x = np.array(x0, dtype=float)
        filt.reset(x)
        rows = []
        for k in range(steps):
            u_rl = np.asarray(controller(k * model.dt, x), dtype=float)
            t0 = time.perf_counter()
            u, info = filt.step(x, u_rl)
            times.append((time.perf_counter() - t0) * 1e6)
            intervened += bool(info["intervened"])
            rows.append([*x, *u_rl])
            x = simulate_step(model, x, u)
        inputs = rows
    share = intervened / (passes * steps)
    return model, np.array(inputs), np.array(times), share


def c_step_times(
    fmu_build,
    system,
    model,
    inputs,
    passes: int,
    config: str | None,
    variant: dict | None = None,
    variant_inputs=None,
) -> dict:
    """The C harness's figures; with ``variant`` (real parameters by name) also those of a
    second instance with them set, stepped alternately in the same process (key "variant")."""
    name = "DobCbfQuadrotor2D" if system == "quadrotor" else "DobCbfUnicycle"
    md = read_model_description(str(fmu_build.fmu(name, 2)))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    enum = {t.name: t for t in md.typeDefinitions}["FilterConfiguration"]
    codes = {item.name: int(item.value) for item in enum.items}
    in_names = [f"x.{s}" for s in model.state_names] + ["u_rl[1]", "u_rl[2]"]
    out_names = ["u_safe[1]", "u_safe[2]"]
    binary = fmu_build.build_dir / "stage" / "fmi2" / name / "binaries" / "linux64" / f"{name}.so"
    with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as f:
        for row in inputs:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
        csv_path = f.name
    try:
        cmd = [
            str(fmu_build.benchmark),
            str(binary),
            md.guid,
            csv_path,
            repr(model.dt),
            str(passes),
            ",".join(str(vr[n]) for n in in_names),
            ",".join(str(vr[n]) for n in out_names),
            f"{vr['config']}={codes[config]}",
        ]
        if variant:
            cmd.append(",".join(f"{vr[k]}={float(v)!r}" for k, v in variant.items()))
        if variant_inputs is not None:
            with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as f:
                for row in variant_inputs:
                    f.write(",".join(repr(float(v)) for v in row) + "\n")
                cmd.append(f.name)
        lines = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()
    finally:
        os.unlink(csv_path)
        if variant_inputs is not None:
            os.unlink(cmd[-1])

    def fields(line):
        out = line.split()
        return {k: float(v) for k, v in zip(out[::2], out[1::2])}

    result = fields(lines[0])
    if variant:
        result["variant"] = fields(lines[1].removeprefix("variant "))
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--c-passes", type=int, default=200, help="replays of the trace in C")
    parser.add_argument("--py-passes", type=int, default=3, help="closed-loop runs in Python")
    parser.add_argument("--build-dir", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.c_passes < 1 or args.py_passes < 1:
        parser.error("--c-passes and --py-passes must be >= 1")
    fmu_build = build(args.build_dir)
    print(
        f"{'system config':<17} {'C median':>9} {'C p99':>8} {'Py median':>10} {'Py p99':>8} "
        f"{'ratio':>7}  (us per step; intervened on share of steps)"
    )
    # (system, configuration): the quadrotor's default is "robust", the unicycle's "paper".
    for system, config in (("quadrotor", "robust"), ("quadrotor", "paper"), ("unicycle", "paper")):
        model, inputs, py_us, share = python_trace(system, args.py_passes, config)
        c = c_step_times(fmu_build, system, model, inputs, args.c_passes, config)
        c_med, c_p99 = c["median_ns"] / 1e3, c["p99_ns"] / 1e3
        py_med, py_p99 = float(np.median(py_us)), float(np.percentile(py_us, 99))
        label = f"{system} {config}"
        print(
            f"{label:<17} {c_med:>9.2f} {c_p99:>8.2f} {py_med:>10.1f} {py_p99:>8.1f} "
            f"{py_med / c_med:>6.0f}x  ({share:.0%}; {int(c['steps'])} C steps)"
        )
    print()
    print(
        f"{'quadrotor robust':<17} {'today med':>9} {'p99':>8} {'latency med':>11} {'p99':>8} "
        f"{'ratio med':>9} {'ratio p99':>9}  (us per step, C, same process)"
    )
    dt = Quadrotor2D().dt
    jacobi = {"latency": dt, "latency_min": dt}
    for label, policy in (("tracking", "tracking"), ("random commands", "random")):
        model, inputs = loop_trace(policy, 0.0)
        _, lagged = loop_trace(policy, dt)
        c = c_step_times(
            fmu_build, "quadrotor", model, inputs, args.c_passes, "robust", jacobi, lagged
        )
        a, b = c, c["variant"]
        print(
            f"{label:<17} {a['median_ns'] / 1e3:>9.2f} {a['p99_ns'] / 1e3:>8.2f} "
            f"{b['median_ns'] / 1e3:>11.2f} {b['p99_ns'] / 1e3:>8.2f} "
            f"{b['median_ns'] / a['median_ns']:>8.2f}x {b['p99_ns'] / a['p99_ns']:>8.2f}x"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
