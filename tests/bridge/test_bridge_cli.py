"""Issue 17's command-line points: clear errors, the three processes end together, a summary."""

import socket

import pytest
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
    for part in ("dobcbf-bridge: ready: quadrotor2d", "offboard link", "(vehicle side)",
                 "actuators can", "failsafe"):  # fmt: skip
        assert part in summary, summary
