"""The shipped binaries (every FMU's and the compiled core) need glibc 2.17 at most, so they
load on RHEL 7+, Debian 8+ and Ubuntu 14.04+, not only where they were built (glibc_compat.h
binds libm's newer symbol versions to the original ones)."""

from __future__ import annotations

import platform
import re
import shutil
import subprocess
import zipfile

import pytest

BASELINE = (2, 17)

pytestmark = pytest.mark.skipif(
    platform.system() != "Linux" or platform.machine() != "x86_64" or not shutil.which("objdump"),
    reason="the baseline is stated for x86-64 Linux (objdump needed)",
)


def newest_glibc(path) -> tuple[int, ...]:
    out = subprocess.run(["objdump", "-T", str(path)], capture_output=True, text=True, check=True)
    versions = {tuple(map(int, v.split("."))) for v in re.findall(r"GLIBC_([0-9.]+)", out.stdout)}
    return max(versions)


def test_shipped_binaries_need_at_most_glibc_2_17(fmu_build, tmp_path):
    binaries = [fmu_build.core_library]
    for fmu in fmu_build.fmus:
        with zipfile.ZipFile(fmu) as z:
            for name in z.namelist():
                if name.startswith("binaries/") and name.endswith(".so"):
                    binaries.append(z.extract(name, tmp_path / fmu.stem / fmu.parent.name))
    assert len(binaries) == 1 + len(fmu_build.fmus)
    found = {str(b): newest_glibc(b) for b in binaries}
    assert all(v <= BASELINE for v in found.values()), found
