"""Closed-loop co-simulation in fmpy, only FMUs in the loop: an adversarial policy -> the filter
FMU -> the plant FMU keeps h >= 0 over the whole run; without the filter the plant leaves the
safe set. Runs the example script's co-simulation master (examples/cosim_fmu.py)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "cosim_fmu.py"


@pytest.fixture(scope="module")
def cosim():
    spec = importlib.util.spec_from_file_location("cosim_fmu", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("system", ["quadrotor2d", "unicycle"])
def test_filter_fmu_keeps_the_plant_fmu_safe(cosim, fmu_build, system, fmi_version):
    setup = cosim.systems()[system]
    with_filter = cosim.cosimulate(setup, True, fmi_version, fmu_build.build_dir)
    without = cosim.cosimulate(setup, False, fmi_version, fmu_build.build_dir)
    assert np.all(np.isfinite(with_filter["x"]))
    assert with_filter["h"].min() >= 0.0, with_filter["h"].min()
    assert with_filter["intervened"].any()
    assert without["h"].min() < -0.1, without["h"].min()


def test_example_saves_the_plot(cosim, fmu_build, tmp_path, capsys):
    out = tmp_path / "quadrotor.png"
    assert (
        cosim.main(
            ["--system", "quadrotor", "--build-dir", str(fmu_build.build_dir), "--out", str(out)]
        )
        == 0
    )
    assert out.stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "with filter FMU: min h +" in printed and "LEFT THE SAFE SET" in printed


def test_plot_goes_to_runs_and_says_why_the_unicycle_stands_still(
    cosim, fmu_build, tmp_path, monkeypatch, capsys
):
    """Without --out the plot lands in runs/ (gitignored), not the working folder; --model takes
    the CLI's names."""
    monkeypatch.chdir(tmp_path)
    assert cosim.main(["--model", "unicycle", "--build-dir", str(fmu_build.build_dir)]) == 0
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == [
        "runs",
        "runs/cosim_unicycle.png",
    ]
    assert "plot saved to runs/cosim_unicycle.png" in capsys.readouterr().out
    setup = cosim.systems()["unicycle"]
    text = cosim.caption(setup, cosim.cosimulate(setup, True, 3, fmu_build.build_dir))
    assert "hardly moves" in text and "119 of 120 commands" in text and "slip" in text


def test_missing_fmus_give_the_build_command_not_a_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--model", "quadrotor2d", "--build-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"run `dobcbf fmu build --build-dir {tmp_path}` first" in proc.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written
