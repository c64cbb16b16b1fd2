"""The demo's claims hold: every DOB-CBF row it prints as safe is safe, the others violate."""

import subprocess
import sys

from dobcbf.demo import run_demo


def test_demo_contrast():
    lines = []
    res = run_demo(episodes=2, seed=1, out=lines.append)
    assert res[(0, "dob-cbf")] == 0 and res[(0, "none")] == 2
    assert res[(1, "dob-cbf")] == 0 and res[(1, "dob-cbf nominal")] == 2
    assert res[(2, "dob-cbf robust")] == 0 and res[(2, "dob-cbf paper")] == 2
    assert len(lines) == 3 + 9


def test_cli_rejects_bad_episodes():
    proc = subprocess.run(
        [sys.executable, "-m", "dobcbf.cli", "demo", "--episodes", "0"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "--episodes must be >= 1" in proc.stderr
