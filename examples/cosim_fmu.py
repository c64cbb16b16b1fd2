"""Co-simulate policy -> DOB-CBF filter FMU -> plant FMU with fmpy, with and without the filter,
and save a plot of the trajectories and the safe set.

    dobcbf fmu build                      # once: builds build/fmu/fmus/fmi{2,3}/*.fmu
    python examples/cosim_fmu.py --model quadrotor2d    # plot: runs/cosim_quadrotor2d.png
    python examples/cosim_fmu.py --model unicycle --fmi 2 --out unicycle.png

``--model`` takes the names the ``dobcbf`` commands use (``quadrotor2d``, ``unicycle``);
``--system`` and ``quadrotor`` are accepted too.

The policy is a scripted command that leaves the safe set (the quadrotor tracks a reference
circle that pokes out of the keep-in disc, under an updraft the filter's model does not know;
the unicycle drives at the nearest obstacle). Only the FMUs' C code runs the filter and the
plant; Python is the co-simulation master and the policy.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import extract, instantiate_fmu, read_model_description

from dobcbf.controllers import QuadrotorPdTracker, UnicycleAdversarial
from dobcbf.fmu_build import default_build_dir
from dobcbf.models import Quadrotor2D, Unicycle


class Slave:
    """One co-simulation FMU (FMI 2.0 or 3.0), variables by name."""

    def __init__(self, path: Path, name: str, parameters: dict):
        self.md = read_model_description(str(path))
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = instantiate_fmu(extract(str(path)), self.md, fmi_type="CoSimulation")
        if not self.fmi3:
            self.fmu.setupExperiment(startTime=0.0)
        for key, value in parameters.items():
            self.set(key, value)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, name: str, value) -> None:
        vr, t, f = [self.vr[name]], self.types[name], self.fmu
        if t == "Boolean":
            f.setBoolean(vr, [bool(value)])
        elif t in ("Real", "Float64"):
            (f.setFloat64 if self.fmi3 else f.setReal)(vr, [float(value)])
        elif t == "Enumeration":
            (f.setInt64 if self.fmi3 else f.setInteger)(vr, [int(value)])
        else:
            (f.setInt32 if self.fmi3 else f.setInteger)(vr, [int(value)])

    def get(self, names: list[str]) -> np.ndarray:
        vrs = [self.vr[n] for n in names]
        return np.array((self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)(vrs))

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@dataclass
class System:
    """A benchmark set-up: the Python model (for the policy and the plot), the FMUs' names and
    parameters, the initial state, the run length and the safety margin h(x) (>= 0: safe)."""

    name: str
    model: object
    filter_fmu: str
    plant_fmu: str
    plant_parameters: dict
    x0: np.ndarray
    steps: int

    def controller(self):
        if isinstance(self.model, Quadrotor2D):
            return QuadrotorPdTracker(self.model)
        return UnicycleAdversarial(self.model)

    def h(self, x: np.ndarray) -> float:
        """The filter's barrier value(s) at x, smallest first (same definition as h[k])."""
        if isinstance(self.model, Quadrotor2D):
            return 0.5 * (self.model.safe_radius**2 - x[0] ** 2 - x[1] ** 2)
        obs = self.model.obstacles
        look = 0.03 * np.array([np.cos(x[2]), np.sin(x[2])])
        d2 = np.sum((x[:2] + look - obs[:, :2]) ** 2, axis=1)
        return float(np.min(0.5 * (d2 - (1.2 * obs[:, 2]) ** 2)))


def systems() -> dict[str, System]:
    updraft = (0.0, 2.5)
    quad = Quadrotor2D(wind=updraft)
    x0_quad = np.array([0.05, 0.1, 0.0, 0.0, 0.0, 0.0])
    uni = Unicycle()
    x0_uni = np.array([-2.5, -2.5, 0.3])
    return {
        "quadrotor2d": System(
            "quadrotor2d",
            quad,
            "DobCbfQuadrotor2D",
            "Quadrotor2D",
            {"wind_x": updraft[0], "wind_z": updraft[1], **_x0(quad, x0_quad)},
            x0_quad,
            400,
        ),
        "unicycle": System(
            "unicycle", uni, "DobCbfUnicycle", "Unicycle", _x0(uni, x0_uni), x0_uni, 120
        ),
    }


ALIASES = {"quadrotor": "quadrotor2d"}  # the name this example used before --model


def _x0(model, x0) -> dict:
    return {f"x0.{s}": float(v) for s, v in zip(model.state_names, x0)}


def cosimulate(system: System, use_filter: bool, fmi_version: int = 3, build_dir=None) -> dict:
    """One closed-loop run. Returns the states (steps + 1, n), the applied commands, the policy's
    commands and whether the filter intervened at each step."""
    fmus = Path(build_dir or default_build_dir()) / "fmus" / f"fmi{fmi_version}"
    for name in (system.filter_fmu, system.plant_fmu):
        if not (fmus / f"{name}.fmu").is_file():
            build = "dobcbf fmu build" + (f" --build-dir {build_dir}" if build_dir else "")
            raise FileNotFoundError(f"{fmus / name}.fmu not found: run `{build}` first")
    model, dt = system.model, system.model.dt
    states = [f"x.{s}" for s in model.state_names]
    plant = Slave(fmus / f"{system.plant_fmu}.fmu", "plant", system.plant_parameters)
    filt = Slave(fmus / f"{system.filter_fmu}.fmu", "filter", {}) if use_filter else None
    policy = system.controller()
    xs, us, u_rls, intervened = [plant.get(states)], [], [], []
    for k in range(system.steps):
        t = k * dt
        x = xs[-1]
        u_rl = np.asarray(policy(t, x), dtype=float)
        u = u_rl
        if filt is not None:
            for name, value in zip(states, x):
                filt.set(name, value)
            filt.set("u_rl[1]", u_rl[0])
            filt.set("u_rl[2]", u_rl[1])
            u = filt.get(["u_safe[1]", "u_safe[2]"])
            intervened.append(bool(filt.fmu.getBoolean([filt.vr["intervened"]])[0]))
            filt.step(t, dt)
        plant.set("u[1]", u[0])
        plant.set("u[2]", u[1])
        plant.step(t, dt)
        xs.append(plant.get(states))
        us.append(u)
        u_rls.append(u_rl)
    plant.close()
    if filt is not None:
        filt.close()
    xs = np.array(xs)
    return {
        "x": xs,
        "u": np.array(us),
        "u_rl": np.array(u_rls),
        "intervened": np.array(intervened),
        "h": np.array([system.h(x) for x in xs]),
    }


def plot(system: System, runs: dict[str, dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6.8))
    th = np.linspace(0, 2 * np.pi, 200)
    if isinstance(system.model, Quadrotor2D):
        r = system.model.safe_radius
        ax.fill(r * np.cos(th), r * np.sin(th), color="tab:green", alpha=0.12, label="safe set")
        ax.plot(0.5 * np.cos(th), 0.5 + 0.5 * np.sin(th), "k:", lw=1, label="reference")
        ax.set_xlabel("p_x [m]")
        ax.set_ylabel("p_z [m]")
    else:
        for i, (cx, cy, rad) in enumerate(system.model.obstacles):
            label = "unsafe (radius x 1.2)" if i == 0 else None
            ax.fill(
                cx + 1.2 * rad * np.cos(th),
                cy + 1.2 * rad * np.sin(th),
                color="tab:red",
                alpha=0.15,
                label=label,
            )
        ax.set_xlabel("p_x [m]")
        ax.set_ylabel("p_y [m]")
    for label, run in runs.items():
        ax.plot(run["x"][:, 0], run["x"][:, 1], label=f"{label} (min h {run['h'].min():+.3f})")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{system.name}: policy -> DOB-CBF filter FMU -> plant FMU")
    text = textwrap.fill(caption(system, runs["with filter FMU"]), 100, break_on_hyphens=False)
    fig.text(0.02, 0.015, text, fontsize=7, va="bottom")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(out, dpi=120)
    plt.close(fig)


def caption(system: System, run: dict) -> str:
    """What the filtered run shows, with its numbers; for the unicycle, why it hardly moves."""
    n, steps = int(run["intervened"].sum()), system.steps
    path = float(np.sum(np.hypot(*np.diff(run["x"][:, :2], axis=0).T)))
    if isinstance(system.model, Quadrotor2D):
        return (
            f"With the filter: {n} of {steps} commands replaced; the tracker's circle is cut "
            f"where it leaves the keep-in disc (min h {run['h'].min():+.3f})."
        )
    return (
        f"With the filter the vehicle hardly moves ({path:.2f} m in {steps} steps): the policy "
        f"drives at the nearest obstacle on every step, and the filter replaced {n} of {steps} "
        "commands with the speed the barrier allows once it keeps a margin for the observer's "
        "error bound. The slip (-0.4 cos theta) takes that speed away, so the vehicle stands "
        f"still short of the obstacle (min h {run['h'].min():+.3f})."
    )


class _DefaultsShown(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in --help, except ``None`` (the help text says what an unset option does)."""

    def _get_help_string(self, action):
        return action.help if action.default is None else super()._get_help_string(action)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=_DefaultsShown,
    )
    parser.add_argument(
        "--model",
        "--system",
        dest="system",
        default="quadrotor2d",
        choices=sorted([*systems(), *ALIASES]),
        metavar="{quadrotor2d,unicycle}",
        help="the system, named as in the dobcbf commands",
    )
    parser.add_argument("--fmi", type=int, choices=(2, 3), default=3, help="FMI version")
    parser.add_argument("--build-dir", type=Path, default=None, help="`dobcbf fmu build` output")
    parser.add_argument(
        "--out", type=Path, default=None, help="plot file (PNG); default runs/cosim_<model>.png"
    )
    args = parser.parse_args(argv)
    system = systems()[ALIASES.get(args.system, args.system)]
    try:
        runs = {
            "with filter FMU": cosimulate(system, True, args.fmi, args.build_dir),
            "without filter": cosimulate(system, False, args.fmi, args.build_dir),
        }
    except FileNotFoundError as err:  # no FMUs built yet: say how to build them
        print(f"error: {err}", file=sys.stderr)
        return 2
    for label, run in runs.items():
        print(
            f"{system.name}, FMI {args.fmi}, {label}: min h {run['h'].min():+.4f} "
            f"({'safe' if run['h'].min() >= 0 else 'LEFT THE SAFE SET'}), "
            f"interventions {int(run['intervened'].sum())}/{system.steps}"
        )
    out = args.out or Path("runs") / f"cosim_{system.name}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    plot(system, runs, out)
    print(f"plot saved to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
