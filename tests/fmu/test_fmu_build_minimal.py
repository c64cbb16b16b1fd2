"""``dobcbf fmu build`` needs CMake, a C compiler and fmpy only: run with the rest of the
package's dependencies made unimportable, it still builds every product."""

from __future__ import annotations

import subprocess
import sys

# Everything the package depends on beyond fmpy (and numpy, which fmpy itself needs).
ABSENT = (
    "piqp",
    "torch",
    "sklearn",
    "gymnasium",
    "stable_baselines3",
    "matplotlib",
    "scipy",
    "tqdm",
    "pymavlink",
    "can",
    "dronecan",
    "ray",
    "tensorboard",
)

RUNNER = """
import importlib.abc, sys
absent = set(sys.argv[1].split(","))
class Absent(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in absent:
            raise ModuleNotFoundError(f"No module named {name!r}")
sys.meta_path.insert(0, Absent())
from dobcbf.cli import main
code = main(sys.argv[2:])
assert not absent & set(m.split(".")[0] for m in sys.modules), "imported an absent module"
sys.exit(code)
"""


def test_fmu_build_runs_with_only_fmpy_installed(fmu_build):
    # The session's build directory is up to date, so this is a quick incremental build.
    cmd = [sys.executable, "-c", RUNNER, ",".join(ABSENT), "fmu", "build"]
    cmd += ["--build-dir", str(fmu_build.build_dir)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    printed = proc.stdout.split()
    assert [str(p) for p in fmu_build.fmus] == printed
    assert fmu_build.core_library.is_file()
