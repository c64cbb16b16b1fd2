"""The one description of every FMU variable: name, causality, type, range, unit and meaning.

The table is ``fmu_variables.csv`` beside this module, one row per variable and FMU. Each FMU's
variable table (``fmu_src/models/<Model>/variables.h``, the X-macro ``MODEL_VARIABLES``
its ``modelDescription.xml`` and value references come from) is generated from here, and so is
the bridge's table of filter parameters. A parameter's default is not written here: ``start`` names
where the Python reference keeps it (``"robust:params.alpha_rot"`` is ``alpha_rot`` of the robust
filter ``DobCbfFilter.for_model(model, "robust")``; ``"model:mass"`` the model's), so the Python
configuration stays the one place a default lives. A number is a fixed start (inputs, outputs, the
FMU's own conventions such as ``turn_rate = 0`` for "automatic").

``python -m dobcbf.parameters write`` regenerates the headers; ``check`` fails when one is stale.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

INF = math.inf
KINDS = ("real", "integer", "boolean", "enum")
CAUSALITIES = ("input", "output", "parameter")
VARIABILITIES = ("continuous", "discrete", "fixed", "tunable")


@dataclass(frozen=True)
class V:
    """One FMU variable (value reference: its position in the table, after ``time``)."""

    name: str
    c_id: str  # the value-reference symbol in C
    causality: str
    start: float | str  # a number, or where the Python reference keeps the default
    unit: str
    doc: str
    kind: str = "real"
    var: str | None = None  # variability; default: tunable parameters, discrete non-reals
    lo: float = -INF
    hi: float = INF
    mavlink: str | None = None  # the bridge's MAVLink param_id, for the filter parameters it shows

    def __post_init__(self):
        if self.kind not in KINDS or self.causality not in CAUSALITIES:
            raise ValueError(f"{self.name}: kind {self.kind!r} / causality {self.causality!r}")
        if self.var is None:
            default = "tunable" if self.causality == "parameter" else "continuous"
            if self.kind != "real" and self.causality != "parameter":
                default = "discrete"
            object.__setattr__(self, "var", default)
        if self.var not in VARIABILITIES:
            raise ValueError(f"{self.name}: variability {self.var!r}")
        if self.mavlink is not None and len(self.mavlink) > 16:
            raise ValueError(
                f"{self.name}: MAVLink param_id {self.mavlink!r} is over 16 characters"
            )


@dataclass(frozen=True)
class Interface:
    """The variables of one FMU; ``model`` is its identifier and folder under fmu_src/models."""

    model: str
    variables: tuple[V, ...]

    def __getitem__(self, name: str) -> V:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(f"{self.model} has no variable {name!r}")


TABLE = Path(__file__).with_name("fmu_variables.csv")


def _number_or_path(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def load(path: Path = TABLE) -> dict[str, Interface]:
    """Every FMU's :class:`Interface` from the table, in row order (the value references)."""
    by_model: dict[str, list[V]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            by_model.setdefault(row["fmu"], []).append(
                V(
                    row["name"],
                    row["c_id"],
                    row["causality"],
                    _number_or_path(row["start"]),
                    row["unit"],
                    row["description"],
                    kind=row["kind"],
                    var=row["variability"],
                    lo=float(row["min"]),
                    hi=float(row["max"]),
                    mavlink=row["mavlink"] or None,
                )
            )
    return {m: Interface(m, tuple(vs)) for m, vs in by_model.items()}


INTERFACES = load()

# Defaults the reference keeps in another form than one attribute.
_DERIVED = {
    "paper:margin": lambda refs: refs["paper"].barriers[0].radius / refs["model"].obstacles[0][2],
    "model:obstacle_count": lambda refs: len(refs["model"].obstacles),
    "robust:grid_size": lambda refs: round(math.sqrt(len(refs["robust"].grid))),
}
_TOKEN = re.compile(r"\.?(\w+)|\[(\d+)\]")


def references(model=None, filters: dict | None = None) -> dict:
    """What ``start`` paths are read from: ``model``, and the ``robust`` and ``paper`` filters
    (built with their defaults unless given, e.g. the bridge's running engine)."""
    from dobcbf.filter import DobCbfFilter

    refs = {"model": model}
    for config in ("robust", "paper"):
        f = (filters or {}).get(config)
        refs[config] = (
            f if f is not None else DobCbfFilter.for_model(model, config, backend="python")
        )
    return refs


@cache
def _default_references(model_id: str) -> dict:
    from dobcbf.models import Quadrotor2D, Unicycle

    model = Quadrotor2D() if model_id.endswith("Quadrotor2D") else Unicycle()
    if not model_id.startswith("DobCbf"):
        return {"model": model}
    return references(model)


def value(var: V, refs: dict) -> float:
    """The value of ``var`` read from ``refs`` (:func:`references`); a fixed start as it is."""
    if not isinstance(var.start, str):
        return float(var.start)
    if var.start in _DERIVED:
        return float(_DERIVED[var.start](refs))
    root, _, path = var.start.partition(":")
    obj = refs[root]
    for attr, index in _TOKEN.findall(path):
        obj = getattr(obj, attr) if attr else obj[int(index)]
    return float(obj)


def by_reference(model_id: str, root: str) -> dict[str, V]:
    """The variables of FMU ``model_id`` whose default the reference keeps under ``root`` (e.g.
    ``"robust:params."``), by the rest of that path (``"alpha_rot"``, ``"brake_thrusts[0]"``,
    ``"disturbance.wind_max[1]"``): the ranges a reference configuration checks its own
    parameters against, so each range is written once."""
    return {
        v.start[len(root) :]: v
        for v in INTERFACES[model_id].variables
        if isinstance(v.start, str) and v.start.startswith(root)
    }


def default(model_id: str, name: str) -> float:
    """The default (FMU start value) of variable ``name`` of FMU ``model_id``."""
    return value(INTERFACES[model_id][name], _default_references(model_id))


def _c_number(x: float, kind: str) -> str:
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    if kind != "real":
        if x != int(x):
            raise ValueError(f"{x!r} is not an integer")
        return str(int(x))
    return repr(float(x))


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_header(interface: Interface) -> str:
    """``variables.h`` of one FMU: the X-macro table ``MODEL_VARIABLES`` (fmu_src/src/model.h)."""
    refs = _default_references(interface.model)
    time = 'X(VR_TIME, "time", T_REAL, C_INDEPENDENT, V_CONTINUOUS, 0, -INF, INF, "s", '
    rows = [time + '"Simulation time")']
    for v in interface.variables:
        start = value(v, refs)
        if not v.lo <= start <= v.hi:
            raise ValueError(
                f"{interface.model}.{v.name}: start {start!r} outside [{v.lo}, {v.hi}]"
            )
        nums = ", ".join(_c_number(x, v.kind) for x in (start, v.lo, v.hi))
        kinds = f"T_{v.kind.upper()}, C_{v.causality.upper()}, V_{v.var.upper()}"
        head = f"X({v.c_id}, {_c_string(v.name)}, {kinds}, {nums}, {_c_string(v.unit)},"
        rows.append(f"{head} \\\n      {_c_string(v.doc)})")
    body = " \\\n    ".join(rows)
    return (
        f"/* {interface.model}: the FMU's variables. Generated by `python -m dobcbf.parameters "
        "write`\n * from dobcbf/parameters.py: edit there, not here. */\n"
        "#ifndef DOBCBF_VARIABLES_H\n#define DOBCBF_VARIABLES_H\n\n#include <math.h>\n\n"
        "#ifndef INF\n#define INF HUGE_VAL\n#endif\n\n"
        "/* id, name, type, causality, variability, start, min, max, unit, description */\n"
        f"#define MODEL_VARIABLES(X) \\\n    {body}\n\n#endif\n"
    )


def header_path(root: Path, interface: Interface) -> Path:
    return root / "fmu_src" / "models" / interface.model / "variables.h"


def _source_root() -> Path:
    root = Path(__file__).resolve().parents[1]
    if not (root / "fmu_src" / "models").is_dir():
        raise SystemExit(f"no fmu_src/models under {root}: run this from a source checkout")
    return root


def stale(root: Path) -> list[Path]:
    """The generated headers under ``root`` that differ from the table (or are missing)."""
    out = []
    for interface in INTERFACES.values():
        path = header_path(root, interface)
        if not path.is_file() or path.read_text() != c_header(interface):
            out.append(path)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m dobcbf.parameters",
        description="Generate the FMUs' variable tables (fmu_src/models/*/variables.h) from "
        "dobcbf/fmu_variables.csv, or check that they are current.",
    )
    ap.add_argument("action", choices=("write", "check"))
    args = ap.parse_args(argv)
    root = _source_root()
    paths = stale(root)
    if args.action == "write":
        by_path = {header_path(root, i): i for i in INTERFACES.values()}
        for path in paths:
            path.write_text(c_header(by_path[path]))
            print(f"wrote {path.relative_to(root)}")
        return 0
    if paths:
        names = ", ".join(str(p.relative_to(root)) for p in paths)
        print(f"stale: {names}; run `python -m dobcbf.parameters write`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
