"""``dobcbf fmu build``: configure and build the C FMUs with CMake.

Wraps ``cmake -S fmu_src -B build/fmu && cmake --build build/fmu``, passing the FMI headers that
fmpy ships. Produces ``<build>/fmus/fmi2/<Model>.fmu`` and ``<build>/fmus/fmi3/<Model>.fmu`` for
the filter FMUs ``DobCbfUnicycle``, ``DobCbfQuadrotor2D`` and the plants ``Unicycle``,
``Quadrotor2D``, plus ``libdobcbf_core.so`` (the compiled core, as ``pip install`` builds it),
``libdobcbf_qp.so`` (the QP solver, for the cross-checks) and ``fmu_step_bench`` (the step
benchmark), then the FMI cross-check files ``<Model>_in.csv``, ``<Model>_ref.csv`` and
``<Model>_ref.opt`` next to each FMU (``dobcbf.fmu_crosscheck``; ``dobcbf fmu crosscheck``
rewrites them). Needs CMake, a C compiler and fmpy only: this module imports nothing else of the
package (the ``dobcbf`` command imports only it for ``dobcbf fmu``).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

MODELS = ("DobCbfUnicycle", "DobCbfQuadrotor2D", "Unicycle", "Quadrotor2D")
FMI_VERSIONS = (2, 3)


@dataclass(frozen=True)
class FmuBuild:
    """Where a build put its products."""

    build_dir: Path

    def fmu(self, model: str, fmi_version: int) -> Path:
        """Path of ``model``'s FMU for FMI ``fmi_version`` (2 or 3)."""
        if model not in MODELS:
            raise ValueError(f"unknown FMU {model!r}; choose one of {', '.join(MODELS)}")
        if fmi_version not in FMI_VERSIONS:
            raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
        return self.build_dir / "fmus" / f"fmi{fmi_version}" / f"{model}.fmu"

    @property
    def fmus(self) -> list[Path]:
        return [self.fmu(m, v) for v in FMI_VERSIONS for m in MODELS]

    def crosscheck(self, model: str, fmi_version: int) -> dict[str, Path]:
        """``model``'s cross-check files: ``in`` (_in.csv), ``ref`` (_ref.csv), ``opt``."""
        from dobcbf.fmu_crosscheck import artifacts

        return artifacts(self.fmu(model, fmi_version))

    @property
    def core_library(self) -> Path:
        return self.build_dir / "libdobcbf_core.so"

    @property
    def qp_library(self) -> Path:
        return self.build_dir / "libdobcbf_qp.so"

    @property
    def benchmark(self) -> Path:
        return self.build_dir / "fmu_step_bench"


def repo_root() -> Path:
    return Path(__file__).resolve().parent.parent


def default_source_dir() -> Path:
    return repo_root() / "fmu_src"


def default_build_dir() -> Path:
    return repo_root() / "build" / "fmu"


def fmi_headers_dir() -> Path:
    """The FMI 2.0 / 3.0 headers shipped with fmpy (``fmpy/c-code``)."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").is_file() or not (path / "fmi3Functions.h").is_file():
        raise FileNotFoundError(f"fmpy's FMI headers not found in {path}; reinstall fmpy")
    return path


def find_cmake() -> str:
    """CMake on PATH, else the one of the ``cmake`` package (the ``dev`` extra)."""
    found = shutil.which("cmake")
    if found is None:
        try:
            import cmake

            exe = Path(cmake.CMAKE_BIN_DIR) / "cmake"
            found = str(exe) if exe.is_file() else None
        except (ImportError, AttributeError):
            pass
    if found is None:
        raise FileNotFoundError("cmake not found on PATH: install CMake >= 3.16 and a C compiler")
    return found


def build(
    build_dir: Path | None = None,
    source_dir: Path | None = None,
    jobs: int = 2,
    build_type: str = "Release",
    progress: bool = False,
    crosscheck: bool = True,
) -> FmuBuild:
    """Configure (if needed) and build everything, then (``crosscheck``) write the cross-check
    files where they are older than their FMU; returns where the products are.

    Raises ``FileNotFoundError`` if cmake or the sources are missing and ``RuntimeError`` with
    the compiler's output if the build fails.
    """
    source_dir = Path(source_dir or default_source_dir())
    build_dir = Path(build_dir or default_build_dir())
    if not (source_dir / "CMakeLists.txt").is_file():
        raise FileNotFoundError(
            f"{source_dir}/CMakeLists.txt not found: run from a source checkout of dobcbf or pass "
            "--source <path to fmu_src>"
        )
    cmake = find_cmake()
    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs!r}")
    build_dir.mkdir(parents=True, exist_ok=True)
    configure = [
        cmake,
        "-S",
        str(source_dir),
        "-B",
        str(build_dir),
        f"-DCMAKE_BUILD_TYPE={build_type}",
        f"-DFMI_HEADERS_DIR={fmi_headers_dir()}",
    ]
    _run(configure, "configure")
    _run([cmake, "--build", str(build_dir), "-j", str(int(jobs))], "build", progress)
    result = FmuBuild(build_dir)
    products = result.fmus + [result.core_library, result.qp_library]
    missing = [str(p) for p in products if not p.is_file()]
    if missing:
        raise RuntimeError(f"build finished but these products are missing: {', '.join(missing)}")
    if crosscheck:
        from dobcbf.fmu_crosscheck import generate

        try:
            generate(build_dir / "fmus")
        except Exception as exc:  # fmpy raises plain Exceptions: say which step failed
            raise RuntimeError(f"writing the cross-check files failed: {exc}") from exc
    return result


def _run(cmd: list[str], what: str, progress: bool = False) -> None:
    env = dict(os.environ, CLICOLOR="0")
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    lines = []
    bar = None
    if progress:
        from dobcbf.progress import progress as make_bar  # plain lines when piped

        try:
            bar = make_bar(total=100, desc=f"cmake {what}", unit="%", leave=False)
        except ImportError:  # a terminal but no tqdm (only fmpy installed): no bar
            bar = None
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line)
        match = re.match(r"\[\s*(\d+)%\]", line)
        if bar is not None and match:
            bar.update(int(match.group(1)) - bar.n)
    proc.wait()
    if bar is not None:
        bar.close()
    if proc.returncode != 0:
        tail = "".join(lines[-40:])
        raise RuntimeError(f"cmake {what} failed (exit {proc.returncode}):\n{tail}")


def register(sub) -> None:
    p = sub.add_parser(
        "fmu",
        help="build the C FMUs (filter and plant, FMI 2.0 and 3.0)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    fmu_sub = p.add_subparsers(dest="fmu_command", metavar="ACTION", required=True)
    b = fmu_sub.add_parser(
        "build",
        help="configure and build with CMake",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    b.add_argument(
        "--build-dir", type=Path, default=default_build_dir(), help="CMake build directory"
    )
    b.add_argument(
        "--source", type=Path, default=default_source_dir(), help="the fmu_src directory"
    )
    b.add_argument("--jobs", "-j", type=int, default=2, help="parallel compile jobs")
    b.add_argument("--debug", action="store_true", help="build type Debug instead of Release")
    b.set_defaults(func=_main)
    c = fmu_sub.add_parser(
        "crosscheck",
        help="rewrite the FMI cross-check files (_in.csv, _ref.csv, _ref.opt) of built FMUs",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    c.add_argument(
        "--build-dir", type=Path, default=default_build_dir(), help="CMake build directory"
    )
    c.set_defaults(func=_crosscheck_main)


def _crosscheck_main(args) -> int:
    from dobcbf.fmu_crosscheck import generate

    try:
        paths = generate(Path(args.build_dir) / "fmus", force=True)
    except FileNotFoundError as exc:
        print(f"dobcbf fmu crosscheck: error: {exc}; run `dobcbf fmu build`", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


def _main(args) -> int:
    try:
        result = build(
            args.build_dir,
            args.source,
            args.jobs,
            "Debug" if args.debug else "Release",
            progress=True,
        )
    except RuntimeError as exc:
        print(f"dobcbf fmu build: error: {exc}", file=sys.stderr)
        return 1
    for path in result.fmus:
        print(path)
    return 0
