"""Start and stop the plant / bridge / policy processes of the software-HIL tests on loopback.

Every test picks free ports, waits for the processes' "ready" line instead of sleeping, and
stops what it started (SIGTERM, then SIGKILL) even when it fails.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A child process whose stderr is collected in the background."""

    def __init__(self, name: str, args: list[str], cwd: Path):
        self.name = name
        self.args = args
        self.lines: list[str] = []
        self.p = subprocess.Popen(
            [sys.executable, "-m", *args],
            cwd=cwd,
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, text: str, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return
            if self.p.poll() is not None:
                time.sleep(0.2)
                raise AssertionError(f"{self.name} exited ({self.p.returncode}):\n{self.output}")
            time.sleep(0.05)
        raise AssertionError(f"{self.name}: no {text!r} within {timeout} s:\n{self.output}")

    def wait(self, timeout: float = 60.0) -> int:
        try:
            rc = self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(
                f"{self.name} did not finish in {timeout} s:\n{self.output}"
            ) from None
        self._reader.join(2)
        return rc

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self) -> int | None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self._reader.join(2)
        return self.p.returncode


class Chain:
    """Ports and command lines of one plant + bridge + policy set-up."""

    def __init__(self, tmp: Path, model: str):
        self.tmp = tmp
        self.model = model
        self.sim_port = free_port()
        self.can_port = free_port()
        self.up_port = free_port(socket.SOCK_DGRAM)  # the bridge's vehicle port (PX4: 14580)
        self.client_port = free_port(socket.SOCK_DGRAM)  # the policy listens here (14540)
        self.gcs_port = free_port(socket.SOCK_DGRAM)
        self.channel = f"hil-{self.sim_port}"
        self.procs: list[Proc] = []

    def start(self, name: str, args: list[str]) -> Proc:
        p = Proc(name, args, self.tmp)
        self.procs.append(p)
        return p

    def plant(self, *extra: str, steps: int | None = None, can: str = "server") -> Proc:
        args = [
            "dobcbf.sim.hil.plant_cli",
            *("--model", self.model),
            "--lockstep",
            *("--mavlink", f"tcpin:127.0.0.1:{self.sim_port}"),
            *("--can", can),
            *("--can-server", f"127.0.0.1:{self.can_port}"),
            *("--can-channel", self.channel),
            *("--csv", str(self.tmp / "plant.csv")),
            *("--summary-file", str(self.tmp / "plant.json")),
            *("--log-level", "WARNING"),
        ]
        if steps is not None:
            args += ["--steps", str(steps)]
        p = self.start("plant", args + list(extra))
        p.wait_for("dobcbf-plant: ready")
        return p

    def bridge(self, *extra: str, downstream: str = "can", latency: str | None = "0") -> Proc:
        """``latency``: engine.latency (default 0: a lockstep plant applies each command at its
        step's start, the ideal loop); None keeps the bridge's default ("auto")."""
        args = [
            "dobcbf.bridge.cli",
            *("--model", self.model),
            *("--upstream", f"udpout:127.0.0.1:{self.client_port}"),
            *("--upstream-bind", f"127.0.0.1:{self.up_port}"),
            *("--plant", f"tcp:127.0.0.1:{self.sim_port}"),
            *("--downstream", downstream),
            *("--can-channel", f"ws://127.0.0.1:{self.can_port}/"),
            *("--gcs", f"udpout:127.0.0.1:{self.gcs_port}"),
            *("--stats-file", str(self.tmp / "bridge.json")),
            *("--log-level", "WARNING"),
            # generous timeouts: a loaded CI machine must not trip a failsafe mid-run (the
            # failsafes themselves are tested with their defaults in test_bridge_faults.py)
            *("--state-timeout", "1.0", "--upstream-timeout", "1.0"),
        ]
        if latency is not None:
            args += ["--set", f"engine.latency={latency}"]
        p = self.start("bridge", args + list(extra))
        p.wait_for("dobcbf-bridge: ready")
        return p

    def policy(self, controller: str, *extra: str, direct: bool = False) -> Proc:
        target = (
            f"tcp:127.0.0.1:{self.sim_port}" if direct else f"udpin:127.0.0.1:{self.client_port}"
        )
        args = [
            "dobcbf.sim.hil.policy_cli",
            *("--model", self.model),
            *("--controller", controller),
            "--lockstep",
            *("--connect", target),
            *("--log-level", "WARNING"),
            *("--summary-file", str(self.tmp / "policy.json")),
        ]
        return self.start("policy", args + list(extra))

    def json(self, name: str) -> dict:
        return json.loads((self.tmp / f"{name}.json").read_text())

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            p.stop()
