"""The bridge as a PX4-ecosystem component: port roles, microservices, routing policy, floods."""

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from bridge_rig import HOVER, RAW_STEP, Rig, free_port, unknown_frame

from dobcbf import parameters
from dobcbf.bridge.mavlink_link import mavlink2
from dobcbf.bridge.params import PARAMS, table_params
from dobcbf.bridge.services import SENSOR_FILTER, SENSOR_STATE

M = mavlink2


@pytest.fixture
def rig():
    r = Rig(**{"upstream.timeout": 5.0, "state.timeout": 5.0})
    yield r
    r.close()


def _of(frames, msgid):
    return [f for f in frames if f.msgid == msgid]


# ---------------------------------------------------------------------------- port roles
def test_bridge_is_the_vehicle_towards_the_offboard_client(rig):
    """Like PX4 SITL's onboard link: the bridge streams to the client's port (14540) from its own
    bound port (14580) before it has heard anything, and serves the client's replies."""
    frames = rig.read_frames(rig.client, 1.2)
    # there it is the vehicle's autopilot, component 1 (MAVSDK talks to no other), and the one
    # HEARTBEAT of system 1 (the plant's is not forwarded)
    hb = [f for f in _of(frames, 0) if f.src_system == 1]
    assert hb and {(f.src_component, f.msg.type) for f in hb} == {(1, M.MAV_TYPE_QUADROTOR)}
    assert rig.client.transport.connected  # it now knows where the vehicle is
    rig.plant.send(M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))  # the plant's own
    rig.step(HOVER, np.array([0.2, 0.2]))
    frames = rig.read_frames(rig.client, 0.3)
    odo = _of(frames, M.MAVLINK_MSG_ID_ODOMETRY)
    assert odo and {(f.src_system, f.src_component) for f in odo} == {(1, 1)}
    assert all(f.msg.autopilot != 12 for f in _of(frames, 0))  # no plant heartbeat relayed
    # ... and it answers commands for component 1 itself (ARM: as PX4 does, state is fresh)
    arm = M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    rig.client.send(arm)
    acks = _of(rig.read_frames(rig.client, 0.3), M.MAVLINK_MSG_ID_COMMAND_ACK)
    assert [(a.src_component, a.msg.result) for a in acks] == [(1, M.MAV_RESULT_ACCEPTED)]
    rig.send_state(HOVER)
    rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
    rig.can.receive(10_000)
    rig.send_command(np.array([0.3, 0.3]), link=rig.client)  # answered from 14540 to 14580
    (u,) = rig.read_raw_commands(1)
    assert np.allclose(u, 0.3, atol=RAW_STEP)


def test_the_old_direction_is_a_config_option():
    port = free_port(__import__("socket").SOCK_DGRAM)
    r = Rig(**{"upstream.address": f"udpin:127.0.0.1:{port}"})
    try:
        r.up_port = port
        r.policy.close()
        r.policy = r.new_policy()  # the client sends to the bridge's listening port
        u = r.step(HOVER, np.array([0.25, 0.25]))
        assert np.allclose(u, 0.25, atol=RAW_STEP)
    finally:
        r.close()


# ------------------------------------------------------------------------- commands
def _gcs_request(rig, msg):
    rig.wait_until(lambda: rig.gcs.transport.connected, poll=rig.gcs.read)
    rig.gcs.send(msg)
    return rig.read_frames(rig.gcs, 0.4)


def test_every_command_gets_an_ack(rig):
    req = M.MAVLink_command_long_message(
        1, 191, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
    )
    frames = _gcs_request(rig, req)
    acks = _of(frames, M.MAVLINK_MSG_ID_COMMAND_ACK)
    assert acks and acks[0].msg.result == M.MAV_RESULT_ACCEPTED
    assert (acks[0].msg.target_system, acks[0].msg.target_component) == (255, 190)
    av = _of(frames, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert av and av[0].msg.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    takeoff = M.MAVLink_command_long_message(1, 191, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 5)
    acks = _of(_gcs_request(rig, takeoff), M.MAVLINK_MSG_ID_COMMAND_ACK)
    assert [a.msg.result for a in acks] == [M.MAV_RESULT_UNSUPPORTED]
    as_int = M.MAVLink_command_int_message(
        1, 191, 0, M.MAV_CMD_DO_SET_MODE, 0, 0, 1, 0, 0, 0, 0, 0, 0
    )
    acks = _of(_gcs_request(rig, as_int), M.MAVLINK_MSG_ID_COMMAND_ACK)
    assert [(a.msg.command, a.msg.result) for a in acks] == [
        (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_UNSUPPORTED)
    ]
    caps = M.MAVLink_command_long_message(
        1, 0, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0
    )  # component 0: every component of the system, the bridge included
    frames = _gcs_request(rig, caps)
    assert _of(frames, M.MAVLINK_MSG_ID_COMMAND_ACK)[0].msg.result == M.MAV_RESULT_ACCEPTED
    assert _of(frames, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)


def test_set_message_interval_and_vehicle_telemetry(rig):
    x = np.array([0.1, 0.6, 2.5, 0.2, -0.1, 0.3])
    rig.send_state(x)
    rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
    req = M.MAVLink_command_long_message(
        1, 191, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 20_000, 0, 0, 0, 0, 0
    )
    acks = _of(_gcs_request(rig, req), M.MAVLINK_MSG_ID_COMMAND_ACK)
    assert acks[0].msg.result == M.MAV_RESULT_ACCEPTED
    frames = rig.read_frames(rig.gcs, 1.1)
    att = _of(frames, M.MAVLINK_MSG_ID_ATTITUDE)
    assert len(att) >= 30  # 50 Hz now (10 Hz by default)
    assert att[-1].msg.pitch == pytest.approx(2.5, abs=1e-5)  # past 90 deg, not folded
    lpn = _of(frames, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert lpn and lpn[-1].msg.z == pytest.approx(-0.6, abs=1e-5)
    ss = _of(frames, M.MAVLINK_MSG_ID_SYS_STATUS)
    assert ss and ss[-1].msg.onboard_control_sensors_present & SENSOR_FILTER
    assert ss[-1].msg.onboard_control_sensors_health & SENSOR_STATE  # the state is fresh
    assert _of(rig.read_frames(rig.client, 0.3), M.MAVLINK_MSG_ID_ATTITUDE)  # MAVSDK gets it too


# ----------------------------------------------------------------------- parameters
def _param_values(frames):
    return {f.msg.param_id: f.msg.param_value for f in _of(frames, M.MAVLINK_MSG_ID_PARAM_VALUE)}


def test_parameter_protocol_with_a_config_decided_writable_set():
    r = Rig(**{"params.writable": ["TELEM_RATE", "UP_TIMEOUT"]})
    try:
        values = _param_values(_gcs_request(r, M.MAVLink_param_request_list_message(1, 191)))
        assert set(values) == {p.name for p in table_params(r.model)}
        assert values["STATE_TIMEOUT"] == pytest.approx(0.1)
        one = _param_values(
            _gcs_request(r, M.MAVLink_param_request_read_message(1, 191, b"UP_TIMEOUT", -1))
        )
        assert one == {"UP_TIMEOUT": pytest.approx(0.25)}
        ok = M.MAVLink_param_set_message(1, 191, b"UP_TIMEOUT", 0.4, M.MAV_PARAM_TYPE_REAL32)
        assert _param_values(_gcs_request(r, ok)) == {"UP_TIMEOUT": pytest.approx(0.4)}
        assert r.cfg.upstream.timeout == pytest.approx(0.4)  # in force
        ro = M.MAVLink_param_set_message(1, 191, b"STATE_TIMEOUT", 5.0, M.MAV_PARAM_TYPE_REAL32)
        frames = _gcs_request(r, ro)
        assert _param_values(frames) == {"STATE_TIMEOUT": pytest.approx(0.1)}  # unchanged
        texts = [f.msg.text for f in _of(frames, M.MAVLINK_MSG_ID_STATUSTEXT)]
        assert any("read-only" in t for t in texts), texts
        bad = M.MAVLink_param_set_message(1, 191, b"TELEM_RATE", -3.0, M.MAV_PARAM_TYPE_REAL32)
        assert _param_values(_gcs_request(r, bad)) == {"TELEM_RATE": pytest.approx(10.0)}
    finally:
        r.close()


def test_a_param_set_whose_certificate_cannot_be_built_is_refused_and_the_bridge_runs_on():
    """ENG_LATENCY within its table range (0-1 s) but past what the filter certifies (2 dt):
    refused with the filter's reason and the old value back in force, with no internal error;
    a valid value is then applied (a new engine)."""
    r = Rig(**{"params.writable": ["ENG_LATENCY"]})
    try:
        before = r.cfg.engine.latency
        engine = r.bridge.engine
        bad = M.MAVLink_param_set_message(1, 191, b"ENG_LATENCY", 0.5, M.MAV_PARAM_TYPE_REAL32)
        frames = _gcs_request(r, bad)
        texts = [f.msg.text for f in _of(frames, M.MAVLINK_MSG_ID_STATUSTEXT)]
        assert any("PARAM_SET refused" in t for t in texts), texts
        assert r.cfg.engine.latency == before  # the engine rebuilt with it, not the refused one
        assert r.bridge.counters.internal_errors == 0
        ok = M.MAVLink_param_set_message(1, 191, b"ENG_LATENCY", 0.01, M.MAV_PARAM_TYPE_REAL32)
        assert _param_values(_gcs_request(r, ok)) == {"ENG_LATENCY": pytest.approx(0.01)}
        assert r.bridge.engine is not engine  # a new certificate for the new latency
    finally:
        r.close()


FILTER_FMU = {"quadrotor2d": "DobCbfQuadrotor2D", "unicycle": "DobCbfUnicycle"}


@pytest.mark.parametrize("model", ["quadrotor2d", "unicycle"])
def test_every_described_filter_parameter_is_listed_with_the_reference_value(model):
    """The filter's parameters come from the one description (dobcbf/fmu_variables.csv): each
    row with a MAVLink id is in the PARAM_VALUE list, after the bridge's own, with the value
    the Python reference gives it (the engine runs its defaults here)."""
    fmu = FILTER_FMU[model]
    described = [v for v in parameters.INTERFACES[fmu].variables if v.mavlink]
    assert len(described) >= 4
    r = Rig(model=model, **{"engine.options": {}})
    try:
        frames = _gcs_request(r, M.MAVLink_param_request_list_message(1, 191))
    finally:
        r.close()
    pv = [f.msg for f in _of(frames, M.MAVLINK_MSG_ID_PARAM_VALUE)]
    names = [p.name for p in PARAMS] + [v.mavlink for v in described]
    assert sorted(m.param_index for m in pv) == list(range(len(names)))
    assert {m.param_count for m in pv} == {len(names)}
    by_index = {m.param_index: m for m in pv}
    assert [by_index[i].param_id for i in range(len(names))] == names
    values = {m.param_id: m.param_value for m in pv}
    for v in described:
        ref = np.float32(parameters.default(fmu, v.name))
        assert values[v.mavlink] == ref, (v.mavlink, values[v.mavlink], ref)


def test_filter_parameters_are_the_running_engines():
    """Read from the engine that runs: engine.options change what the table answers."""
    r = Rig(**{"engine.options": {"alpha_rot": 120.0, "recovery": False}})
    try:
        values = _param_values(_gcs_request(r, M.MAVLink_param_request_list_message(1, 191)))
    finally:
        r.close()
    assert values["R_ALPHA_ROT"] == 120.0 and values["R_RECOVERY"] == 0.0
    assert values["R_TILT_MAX"] == np.float32(
        parameters.default("DobCbfQuadrotor2D", "robust.tilt_max")
    )


def test_a_param_set_on_a_filter_parameter_is_refused_as_read_only(rig):
    alpha = parameters.default("DobCbfQuadrotor2D", "robust.alpha_rot")
    ro = M.MAVLink_param_set_message(1, 191, b"R_ALPHA_ROT", 99.0, M.MAV_PARAM_TYPE_REAL32)
    frames = _gcs_request(rig, ro)
    assert _param_values(frames) == {"R_ALPHA_ROT": np.float32(alpha)}  # unchanged
    texts = [f.msg.text for f in _of(frames, M.MAVLINK_MSG_ID_STATUSTEXT)]
    assert any("R_ALPHA_ROT is read-only" in t for t in texts), texts
    assert rig.bridge.engine.filter.reference.params.alpha_rot == alpha  # the engine's too
    # the bridge's DroneCAN node serves the same table, the filter's parameters read-only
    node = {p.name: p for p in rig.bridge.can.services.params}
    assert list(node) == [p.name for p in table_params(rig.model)]
    assert node["R_ALPHA_ROT"].set is None and node["R_ALPHA_ROT"].get() == alpha


# --------------------------------------------------------- SET_ACTUATOR_CONTROL_TARGET
def test_set_actuator_control_target_is_filtered_like_hil_actuator_controls(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    rig.send_state(HOVER)
    rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
    rig.can.receive(10_000)
    # MAVSDK offboard.set_actuator_control: group 0, [-1, 1] per motor -> thrust 0.6 N of 2 N
    msg = M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [-0.4, -0.4] + [0.0] * 6)
    rig.policy.send(msg)
    (u,) = rig.read_raw_commands(1)
    assert np.allclose(u, 0.6, atol=RAW_STEP)
    assert rig.counters.commands_filtered == 2 and rig.counters.blocked_bypass == 0
    rig.wait_until(lambda: rig.gcs.transport.connected, poll=rig.gcs.read)
    rig.gcs.send(msg)  # not from the allowlisted client: never reaches the actuators
    rig.wait_until(lambda: rig.counters.blocked_bypass == 1)


# ----------------------------------------------------------------------- routing policy
def test_default_routing_forwards_nothing_from_unknown_sources(rig):
    stranger = rig.new_policy(ids=(99, 1))
    hb = stranger.pack(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    unk = unknown_frame(42424, b"\x01\x02\x03", src=(99, 1))
    stranger.send_raw(hb)
    stranger.send_raw(unk)
    at_plant = [f.raw for f in rig.read_frames(rig.plant, 0.3)]
    assert hb not in at_plant and unk not in at_plant
    assert rig.counters.dropped_untrusted == 2
    gcs_hb = rig.gcs.pack(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # 255: trusted
    rig.wait_until(lambda: rig.gcs.transport.connected, poll=rig.gcs.read)
    rig.gcs.send_raw(gcs_hb)
    assert gcs_hb in [f.raw for f in rig.read_frames(rig.plant, 0.3)]
    stranger.close()


_FLOODER = textwrap.dedent(
    """
    import socket, sys, time
    from dobcbf.bridge.mavlink_link import mavlink2 as M
    port, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    mav = M.MAVLink(None, 99, 1)
    frames = [M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav) for _ in range(256)]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic(); n = 0
    while time.monotonic() - t0 < seconds:
        for _ in range(50):
            s.sendto(frames[n % 256], ("127.0.0.1", port)); n += 1
        time.sleep(max(0.0, t0 + n / rate - time.monotonic()))
    print(n / (time.monotonic() - t0))
    """
)


def test_a_flood_from_a_foreign_sysid_does_not_starve_the_policy(rig):
    rate, seconds = 5000.0, 4.0
    flood = subprocess.Popen(
        [sys.executable, "-c", _FLOODER, str(rig.up_port), str(rate), str(seconds)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(0.3)
        fwd0, filt0 = rig.counters.forwarded, rig.counters.commands_filtered
        sent, t0 = 0, time.monotonic()
        t_next = t0
        while time.monotonic() - t0 < seconds - 0.8:  # the policy at the model's rate
            rig.send_state(HOVER)
            rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec, timeout=1.0)
            rig.send_command(np.array([0.2, 0.2]))
            sent += 1
            t_next += rig.model.dt
            time.sleep(max(0.0, t_next - time.monotonic()))
        time.sleep(0.1)
        elapsed = time.monotonic() - t0
        filtered = rig.counters.commands_filtered - filt0
        forwarded = rig.counters.forwarded - fwd0
    finally:
        flood_rate = float(flood.communicate(timeout=30)[0] or 0)
    print(
        f"flood {flood_rate:.0f} msg/s; policy {sent / elapsed:.1f} cmd/s sent, "
        f"{filtered / elapsed:.1f} filtered ({filtered / sent:.1%}); forwarded {forwarded}; "
        f"rate-limited {rig.bridge.admission.dropped}"
    )
    assert flood_rate > 0.8 * rate
    assert filtered >= 0.95 * sent
    assert sent >= 0.8 * (seconds - 0.8) / rig.model.dt  # the test itself kept the rate
    assert forwarded <= 5  # the flood's frames go nowhere
    assert rig.bridge.admission.dropped > 0.9 * rate * (seconds - 1)
