"""DroneCAN as an ESC bus expects it, checked with a stock ``dronecan.make_node`` node.

Plant, bridge and policy run as processes on loopback; the test's node joins the bridge's bus
(python-can-remote, through :mod:`dobcbf.bridge.can_bus`, which supplies the
``flush_tx_buffer`` dronecan's driver calls), asks both nodes for GetNodeInfo and parameters, and
listens to RawCommand, ArmingStatus and NodeStatus.
"""

import csv
import math
import time

import dronecan
import numpy as np
import pytest
from hil_harness import Chain

from dobcbf.bridge import can_bus, wire
from dobcbf.bridge.dronecan_link import RAW_COMMAND_MAX

BRIDGE_NODE, PLANT_NODE, TEST_NODE = 10, 20, 100
U_MAX, IDLE = 2.0, 0.05  # the quadrotor's rotor thrust limit, N; the default idle throttle


def test_thrust_curve_is_a_throttle_with_idle():
    c = wire.ThrustCurve()
    assert c.throttle(0.0) == pytest.approx(IDLE)  # zero thrust: idle, the motors spin
    assert c.throttle(1.0) == pytest.approx(1.0)
    f = np.linspace(0, 1, 101)
    assert np.allclose(c.thrust(c.throttle(f)), f, atol=1e-12)
    assert np.allclose(c.thrust(0.05 + 0.95 * np.sqrt(f)), f)  # thrust ~ throttle^2 above idle
    assert c.thrust(0.02) == 0.0  # below idle: no thrust
    lin = wire.ThrustCurve(quadratic=0.0, idle=0.0)
    assert np.allclose(lin.throttle(f), f)
    mix = wire.ThrustCurve(quadratic=0.5, idle=0.1)
    assert np.allclose(mix.thrust(mix.throttle(f)), f, atol=1e-12)
    # hover (0.132 N of 2 N per rotor) was 542/8191 = 6.6 % with a linear map; now a throttle
    model = wire.build_model("quadrotor2d")
    (raw, _) = wire.ActuatorMap(model).input_to_raw([model.hover_thrust] * 2)
    assert 0.25 < raw / RAW_COMMAND_MAX < 0.35, raw
    with pytest.raises(ValueError, match="idle throttle"):
        wire.ThrustCurve(idle=0.6)
    with pytest.raises(ValueError, match="quadratic"):
        wire.ThrustCurve(quadratic=1.5)


def test_bad_thrust_curve_config_names_the_key():
    from dobcbf.bridge.config import load_config

    with pytest.raises(ValueError, match="downstream.idle_throttle"):
        load_config(None, {"downstream.idle_throttle": 0.7})
    with pytest.raises(ValueError, match="downstream.thrust_quadratic"):
        load_config(None, {"downstream.thrust_quadratic": -0.1})


def test_remote_bus_supplies_flush_tx_buffer():
    """Why a stock dronecan node needs dobcbf-remote: python-can-remote's bus inherits
    python-can's flush_tx_buffer, which raises; dronecan's driver calls it after every frame."""
    from can_remote.client import RemoteBus as Stock

    with pytest.raises(NotImplementedError):
        Stock.flush_tx_buffer(None)
    assert can_bus.RemoteBus.flush_tx_buffer(None) is None
    can_bus.register()
    import can.interfaces

    assert can.interfaces.BACKENDS[can_bus.INTERFACE] == ("dobcbf.bridge.can_bus", "RemoteBus")


def _getset(name="", index=0, value=None):
    req = dronecan.uavcan.protocol.param.GetSet.Request(index=index, name=name)
    if value is not None:
        req.value = dronecan.uavcan.protocol.param.Value(real_value=value)
    return req


def _value(v) -> float:
    field = dronecan.get_active_union_field(v)
    return math.nan if field == "empty" else float(getattr(v, field))


@pytest.mark.slow
def test_stock_dronecan_node_on_the_bridge_bus(tmp_path):
    chain = Chain(tmp_path, "quadrotor2d")
    node = None
    try:
        chain.plant()
        bridge = chain.bridge("--set", "params.writable=['TELEM_RATE']")
        policy = chain.policy("pd-track")
        policy.wait_for("dobcbf-policy: ready")  # (its start-up takes seconds on a loaded box)
        can_bus.register()  # python-can interface "dobcbf-remote" (also an entry point)
        node = dronecan.make_node(
            f"ws://127.0.0.1:{chain.can_port}/",
            bustype=can_bus.INTERFACE,
            bitrate=1000000,
            node_id=TEST_NODE,
        )
        status: dict[int, list[float]] = {BRIDGE_NODE: [], PLANT_NODE: []}
        raw: list[list[int]] = []
        arming: list[int] = []

        def on_status(e):
            status.setdefault(e.transfer.source_node_id, []).append(time.monotonic())

        node.add_handler(dronecan.uavcan.protocol.NodeStatus, on_status)
        node.add_handler(
            dronecan.uavcan.equipment.esc.RawCommand, lambda e: raw.append(list(e.message.cmd))
        )
        node.add_handler(
            dronecan.uavcan.equipment.safety.ArmingStatus,
            lambda e: arming.append(int(e.message.status)),
        )
        answers: dict[tuple, object] = {}

        def ask(key, payload, dest):
            node.request(payload, dest, lambda e: answers.__setitem__(key, e), timeout=3.0)

        for dest in (BRIDGE_NODE, PLANT_NODE):
            ask(("info", dest), dronecan.uavcan.protocol.GetNodeInfo.Request(), dest)
            ask(("index0", dest), _getset(index=0), dest)
            ask(("idle", dest), _getset(name="THR_IDLE"), dest)
            ask(("nosuch", dest), _getset(name="NO_SUCH_PARAM"), dest)
        ask(("set_ro", BRIDGE_NODE), _getset(name="UP_TIMEOUT", value=3.0), BRIDGE_NODE)
        ask(("set_rw", BRIDGE_NODE), _getset(name="TELEM_RATE", value=20.0), BRIDGE_NODE)
        ask(("set_ro", PLANT_NODE), _getset(name="THR_IDLE", value=0.2), PLANT_NODE)
        ask(("set_rw", PLANT_NODE), _getset(name="CMD_TIMEOUT", value=0.8), PLANT_NODE)
        t0 = time.monotonic()
        while not raw and time.monotonic() - t0 < 60.0:  # the first filtered command
            node.spin(0.05)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 5.0:  # NodeStatus gaps over a few seconds
            node.spin(0.05)
        window = time.monotonic() - t0
        assert bridge.alive(), bridge.output
    finally:
        if node is not None:
            node.close()
        chain.stop_all()

    # every request answered (none timed out: a callback with None)
    missing = [k for k, v in answers.items() if v is None]
    assert len(answers) == 12 and not missing, (missing, sorted(answers))
    for dest, name in ((BRIDGE_NODE, "org.dobcbf.bridge"), (PLANT_NODE, "org.dobcbf.plant")):
        info = answers[("info", dest)].response
        assert info.name.decode() == name
        assert info.software_version.major == 0 and info.software_version.minor == 1
        assert answers[("index0", dest)].response.name.decode()  # index 0 exists
        idle = answers[("idle", dest)].response
        assert idle.name.decode() == "THR_IDLE" and _value(idle.value) == pytest.approx(IDLE)
        assert answers[("nosuch", dest)].response.name.decode() == ""  # no such parameter
    # read-only: answered with the unchanged value; writable: the new one
    # (the harness runs the bridge with --upstream-timeout 1.0)
    assert _value(answers[("set_ro", BRIDGE_NODE)].response.value) == pytest.approx(1.0)
    assert _value(answers[("set_ro", PLANT_NODE)].response.value) == pytest.approx(IDLE)
    assert _value(answers[("set_rw", BRIDGE_NODE)].response.value) == pytest.approx(20.0)
    assert _value(answers[("set_rw", PLANT_NODE)].response.value) == pytest.approx(0.8)

    # NodeStatus from both nodes, strictly at most 1 s apart as the test's node heard them
    for nid, times in status.items():
        if nid not in (BRIDGE_NODE, PLANT_NODE):
            continue
        gaps = np.diff(times)
        assert len(times) >= 0.8 * window / 0.5, (nid, len(times), window)
        assert gaps.max() <= 1.0, (nid, gaps.max())
        print(f"node {nid}: {len(times)} NodeStatus in {window:.1f} s, max gap {gaps.max():.3f} s")

    # RawCommand is a throttle: the plant applied exactly what the curve decodes from it
    assert len(raw) >= 20, len(raw)
    r = np.asarray(raw, float) / RAW_COMMAND_MAX
    assert r.min() >= IDLE - 1e-3  # armed: never below idle
    assert 0.2 < np.median(r) < 0.45  # near hover: about 29 % throttle, not 6.6 %
    s = np.clip((r - IDLE) / (1 - IDLE), 0, 1)
    decoded = U_MAX * s * s  # thrust ~ throttle^2 above idle, computed here independently
    with open(chain.tmp / "plant.csv") as fh:
        applied = {
            (round(float(row["u_1"]), 6), round(float(row["u_2"]), 6))
            for row in csv.DictReader(fh)
            if int(row["step"]) > 0
        }
    seen = [(round(a, 6), round(b, 6)) for a, b in decoded]
    share = np.mean([pair in applied for pair in seen])
    assert share >= 0.95, (share, seen[:5], sorted(applied)[:5])
    print(f"{len(raw)} RawCommands, median throttle {np.median(r):.3f}, {share:.1%} applied")
    assert arming and arming[-1] == 255  # the bridge says armed while it commands
    plant = chain.json("plant")
    assert plant["counters"]["arming_status_rx"] > 0 and plant["counters"]["esc_armed"] == 1
    assert plant["counters"]["can_commands"] > 0
    stats = chain.json("bridge")
    assert stats["can"]["service_requests"] >= 6
