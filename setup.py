"""Build hook: every ``pip install`` (editable or not) compiles the filter core.

The metadata lives in ``pyproject.toml``; this file adds two extensions:

- the C filter core ``libdobcbf_core`` (``fmu_src/``, the same sources as the FMUs), which CMake
  builds without the FMUs (``-DDOBCBF_BUILD_FMUS=OFF``: no FMI headers needed) and which lands
  next to ``dobcbf/core.py``. It is a plain shared library loaded by ctypes, not a Python
  extension module, hence its own file name;
- ``dobcbf._stepper``, a small CPython extension (``dobcbf/_stepper.c``, numpy's C API) that is
  ``CoreFilter.step``'s fast path into that library: it calls the core through the address
  ctypes resolved, so it links to nothing else.

See ``docs/architecture.md`` for why setuptools drives CMake.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
CORE_MODULE = "dobcbf.libdobcbf_core"
CORE_FILE = "libdobcbf_core" + (".dylib" if sys.platform == "darwin" else ".so")


def find_cmake() -> str:
    """CMake from the ``cmake`` build requirement if present, else the one on PATH."""
    try:
        import cmake  # the PyPI wheel (a build-system requirement)

        exe = Path(cmake.CMAKE_BIN_DIR) / "cmake"
        if exe.is_file():
            return str(exe)
    except (ImportError, AttributeError):
        pass
    found = shutil.which("cmake")
    if found is None:
        raise RuntimeError("building dobcbf's filter core needs CMake >= 3.16 and a C compiler")
    return found


class BuildCore(build_ext):
    """build_ext that runs CMake for the core instead of compiling a Python module."""

    def get_ext_filename(self, fullname: str) -> str:
        parts = fullname.split(".")
        if parts[-1] == CORE_MODULE.split(".")[-1]:
            return os.path.join(*parts[:-1], CORE_FILE)
        return super().get_ext_filename(fullname)

    def build_extension(self, ext: Extension) -> None:
        if ext.name != CORE_MODULE:
            import numpy  # a build requirement; its headers only at build time

            ext.include_dirs.append(numpy.get_include())
            super().build_extension(ext)
            return
        cmake = find_cmake()
        build_dir = Path(self.build_temp).resolve() / "dobcbf_core"
        build_type = "Debug" if self.debug else "Release"
        source = str(ROOT / "fmu_src")
        flags = ["-DDOBCBF_BUILD_FMUS=OFF", f"-DCMAKE_BUILD_TYPE={build_type}"]
        jobs = str(max(1, min(2, os.cpu_count() or 1)))
        subprocess.run([cmake, "-S", source, "-B", str(build_dir), *flags], check=True)
        build = [cmake, "--build", str(build_dir), "--target", "dobcbf_core", "-j", jobs]
        subprocess.run(build, check=True)
        target = Path(self.get_ext_fullpath(ext.name))
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(build_dir / CORE_FILE, target)


STEPPER = Extension(
    "dobcbf._stepper",
    sources=["dobcbf/_stepper.c"],
    include_dirs=["fmu_src/src"],  # dobcbf_core.h (the output's layout), dobcbf_math.h
    depends=["fmu_src/src/dobcbf_core.h", "fmu_src/src/dobcbf_math.h"],
)

setup(
    ext_modules=[Extension(CORE_MODULE, sources=[]), STEPPER],
    cmdclass={"build_ext": BuildCore},
)
