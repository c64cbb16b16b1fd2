"""The package's import graph: ``dobcbf.filter`` imports on its own, and no two ``dobcbf``
modules import each other at module level (a cycle), so each module can be read and loaded
on its own (issue 16)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "dobcbf"


def _module_name(path: Path) -> str:
    parts = ("dobcbf", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _module_imports() -> dict[str, set[str]]:
    """``dobcbf.<module>`` (subpackages' modules included) -> the ``dobcbf`` modules it imports
    at module level (imports inside functions are deferred: they run after both modules are
    loaded)."""
    paths = sorted(PACKAGE.rglob("*.py"))
    names = {_module_name(p) for p in paths}
    graph = {}
    for path in paths:
        name = _module_name(path)
        package = name if path.stem == "__init__" else name.rpartition(".")[0]
        deps = set()
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name in names}
            elif isinstance(node, ast.ImportFrom):
                base = package.rsplit(".", node.level - 1)[0] if node.level else ""
                module = ".".join(p for p in (base, node.module or "") if p)
                if module in names:
                    deps.add(module)
                # from dobcbf import core, from dobcbf.robust import params: submodules
                deps |= {f"{module}.{a.name}" for a in node.names} & names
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
    robust = {m for m in graph if m == "dobcbf.robust" or m.startswith("dobcbf.robust.")}
    assert "dobcbf.filter" in graph and {"dobcbf.robust", "dobcbf.robust.filter"} <= robust
    assert not robust & graph["dobcbf.filter"]  # for_model imports the package when asked
    assert all("dobcbf.filter" not in graph[m] for m in robust)  # robust_filter likewise
    assert _cycles(graph) == []


def test_the_graph_sees_subpackages_and_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "dobcbf"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from dobcbf.sub import b\n")
    (pkg / "sub" / "__init__.py").write_text("from .b import X\n")
    (pkg / "sub" / "b.py").write_text("from .. import a\n\ndef f():\n    import dobcbf.c\n")
    (pkg / "c.py").write_text("")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    graph = _module_imports()
    assert graph["dobcbf.a"] == {"dobcbf.sub", "dobcbf.sub.b"}
    assert graph["dobcbf.sub"] == {"dobcbf.sub.b"}
    assert graph["dobcbf.sub.b"] == {"dobcbf", "dobcbf.a"}  # the deferred import is not counted
    assert _cycles(graph) == [["dobcbf.a", "dobcbf.sub", "dobcbf.sub.b", "dobcbf.a"]]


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
