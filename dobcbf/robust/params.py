"""The robust quadrotor configuration's parameters: the certificate's design (RobustParams) and
the disturbance class it is certified for (DisturbanceClass), checked against the ranges of the
one parameter table (``dobcbf/fmu_variables.csv``, read through :mod:`dobcbf.parameters`)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import cache

import numpy as np

from dobcbf import parameters
from dobcbf._validate import check_finite_array
from dobcbf.models import Quadrotor2D

# The FMU whose parameter table describes the robust quadrotor configuration; its rows whose
# default is read from ``robust:params.<path>`` give the range of that field.
TABLE_FMU = "DobCbfQuadrotor2D"
TABLE_ROOT = "robust:params."


@cache
def _table_rows() -> dict[str, parameters.V]:
    return parameters.by_reference(TABLE_FMU, TABLE_ROOT)


def _number(x: float) -> str:
    return f"{x:.15g}"


def check_table_range(name: str, value, var: parameters.V) -> None:
    """``ValueError`` naming ``name`` and its range unless ``value`` lies in ``[var.lo,
    var.hi]`` (an integer where the table says so)."""
    integer = var.kind == "integer"
    where = f"in [{_number(var.lo)}, {_number(var.hi)}] ({var.name} in {parameters.TABLE.name})"
    if integer and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
        raise ValueError(f"{name} must be an integer {where}, got {value!r}")
    try:
        ok = var.lo <= float(value) <= var.hi  # NaN is refused too
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name} must be {'an integer ' if integer else ''}{where}, got {value!r}")


def check_table_ranges(obj, prefix: str = "") -> None:
    """Check every field of the dataclass ``obj`` the table has a range for (the row whose
    default path is ``prefix + field``; for a sequence, element ``i`` by the row of
    ``field[i]``, elements beyond the table's by its last row)."""
    rows = _table_rows()
    for f in fields(obj):
        path, value = prefix + f.name, getattr(obj, f.name)
        if path in rows:
            check_table_range(f.name, value, rows[path])
        elif f"{path}[0]" in rows:
            if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
                raise ValueError(f"{f.name} must be a sequence of numbers, got {value!r}")
            var = rows[f"{path}[0]"]
            for i, v in enumerate(value):
                var = rows.get(f"{path}[{i}]", var)
                check_table_range(f"{f.name}[{i}]", v, var)


@dataclass(frozen=True)
class DisturbanceClass:
    """The disturbances the robust filter is certified for (per rollout constants):
    rotor thrust loss ``lambda in [0, thrust_loss_max]`` (both rotors, thrust and moment),
    quadratic drag ``-c v_j |v_j|`` with ``c in [0, drag_max]``, constant wind acceleration
    ``|w_j| <= wind_max[j]`` (m/s^2). The model's default (0.15, 0.2, (0.5, 0)) lies inside."""

    thrust_loss_max: float = 0.25
    drag_max: float = 0.3
    wind_max: tuple = (1.0, 1.0)

    def __post_init__(self):
        check_finite_array("wind_max", self.wind_max, (2,))
        check_table_ranges(self, "disturbance.")

    def contains(self, model: Quadrotor2D) -> bool:
        """Whether ``model``'s true disturbance lies in the class."""
        return bool(
            model.thrust_loss <= self.thrust_loss_max + 1e-12
            and model.drag <= self.drag_max + 1e-12
            and np.all(np.abs(model.wind) <= np.asarray(self.wind_max) + 1e-12)
        )

    def sample(self, rng: np.random.Generator, size: int) -> dict:
        """``size`` random members: arrays ``thrust_loss (B,)``, ``drag (B,)``, ``wind (B, 2)``."""
        w = np.asarray(self.wind_max, float)
        return {
            "thrust_loss": rng.uniform(0.0, self.thrust_loss_max, size),
            "drag": rng.uniform(0.0, self.drag_max, size),
            "wind": rng.uniform(-w, w, (size, 2)),
        }


@dataclass(frozen=True)
class RobustParams:
    """Design parameters of the certificate (defaults checked by ``dobcbf verify
    --check-barrier``). ``alpha_rot``: angular acceleration the rotation phase assumes at the
    worst thrust loss (rad/s^2); ``a_brake``: braking deceleration once aligned (m/s^2);
    ``tau``: linear braking-distance term (s); ``brake_thrusts``: thrust levels (N) a facet may
    brake with (the widest braking arc is used); ``drag_speed_margin``: velocity change allowed
    for in the drag bound of the rotation phase (m/s); ``rot_thrust_factor``: the rotation
    phase's thrust over the minimum that gives ``alpha_rot`` (> 1 leaves a strict margin: the
    fallback set then rotates faster than the certificate assumes); ``loss_intervals``: pieces
    of the thrust-loss interval the worst successor is bounded on (more: a tighter bound at a
    proportional cost)."""

    facets: int = 16
    alpha_rot: float = 150.0
    tilt_max: float = 0.55
    a_brake: float = 3.0
    tau: float = 0.05
    brake_thrusts: tuple = (0.4, 0.6)
    drag_speed_margin: float = 0.5
    rot_thrust_factor: float = 1.3
    bisection_steps: int = 5
    refine_rounds: int = 3
    first_pass: int = 12
    integration_margin: float = 1e-4
    loss_intervals: int = 1
    disturbance: DisturbanceClass = field(default_factory=DisturbanceClass)

    def __post_init__(self):
        check_table_ranges(self)
        # Not in the table (the C port has no such parameter).
        fp = self.first_pass
        if isinstance(fp, bool) or not isinstance(fp, int) or fp < 1:
            raise ValueError(f"first_pass must be an integer >= 1, got {fp!r}")
