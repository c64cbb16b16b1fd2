"""Issue 17's command-line points: clear errors, the three processes end together, a summary;
and a signal ends the bridge promptly whatever its CAN server does."""

import json
import signal
import socket
import time

import pytest
from hil_harness import Proc, free_port
from test_bridge_units import _run_cli

from dobcbf.sim.hil.plant import CanServer


def test_negative_steps_are_rejected_with_a_clear_error():
    out = _run_cli("dobcbf.sim.hil.plant_cli", "--steps", "-4")
    assert out.returncode == 2
    assert "--steps" in out.stderr and "positive" in out.stderr and "'-4'" in out.stderr


def test_a_busy_can_port_names_the_address():
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(OSError, match=f"127.0.0.1:{port}"):
            CanServer("127.0.0.1", port, "busy-test")


def test_bridge_and_policy_end_when_the_plant_is_done(chain_factory):
    chain = chain_factory("quadrotor2d")
    plant = chain.plant(steps=60)
    bridge = chain.bridge()
    policy = chain.policy("pd-track")
    assert plant.wait(120) == 0, plant.output
    assert bridge.wait(30) == 0, bridge.output  # no --duration: it ends with the plant
    assert policy.wait(30) == 0, policy.output
    assert chain.json("plant")["steps"] == 60
    summary = "\n".join(bridge.lines)
    for part in (
        "dobcbf-bridge: ready: quadrotor2d",
        "offboard link",
        "(vehicle side)",
        "actuators can",
        "failsafe",
    ):
        assert part in summary, summary


@pytest.mark.parametrize(
    "server, sig",
    [("silent", signal.SIGTERM), ("silent", signal.SIGINT), ("absent", signal.SIGTERM)],
)
def test_a_signal_ends_the_bridge_while_it_reopens_the_can_bus(tmp_path, server, sig):
    """The bridge starts with no CAN server, so it keeps reopening the bus. ``silent``: then a
    listener takes the port that accepts connections and never answers (a hung or dying
    python-can-remote server); the bridge's reconnect used to wait for its answer in the loop,
    without a timeout, and neither SIGTERM nor SIGINT ended it. ``absent``: nothing listens.
    Either way the signal ends the bridge within 3 s, status 0, its summary written."""
    can_port = free_port()
    stats = tmp_path / "bridge.json"
    links = {
        "--upstream": f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
        "--plant": f"tcp:127.0.0.1:{free_port()}",
        "--can-channel": f"ws://127.0.0.1:{can_port}/",
        "--gcs": f"udpout:127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
        "--stats-file": str(stats),
    }
    args = ["dobcbf.bridge.cli", "--log-level", "WARNING"]
    for flag, value in links.items():
        args += [flag, value]
    bridge = Proc("bridge", args, tmp_path)
    listener = socket.socket()
    try:
        bridge.wait_for("dobcbf-bridge: ready")
        if server == "silent":
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind(("127.0.0.1", can_port))
            listener.listen(8)
            listener.settimeout(10.0)
            conn, _ = listener.accept()  # the bridge reconnects (every 0.5 s) ...
            conn.settimeout(10.0)
            assert conn.recv(4096).startswith(b"GET ")  # ... and waits for the upgrade's answer
            time.sleep(0.5)
        else:
            time.sleep(1.5)  # a few refused reopens
        t0 = time.monotonic()
        bridge.p.send_signal(sig)
        rc = bridge.p.wait(10)
        took = time.monotonic() - t0
        assert rc == 0 and took < 3.0, (rc, took, bridge.output)
        summary = json.loads(stats.read_text())
        assert summary["can"]["reconnects"] == 0 and summary["can"]["tx_failed"] > 0
        assert summary["counters"]["internal_errors"] == 0
    finally:
        listener.close()
        bridge.stop()
