"""What the shipped FMUs carry for tools: the instantiation token derived from the model
description, the FMI cross-check files (``_in.csv``, ``_ref.csv``, ``_ref.opt``) and
fmu-manipulation-toolbox's ``fmutool -check``."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
import uuid
import xml.etree.ElementTree as ET
import zipfile
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy
from tolerance import assert_close

from dobcbf import fmu_crosscheck
from dobcbf.fmu_build import FMI_VERSIONS, MODELS

FMU_SRC = Path(__file__).resolve().parents[2] / "fmu_src"
CASES = [(m, v) for v in FMI_VERSIONS for m in MODELS]
IDS = [f"{m}-fmi{v}" for m, v in CASES]


# ---- the instantiation token ----


def interface_text(xml: bytes) -> str:
    """The text xmlgen hashes into the token (``interface_text`` in fmu_src/src/xmlgen.c),
    rebuilt here from a modelDescription.xml alone: model identifier, enumeration items and,
    per variable, value reference, name, type, causality, variability, start, min, max, unit."""
    root = ET.fromstring(xml)
    fmi3 = root.get("fmiVersion").startswith("3")
    lines = [
        "dobcbf-interface 1",
        f"modelIdentifier={root.find('CoSimulation').get('modelIdentifier')}",
    ]
    types = root.find("TypeDefinitions")
    for t in types if types is not None else []:
        for item in t.findall("Item" if fmi3 else "Enumeration/Item"):
            lines.append(
                f"enumeration={t.get('name')}\titem={item.get('value')}\tname={item.get('name')}"
            )
    for v in root.find("ModelVariables"):
        typed = v if fmi3 else v[0]
        kind = {"Float64": "Real", "Int32": "Integer"}.get(typed.tag, typed.tag)
        fields = [f"vr={v.get('valueReference')}", f"name={v.get('name')}", f"type={kind}"]
        fields += [f"causality={v.get('causality')}", f"variability={v.get('variability')}"]
        fields += [f"{k}={typed.get(k)}" for k in ("start", "min", "max", "unit") if typed.get(k)]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def token_of(text: str) -> str:
    """A version-8 UUID of the text's SHA-256, in braces."""
    digest = bytearray(hashlib.sha256(text.encode()).digest()[:16])
    digest[6] = (digest[6] & 0x0F) | 0x80
    digest[8] = (digest[8] & 0x3F) | 0x80
    return "{" + str(uuid.UUID(bytes=bytes(digest))) + "}"


def shipped(path: Path) -> tuple[bytes, str]:
    """The FMU's modelDescription.xml and the token its sources/fmu_token.h compiles in."""
    with zipfile.ZipFile(path) as z:
        header = z.read("sources/fmu_token.h").decode()
        return z.read("modelDescription.xml"), re.search(r'TOKEN "(\{[^"]+\})"', header).group(1)


def test_tokens_are_the_hash_of_each_model_description(fmu_build):
    tokens = {}
    for model, version in CASES:
        xml, compiled = shipped(fmu_build.fmu(model, version))
        md = read_model_description(str(fmu_build.fmu(model, version)))
        assert md.guid == token_of(interface_text(xml)), (model, version)
        assert compiled == md.guid, (model, version)
        assert uuid.UUID(md.guid).version == 8
        tokens.setdefault(model, set()).add(md.guid)
    # one interface per model, the same in both FMI versions; no two models share a token
    assert all(len(t) == 1 for t in tokens.values())
    assert len({t for ts in tokens.values() for t in ts}) == len(MODELS)


class Xmlgen:
    """xmlgen compiled against a copy of one model's config.h and variables.h (its generated
    variable table), edited by the test."""

    def __init__(self, tmp: Path, model: str, edit=None):
        model_dir = tmp / model
        shutil.copytree(FMU_SRC / "models" / model, model_dir)
        if edit is not None:
            changed = []
            for header in (model_dir / "config.h", model_dir / "variables.h"):
                text = header.read_text()
                edited = edit(text)
                if edited != text:
                    header.write_text(edited)
                    changed.append(header.name)
            assert changed, "the edit changed neither config.h nor variables.h"
        self.exe = tmp / f"xmlgen_{model}"
        cc = shutil.which("cc") or shutil.which("gcc")
        cmd = [cc, "-std=c99", "-DDOBCBF_XMLGEN", f"-I{FMU_SRC / 'src'}", f"-I{model_dir}"]
        cmd += [str(FMU_SRC / "src" / "xmlgen.c"), "-o", str(self.exe), "-lm"]
        subprocess.run(cmd, check=True, capture_output=True, timeout=120)

    def run(self, kind: str, out: Path) -> str:
        subprocess.run([str(self.exe), kind, str(out)], check=True, timeout=60)
        return out.read_text()

    def token(self) -> str:
        header = self.run("token", self.exe.with_suffix(".h"))
        return re.search(r'TOKEN "(\{[^"]+\})"', header).group(1)


EDITS = {
    "start value": lambda s: s.replace(
        '"substeps", T_INTEGER, C_PARAMETER, V_FIXED, 4,',
        '"substeps", T_INTEGER, C_PARAMETER, V_FIXED, 5,',
    ),
    "name": lambda s: s.replace('"slip", T_REAL', '"slip_speed", T_REAL'),
    "variability": lambda s: s.replace(
        '"slip", T_REAL, C_PARAMETER, V_TUNABLE', '"slip", T_REAL, C_PARAMETER, V_FIXED'
    ),
    "type": lambda s: s.replace('"substeps", T_INTEGER', '"substeps", T_REAL'),
    "model identifier": lambda s: s.replace(
        'MODEL_IDENTIFIER "Unicycle"', 'MODEL_IDENTIFIER "Unicycle2"'
    ),
}


def test_different_variable_tables_give_different_tokens(fmu_build, tmp_path):
    same = Xmlgen(tmp_path / "same", "Unicycle")
    md = read_model_description(str(fmu_build.fmu("Unicycle", 2)))
    assert same.token() == md.guid  # the build is reproducible from the headers
    # what xmlgen hashes is exactly what the test rebuilds from the shipped XML
    xml, _ = shipped(fmu_build.fmu("Unicycle", 3))
    assert same.run("interface", tmp_path / "interface.txt") == interface_text(xml)
    tokens = {"unchanged": same.token()}
    for what, edit in EDITS.items():
        tokens[what] = Xmlgen(tmp_path / what.replace(" ", "_"), "Unicycle", edit).token()
    assert len(set(tokens.values())) == len(tokens), tokens


@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_a_wrong_token_is_refused_with_a_message(fmu_build, version):
    path = fmu_build.fmu("DobCbfUnicycle", version)
    md = read_model_description(str(path))
    wrong = token_of("an older interface")
    messages = []

    def log3(env, status, category, message):
        messages.append(message.decode())

    callbacks = _callbacks2(messages)  # kept alive until the test ends
    unzipdir = extract(str(path))
    try:
        cls = FMU3Slave if version == 3 else FMU2Slave
        fmu = cls(guid=wrong, unzipDirectory=unzipdir, modelIdentifier="DobCbfUnicycle")
        with pytest.raises(Exception, match="Failed to instantiate"):
            if version == 3:
                fmu.instantiate(loggingOn=True, logMessage=log3)
            else:
                fmu.instantiate(callbacks=callbacks, loggingOn=True)
        # the right token still works with the same binary
        fmu = cls(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier="DobCbfUnicycle")
        fmu.instantiate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzipdir, ignore_errors=True)
    assert len(messages) == 1, messages
    assert "does not match this binary" in messages[0] and md.guid in messages[0]
    if version == 2:
        assert wrong in messages[0]  # FMI 2 names the token it was given, too


def _callbacks2(messages: list[str]) -> fmi2CallbackFunctions:
    """FMI 2 callbacks whose logger collects the formatted messages (fmpy's proxy formats
    the variadic arguments)."""

    def log(env, instance, status, category, message):
        messages.append(message.decode())

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))
    return cb


# ---- the cross-check files ----


def _names(path: Path) -> list[str]:
    first = path.read_text().split("\n", 1)[0].split(",")
    assert all(n.startswith('"') and n.endswith('"') for n in first), first  # quoted names
    return [n.strip('"') for n in first]


@pytest.mark.parametrize("model, version", CASES, ids=IDS)
def test_crosscheck_files_follow_the_rules(fmu_build, model, version):
    files = fmu_build.crosscheck(model, version)
    md = read_model_description(str(fmu_build.fmu(model, version)))
    opts = fmu_crosscheck.read_opt(files["opt"])  # fmpy's reader checks the required elements
    de = md.defaultExperiment
    assert (opts["StartTime"], opts["StopTime"], opts["StepSize"]) == (
        0.0,
        float(de.stopTime),
        float(de.stepSize),
    )
    assert opts["RelTol"] == fmu_crosscheck.REL_TOL
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert _names(files["in"]) == ["time", *inputs]
    assert _names(files["ref"]) == ["time", *outputs]
    for which in ("in", "ref"):
        assert files[which].stat().st_size < 1_000_000
        table = fmu_crosscheck.read_csv(files[which])
        t = table["time"]
        assert t[0] == opts["StartTime"] and t[-1] == pytest.approx(opts["StopTime"], rel=1e-12)
        assert np.all(np.diff(t) > 0)
        assert np.all(np.isfinite(table.view((float, len(table.dtype.names)))))
    if model.startswith("DobCbf"):
        ref = fmu_crosscheck.read_csv(files["ref"])
        assert set(np.unique(ref["intervened"])) == {0.0, 1.0}  # the inputs make the filter act


@pytest.mark.parametrize("version", FMI_VERSIONS)
@pytest.mark.parametrize("filter_model", sorted(fmu_crosscheck.PAIRS))
def test_crosscheck_inputs_are_one_closed_loop(fmu_build, filter_model, version):
    """The plant's reference states are the filter's inputs, and the plant's inputs are the
    filter's reference u_safe (fmpy records the decision on x_k at t_{k+1})."""
    plant_model = fmu_crosscheck.PAIRS[filter_model]
    f = {
        k: fmu_crosscheck.read_csv(p)
        for k, p in fmu_build.crosscheck(filter_model, version).items()
        if k != "opt"
    }
    p = {
        k: fmu_crosscheck.read_csv(p)
        for k, p in fmu_build.crosscheck(plant_model, version).items()
        if k != "opt"
    }
    states = [n for n in f["in"].dtype.names if n.startswith("x.")]
    for s in states:
        assert_close(
            p["ref"][s], f["in"][s], rtol=1e-12, atol=1e-12 * np.abs(f["in"][s]).max(), what=s
        )
    for i in range(1, len(p["in"].dtype.names)):
        u, safe = p["in"][f"u[{i}]"], f["ref"][f"u_safe[{i}]"]
        assert u[0] == safe[0]
        assert_close(safe[1:], u[:-1], rtol=1e-12, atol=1e-12 * np.abs(u).max(), what=f"u[{i}]")


def compare_with_reference(result: np.ndarray, reference: np.ndarray, rel_tol: float) -> None:
    """Each column within ``rel_tol`` of its reference value, plus ``rel_tol`` of the column's
    largest magnitude for values crossing zero: a tolerance relative to the values throughout."""
    names = list(reference.dtype.names)
    assert list(result.dtype.names) == names
    actual = np.column_stack([np.asarray(result[n], dtype=float) for n in names])
    expected = np.column_stack([np.asarray(reference[n], dtype=float) for n in names])
    scale = rel_tol * np.abs(expected).max(axis=0)
    assert_close(actual, expected, rtol=rel_tol, atol=scale, columns=names, what="re-simulation")


@pytest.mark.parametrize("model, version", CASES, ids=IDS)
def test_resimulating_on_the_inputs_reproduces_the_reference(fmu_build, model, version):
    files = fmu_build.crosscheck(model, version)
    opts = fmu_crosscheck.read_opt(files["opt"])
    inputs, reference = (fmu_crosscheck.read_csv(files[k]) for k in ("in", "ref"))
    result = fmu_crosscheck.simulate(fmu_build.fmu(model, version), inputs, opts)
    assert len(result) == len(reference)
    compare_with_reference(result, reference, opts["RelTol"])
    # the comparison would catch a change of 10 RelTol in one value
    changed = reference.copy()
    name = reference.dtype.names[1]
    row = int(np.argmax(np.abs(reference[name])))
    changed[name][row] *= 1 + 10 * opts["RelTol"]
    with pytest.raises(AssertionError, match=re.escape(name)):
        compare_with_reference(result, changed, opts["RelTol"])


def test_crosscheck_command_runs_with_only_fmpy_installed(fmu_build):
    """``dobcbf fmu crosscheck`` rewrites all 24 files needing fmpy (and its numpy) only."""
    from test_fmu_build_minimal import ABSENT, RUNNER

    cmd = [sys.executable, "-c", RUNNER, ",".join(ABSENT), "fmu", "crosscheck"]
    cmd += ["--build-dir", str(fmu_build.build_dir)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    expected = [str(p) for m, v in CASES for p in fmu_build.crosscheck(m, v).values()]
    assert sorted(proc.stdout.split()) == sorted(expected)


# ---- fmu-manipulation-toolbox ----


def fmutool_check(path: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("fmutool")
    assert exe is not None, "fmutool not found: install the dev extra (fmu-manipulation-toolbox)"
    return subprocess.run(
        [exe, "-input", str(path), "-check"], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize("model, version", CASES, ids=IDS)
def test_fmutool_check_reports_no_error(fmu_build, model, version):
    proc = fmutool_check(fmu_build.fmu(model, version))
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert not re.search(r"^ERROR", out, re.MULTILINE), out
    assert f"This FMU seems to be compliant with FMI-{version}.0." in out, out
    assert f"No semantic error against the FMI-{version} standard." in out, out


def test_fmutool_check_fails_a_broken_model_description(fmu_build, tmp_path):
    """The check is not vacuous: two variables with one name make it fail."""
    source = fmu_build.fmu("Unicycle", 2)
    broken = tmp_path / "Unicycle.fmu"
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'name="u[2]"', b'name="u[1]"')
            zout.writestr(item, data)
    proc = fmutool_check(broken)
    assert proc.returncode != 0
    assert "used by several variables" in proc.stdout + proc.stderr
