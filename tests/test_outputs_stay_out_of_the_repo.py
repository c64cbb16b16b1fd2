"""Tools write their outputs to the gitignored runs/ (or --out), never next to the committed
results, and their progress output stays whole lines when piped."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_verify_writes_to_runs_verify_by_default(tmp_path):
    """The issue's command, run from an empty folder with stdout and stderr piped."""
    args = "verify --model unicycle --samples 5 --steps 20".split()
    cmd = [sys.executable, "-m", "dobcbf.cli", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert written == [
        "runs",
        "runs/verify",
        "runs/verify/summary-unicycle-all-all.json",
        "runs/verify/worst-unicycle-all-all.png",
    ]
    assert "wrote runs/verify/summary-unicycle-all-all.json" in proc.stdout
    assert "\r" not in proc.stdout + proc.stderr  # no redrawn progress bar in a pipe


@pytest.mark.skipif(
    shutil.which("git") is None or not (REPO / ".git").exists(), reason="not a git checkout"
)
@pytest.mark.parametrize(
    "path", ["runs/verify/summary-unicycle-all-all.json", "runs/cosim_unicycle.png"]
)
def test_the_default_outputs_are_gitignored_in_the_checkout(path):
    proc = subprocess.run(["git", "check-ignore", "-q", path], cwd=REPO)
    assert proc.returncode == 0, f"{path} would show in git status"


def test_verify_help_names_each_default_once():
    proc = subprocess.run(
        [sys.executable, "-m", "dobcbf.cli", "verify", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())  # argparse wraps lines
    assert "(default: None)" not in text
    assert "steps per rollout (default: 400)" in text
    assert "(default: runs/verify)" in text
