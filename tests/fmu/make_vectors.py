"""Write the shared test vectors: closed-loop traces of the Python reference filter
(``dobcbf.filter.DobCbfFilter``) that the C filter FMUs must reproduce within 1e-6.

Each scenario gives ``vectors/<name>.csv`` (one row per filter step: time, the inputs ``x.*``,
``u_rl[*]`` and the reference outputs) and ``vectors/<name>.json`` (the FMU, its parameter
values and the step size). Run ``python tests/fmu/make_vectors.py`` (``--scenario NAME``: only
that one) after a change to the reference math; ``test_fmu_vectors.py`` checks the committed
files still match the reference.
"""

from __future__ import annotations

import argparse
import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dobcbf.controllers import (
    QuadrotorOutward,
    QuadrotorPdTracker,
    RandomCommand,
    UnicycleAdversarial,
)
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step

VECTOR_DIR = Path(__file__).parent / "vectors"
STATUS_CODES = {"unchanged": 0, "solved": 1, "infeasible_relaxed": 2, "solver_failed": 3}
CONFIG_CODES = {"paper": 1, "nominal": 2, "robust": 3}  # the FMUs' FilterConfiguration enumeration


@dataclass
class Scenario:
    name: str
    fmu: str
    config: str
    make_model: object  # () -> model
    make_controller: object  # (model) -> controller(t, x)
    x0: tuple
    steps: int
    fmu_parameters: dict = field(default_factory=dict)  # beyond config, to match the model
    filter_parameters: dict = field(default_factory=dict)  # for_model keywords


CUSTOM_OBSTACLES = ((-1.0, -0.5, 0.6), (0.5, 1.0, 0.8), (1.5, -1.0, 0.5))


def custom_obstacle_parameters() -> dict:
    out = {}
    for k, (x, y, r) in enumerate(CUSTOM_OBSTACLES):
        o = f"obstacle[{k + 1}]"
        out.update({f"{o}.x": x, f"{o}.y": y, f"{o}.radius": r})
    return out


def scenarios() -> list[Scenario]:
    updraft = dict(wind=(0.0, 2.5))
    weak = dict(wind=(0.0, 2.5), u_max=0.2)
    return [
        Scenario(
            "quadrotor_paper_track",
            "DobCbfQuadrotor2D",
            "paper",
            lambda: Quadrotor2D(**updraft),
            QuadrotorPdTracker,
            (0.05, 0.1, 0.0, 0.0, 0.0, 0.0),
            400,
        ),
        Scenario(
            "quadrotor_nominal_track",
            "DobCbfQuadrotor2D",
            "nominal",
            lambda: Quadrotor2D(**updraft),
            QuadrotorPdTracker,
            (0.05, 0.1, 0.0, 0.0, 0.0, 0.0),
            400,
        ),
        # Little thrust authority against wind: the QP becomes infeasible and is relaxed.
        Scenario(
            "quadrotor_paper_weak_outward",
            "DobCbfQuadrotor2D",
            "paper",
            lambda: Quadrotor2D(**weak),
            QuadrotorOutward,
            (0.0, 0.5, 0.0, 0.0, 0.0, 0.0),
            200,
            {"u_max[1]": 0.2, "u_max[2]": 0.2},
        ),
        Scenario(
            "unicycle_paper_adversarial",
            "DobCbfUnicycle",
            "paper",
            Unicycle,
            UnicycleAdversarial,
            (-2.5, -2.5, 0.3),
            120,
        ),
        Scenario(
            "unicycle_nominal_adversarial",
            "DobCbfUnicycle",
            "nominal",
            Unicycle,
            UnicycleAdversarial,
            (-2.5, -2.5, 0.3),
            120,
        ),
        # The robust configuration (the quadrotor's default): braking certificate.
        Scenario(
            "quadrotor_robust_track",
            "DobCbfQuadrotor2D",
            "robust",
            Quadrotor2D,
            QuadrotorPdTracker,
            (0.05, 0.1, 0.0, 0.0, 0.0, 0.0),
            400,
        ),
        Scenario(
            "quadrotor_robust_outward",
            "DobCbfQuadrotor2D",
            "robust",
            Quadrotor2D,
            QuadrotorOutward,
            (0.0, 0.5, 0.0, 0.0, 0.0, 0.0),
            300,
        ),
        Scenario(
            "quadrotor_robust_random",
            "DobCbfQuadrotor2D",
            "robust",
            lambda: Quadrotor2D(wind=(1.0, -1.0), thrust_loss=0.25, drag=0.3),
            lambda m: RandomCommand(m, seed=2),
            (-0.3, 0.6, 0.2, 0.5, -0.5, 1.0),
            300,
        ),
        Scenario(
            "unicycle_robust_adversarial",
            "DobCbfUnicycle",
            "robust",
            Unicycle,
            UnicycleAdversarial,
            (-2.5, -2.5, 0.3),
            60,
        ),
        # Every tunable geometry / gain / weight away from its default.
        Scenario(
            "unicycle_paper_custom",
            "DobCbfUnicycle",
            "paper",
            lambda: Unicycle(obstacles=CUSTOM_OBSTACLES, u_min=(-1.0, -2.0), u_max=(1.2, 2.0)),
            UnicycleAdversarial,
            (-2.0, -2.2, 0.5),
            100,
            {
                "obstacles.count": 3,
                **custom_obstacle_parameters(),
                "cbf.margin": 1.1,
                "cbf.gamma": 2.0,
                "cbf.power": 1.5,
                "cbf.look_ahead": 0.05,
                "dob.a": 2.0,
                "P[1,1]": 2.0,
                "P[1,2]": 0.3,
                "P[2,2]": 0.5,
                "u_min[1]": -1.0,
                "u_min[2]": -2.0,
                "u_max[1]": 1.2,
                "u_max[2]": 2.0,
            },
            {
                "margin": 1.1,
                "gamma": 2.0,
                "power": 1.5,
                "look_ahead": 0.05,
                "a": 2.0,
                "P": [[2.0, 0.3], [0.3, 0.5]],
            },
        ),
        Scenario(
            "quadrotor_paper_custom",
            "DobCbfQuadrotor2D",
            "paper",
            lambda: Quadrotor2D(wind=(0.3, 2.0), safe_radius=0.95, mass=0.03),
            QuadrotorPdTracker,
            (0.0, 0.2, 0.0, 0.0, 0.0, 0.0),
            300,
            {
                "cbf.radius": 0.95,
                "cbf.gamma": 12.0,
                "dob.a": 3.0,
                "model.mass": 0.03,
                "P[1,1]": 1.0,
                "P[1,2]": -0.2,
                "P[2,2]": 2.0,
            },
            {"gamma": 12.0, "a": 3.0, "P": [[1.0, -0.2], [-0.2, 2.0]]},
        ),
        Scenario(
            "unicycle_paper_random",
            "DobCbfUnicycle",
            "paper",
            Unicycle,
            lambda m: RandomCommand(m, seed=3),
            (2.6, -0.2, 2.0),
            150,
        ),
    ]


def columns(model, n_h: int) -> tuple[list[str], list[str]]:
    """Input and output column names (the FMU's variable names)."""
    inputs = [f"x.{s}" for s in model.state_names] + ["u_rl[1]", "u_rl[2]"]
    outputs = (
        ["u_safe[1]", "u_safe[2]"]
        + [f"d_hat.{s}" for s in model.state_names]
        + [f"h[{k + 1}]" for k in range(n_h)]
        + ["intervened", "slack", "qp_status", "bound"]
    )
    return inputs, outputs


def run(sc: Scenario) -> tuple[list[str], np.ndarray]:
    """The closed loop of ``sc`` with the reference filter: header and rows."""
    model = sc.make_model()
    filt = DobCbfFilter.for_model(model, config=sc.config, backend="python", **sc.filter_parameters)
    controller = sc.make_controller(model)
    x = np.array(sc.x0, dtype=float)
    filt.reset(x)
    rows = []
    for k in range(sc.steps):
        t = k * model.dt
        u_rl = np.asarray(controller(t, x), dtype=float)
        u, info = filt.step(x, u_rl)
        rows.append(
            [
                t,
                *x,
                *u_rl,
                *u,
                *info["d_hat"],
                *info["h"],
                float(info["intervened"]),
                info["slack"],
                float(STATUS_CODES[info["status"]]),
                info["bound"],
            ]
        )
        x = simulate_step(model, x, u)
    inputs, outputs = columns(model, len(info["h"]))
    return ["time", *inputs, *outputs], np.array(rows)


def metadata(sc: Scenario) -> dict:
    model = sc.make_model()
    params = {"config": CONFIG_CODES[sc.config], **sc.fmu_parameters}
    return {"fmu": sc.fmu, "step_size": model.dt, "parameters": params, "steps": sc.steps}


def write(sc: Scenario, directory: Path = VECTOR_DIR) -> Path:
    header, rows = run(sc)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{sc.name}.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([repr(float(v)) for v in row])
    (directory / f"{sc.name}.json").write_text(json.dumps(metadata(sc), indent=2) + "\n")
    return path


def read(name: str, directory: Path = VECTOR_DIR) -> tuple[list[str], np.ndarray, dict]:
    path = directory / f"{name}.csv"
    with path.open() as f:
        r = csv.reader(f)
        header = next(r)
        rows = np.array([[float(v) for v in row] for row in r])
    meta = json.loads((directory / f"{name}.json").read_text())
    return header, rows, meta


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=VECTOR_DIR, help="output directory")
    parser.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help="write only this scenario (repeatable; default: every scenario)",
    )
    args = parser.parse_args(argv)
    chosen = scenarios()
    if args.scenario:
        known = {sc.name for sc in chosen}
        unknown = sorted(set(args.scenario) - known)
        if unknown:
            parser.error(
                f"unknown scenario(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        chosen = [sc for sc in chosen if sc.name in args.scenario]
    for sc in chosen:
        path = write(sc, args.out)
        _, rows, _ = read(sc.name, args.out)
        status = rows[:, -2]
        counts = {name: int(np.sum(status == code)) for name, code in STATUS_CODES.items()}
        print(f"{path}: {len(rows)} steps, {counts}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
