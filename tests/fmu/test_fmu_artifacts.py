"""What the shipped FMUs carry for tools: the instantiation token derived from the model
description."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import uuid
import xml.etree.ElementTree as ET
import zipfile
from ctypes import byref
from pathlib import Path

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
    """xmlgen compiled against a copy of one model's config.h, edited by the test."""

    def __init__(self, tmp: Path, model: str, edit=None):
        model_dir = tmp / model
        shutil.copytree(FMU_SRC / "models" / model, model_dir)
        config = model_dir / "config.h"
        text = config.read_text()
        if edit is not None:
            edited = edit(text)
            assert edited != text, "the edit did not change config.h"
            config.write_text(edited)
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
    assert same.token() == md.guid  # the build is reproducible from config.h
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
