"""Shared fixtures of the FMU tests: one CMake build per session (incremental, a few seconds when
up to date) in ``build/fmu``."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from dobcbf.fmu_build import FmuBuild, build  # noqa: E402


@pytest.fixture(scope="session")
def fmu_build() -> FmuBuild:
    return build()


@pytest.fixture(scope="session")
def c_qp(fmu_build):
    from qp_lib import CQp

    return CQp(fmu_build.qp_library)
