"""The package's import graph: ``dobcbf.filter`` imports on its own, and no two ``dobcbf``
modules import each other at module level (a cycle), so each module can be read and loaded
on its own (issue 16)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "dobcbf"


def _module_imports() -> dict[str, set[str]]:
    """``dobcbf.<module>`` -> the ``dobcbf`` modules it imports at module level (imports
    inside functions are deferred: they run after both modules are loaded)."""
    names = {f"dobcbf.{p.stem}" for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    graph = {}
    for path in PACKAGE.glob("*.py"):
        name = "dobcbf" if path.stem == "__init__" else f"dobcbf.{path.stem}"
        deps = set()
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name in names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                module = node.module if node.level == 0 else f"dobcbf.{node.module}"
                if module in names:
                    deps.add(module)
                if module == "dobcbf":  # from dobcbf import core
                    deps |= {f"dobcbf.{a.name}" for a in node.names} & names
        graph[name] = deps - {name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, done, path = [], set(), []

    def visit(m):
        if m in path:
            found.append(path[path.index(m) :] + [m])
            return
        if m in done:
            return
        path.append(m)
        for d in sorted(graph.get(m, ())):
            visit(d)
        path.pop()
        done.add(m)

    for m in sorted(graph):
        visit(m)
    return found


def test_no_import_cycle_among_dobcbf_modules():
    graph = _module_imports()
    assert "dobcbf.filter" in graph and "dobcbf.robust" in graph
    assert "dobcbf.robust" not in graph["dobcbf.filter"]  # for_model imports it when asked
    assert "dobcbf.filter" not in graph["dobcbf.robust"]  # robust_filter likewise
    assert _cycles(graph) == []


def test_the_filter_module_imports_on_its_own():
    code = "import dobcbf.filter, sys; print('dobcbf.robust' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"  # the robust certificate is loaded only when built


def test_a_cycle_would_be_found():
    assert _cycles({"a": {"b"}, "b": {"a"}}) == [["a", "b", "a"]]


def test_every_entry_point_reads_the_one_registry_of_filter_names():
    import pytest

    from dobcbf import verify
    from dobcbf.bridge import config as bridge_config
    from dobcbf.filter import CONFIGS, FILTERS, make_filter
    from dobcbf.models import Unicycle
    from dobcbf.sim.envs import filter_wrapper

    assert filter_wrapper.FILTER_CHOICES == tuple(FILTERS) == ("none", "dob-cbf", "gp-cbf")
    assert verify.CONFIGS == CONFIGS and bridge_config.ENGINE_CONFIGS == ("default", *CONFIGS)
    assert make_filter(Unicycle(), "dob-cbf", config="nominal").config == "nominal"
    with pytest.raises(ValueError, match="'nominal-cbf' is now dob-cbf with config='nominal'"):
        make_filter(Unicycle(), "nominal-cbf")
    with pytest.raises(ValueError, match="unknown filter 'cbf'; choose one of none, dob-cbf"):
        make_filter(Unicycle(), "cbf")
    with pytest.raises(ValueError, match="'none' takes no parameters"):
        make_filter(Unicycle(), "none", margin=1.0)
