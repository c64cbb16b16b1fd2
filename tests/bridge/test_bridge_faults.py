"""Fault injection against a real bridge on loopback: each fault gives the specified behaviour
and the bridge keeps running."""

import math
import time

import numpy as np
import pytest
from bridge_rig import HOVER, POLICY_IDS, RAW_STEP, Rig, unknown_frame

from dobcbf.bridge import wire
from dobcbf.bridge.dronecan_link import type_name
from dobcbf.bridge.mavlink_link import mavlink2
from dobcbf.filter import DobCbfFilter

STEP = RAW_STEP
RAW_COMMAND = "uavcan.equipment.esc.RawCommand"


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def _decoded(kind, x):
    """The state as the bridge sees it after the float32 ODOMETRY round trip."""
    msg = wire.encode_odometry(kind, x, 0)
    buf = msg.pack(mavlink2.MAVLink(None, 1, 1))
    m = mavlink2.MAVLink(None).decode(bytearray(buf))
    return wire.StateDecoder(kind).decode(m)[0]


def test_filtered_commands_match_the_reference_filter(rig):
    ref = DobCbfFilter.for_model(rig.model, recovery=False)  # as the rig's engine
    x = HOVER.copy()
    ref.reset(_decoded("quadrotor2d", x))
    rng = np.random.default_rng(1)
    for k in range(40):
        x = x + np.array([0.01, 0.008, 0.0, 0.3, 0.2, 0.0]) * (k > 0)
        u_rl = rng.uniform(0.0, 2.0, size=2)
        u_rl = rig.actuators.controls_to_input(np.float32(rig.actuators.input_to_controls(u_rl)))
        got = rig.step(x, u_rl)
        want, _ = ref.step(_decoded("quadrotor2d", x), u_rl)
        assert np.all(np.abs(got - want) <= STEP), (k, got, want)
    assert rig.counters.commands_filtered == 40
    assert rig.counters.interventions > 0


def test_stale_state_gives_the_safe_command_then_recovers():
    rig = Rig(**{"upstream.timeout": 5.0})  # only the state goes stale here
    try:
        _stale_then_recover(rig)
    finally:
        rig.close()


def _stale_then_recover(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    time.sleep(rig.cfg.state.timeout + 0.05)
    rig.send_command(np.array([1.9, 0.1]))  # an aggressive command while the state is stale
    (u,) = rig.read_raw_commands(1)
    assert np.allclose(u, rig.model.hover_thrust, atol=STEP)  # hover, not the last command
    assert rig.bridge.mode == "FAILSAFE_STALE_STATE"
    assert rig.counters.failsafe_stale_state == 1
    texts = [f.msg.text for f in rig.read_frames(rig.gcs) if f.msgid == 253]
    assert any("FAILSAFE_STALE_STATE" in t for t in texts), texts
    u = rig.step(HOVER, np.array([0.2, 0.2]))  # fresh state again: filtering resumes
    assert rig.bridge.mode == "ACTIVE"
    assert rig.counters.engine_resets == 2  # the engine restarted from the fresh state
    assert np.allclose(u, [0.2, 0.2], atol=STEP)


def test_delayed_state_within_timeout_keeps_filtering():
    rig = Rig(**{"state.timeout": 0.5, "upstream.timeout": 5.0})
    try:
        for _ in range(4):
            rig.step(HOVER, np.array([0.2, 0.2]))
            time.sleep(0.1)  # late, but within the timeout
        assert rig.counters.failsafe_stale_state == 0
        assert rig.counters.commands_filtered == 4
        rig.send_state(HOVER)
        time.sleep(0.7)  # a delay past the timeout: failsafe, without waiting for a command
        assert rig.bridge.mode == "FAILSAFE_STALE_STATE"
        assert rig.counters.failsafe_stale_state == 1
    finally:
        rig.close()


def test_state_period_and_time_scale_are_measured_from_the_stream(rig):
    """Samples dt apart in the plant's time, read 5 dt apart: the period is dt (the samples'
    own timestamps), the time scale about 5 (the read intervals over them; wall-clock jitter
    only makes the read intervals longer)."""
    assert rig.bridge.state_period() == rig.model.dt and rig.bridge.time_scale() == 1.0
    for _ in range(12):
        rig.send_state(HOVER)
        rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
        time.sleep(5 * rig.model.dt)
    assert rig.bridge.state_period() == pytest.approx(rig.model.dt, rel=1e-9)
    assert 4.5 <= rig.bridge.time_scale() <= 10.0


def test_silent_upstream_gives_periodic_safe_commands(rig):
    rig.step(HOVER, np.array([1.5, 1.5]))
    t0 = time.monotonic()
    # keep the state fresh but stop commanding: the bridge must keep the ESCs fed on its own
    while time.monotonic() - t0 < rig.cfg.upstream.timeout + 0.2:
        rig.send_state(HOVER)
        time.sleep(0.01)
    assert rig.bridge.mode == "FAILSAFE_UPSTREAM_SILENT"
    assert rig.counters.failsafe_upstream_silent == 1
    raw = _raw_inputs(rig)  # (NodeStatus and ArmingStatus share the bus)
    assert len(raw) >= 5
    assert np.allclose(raw[-1], rig.model.hover_thrust, atol=0.02)  # hover (through the filter)
    assert all(np.all(np.isfinite(u)) for u in raw)


@pytest.mark.parametrize(
    "controls",
    [[math.nan, 0.5], [math.inf, 0.5], [0.5, -math.inf], [1.5, 0.2], [0.2, -0.01]],
    ids=["nan", "inf", "-inf", "above", "below"],
)
def test_invalid_command_rejected_counted_and_safe_command_sent(rig, controls):
    rig.step(HOVER, np.array([0.2, 0.2]))
    rig.send_state(HOVER)
    rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
    rig.send_command(controls=controls + [0.0] * 14)
    (u,) = rig.read_raw_commands(1)
    assert rig.counters.rejected_invalid == 1
    assert np.allclose(u, rig.model.hover_thrust, atol=0.02)


def _raw_inputs(rig):
    return [
        rig.actuators.raw_to_input(list(t.payload.cmd))
        for t in rig.drain_can()
        if t.payload._type.full_name == "uavcan.equipment.esc.RawCommand"
    ]


def test_command_from_a_non_allowlisted_id_is_ignored(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    intruder = rig.new_policy(ids=(99, 1))
    rig.send_state(HOVER)
    rig.send_command(np.array([1.9, 1.9]), link=intruder)
    time.sleep(0.1)
    assert rig.counters.rejected_not_allowlisted == 1
    assert rig.counters.commands_rx == 1  # only the allowlisted one
    assert not any(np.allclose(u, 1.9, atol=0.01) for u in _raw_inputs(rig))
    intruder.close()


def test_malformed_and_bad_crc_frames_are_dropped_and_counted(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    good = bytearray(rig.command_frame(np.array([0.3, 0.3])))
    bad_crc = bytearray(good)
    bad_crc[12] ^= 0xFF  # a payload byte: the CRC no longer matches
    truncated = bytes(good[:15])
    for junk in (bytes(bad_crc), b"\x00\x01\x02garbage" * 5, truncated, bytes([0xFD]) * 3):
        rig.policy.send_raw(junk)
    time.sleep(0.1)
    up = rig.bridge.links["upstream"].counters
    assert up.bad_crc >= 1
    assert rig.counters.commands_rx == 1  # none of those reached the filter
    assert rig.thread.is_alive()
    u = rig.step(HOVER, np.array([0.3, 0.3]))  # and the next good command is served
    assert np.allclose(u, 0.3, atol=STEP)


def test_unknown_message_ids_are_forwarded_byte_exact(rig):
    frame = unknown_frame(42424, bytes(range(20)))
    rig.policy.send_raw(frame)
    at_plant = rig.read_frames(rig.plant)
    at_gcs = rig.read_frames(rig.gcs)
    assert frame in [f.raw for f in at_plant]
    assert frame in [f.raw for f in at_gcs]
    back = rig.read_frames(rig.policy, 0.1)
    assert frame not in [f.raw for f in back]  # never back out of the link it came in on


def test_known_messages_forwarded_unchanged_by_routing_rules(rig):
    # the plant (1, 1) introduces itself, then the GCS sends it a targeted COMMAND_LONG (on the
    # offboard link (1, 1) is the bridge itself, which answers it: test_bridge_px4)
    rig.plant.send(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    rig.wait_until(lambda: (1, 1) in rig.bridge.router._seen)
    rig.wait_until(lambda: rig.gcs.transport.connected, poll=rig.gcs.read)
    msg = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    raw = rig.gcs.pack(msg)
    rig.gcs.send_raw(raw)
    assert raw in [f.raw for f in rig.read_frames(rig.plant)]
    assert raw not in [f.raw for f in rig.read_frames(rig.client)]  # only where (1,1) is
    # a command addressed to an unknown system goes nowhere
    lost = rig.policy.pack(
        mavlink2.MAVLink_command_long_message(77, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    )
    rig.policy.send_raw(lost)
    assert lost not in [f.raw for f in rig.read_frames(rig.plant)]
    assert rig.counters.not_routed >= 1


def test_actuator_commands_from_other_links_never_bypass_the_filter(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    rig.wait_until(lambda: rig.gcs.transport.connected, poll=rig.gcs.read)  # heard the bridge
    full = mavlink2.MAVLink_hil_actuator_controls_message(0, [1.0] * 16, 0, 0)
    rig.gcs.send(full)  # from the ground-station link
    rig.plant.send(full)  # from the simulator link
    rig.wait_until(lambda: rig.counters.blocked_bypass >= 2)
    time.sleep(0.05)
    assert not any(np.allclose(u, 2.0, atol=0.01) for u in _raw_inputs(rig))
    hac = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
    assert not any(f.msgid == hac for f in rig.read_frames(rig.plant, 0.1))
    assert not any(f.msgid == hac for f in rig.read_frames(rig.policy, 0.1))


def test_policy_restart_is_served_without_restarting_the_bridge(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    rig.policy.close()
    rig.policy = rig.new_policy()  # a new process: a new source port
    u = rig.step(HOVER, np.array([0.25, 0.25]))
    assert np.allclose(u, 0.25, atol=STEP)
    rig.send_state(HOVER)
    odo = [f for f in rig.read_frames(rig.policy) if f.msgid == mavlink2.MAVLINK_MSG_ID_ODOMETRY]
    assert odo, "state not relayed to the restarted policy"
    assert (odo[-1].src_system, odo[-1].src_component) == (1, 1)  # the vehicle's ids kept


def test_plant_link_drop_reconnects(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    tr = rig.plant.transport
    tr._close_client()  # the simulator side drops the TCP connection
    rig.wait_until(lambda: tr.accepts >= 2, poll=tr.poll)
    u = rig.step(HOVER, np.array([0.3, 0.3]))
    assert np.allclose(u, 0.3, atol=STEP)
    assert rig.bridge.links["plant"].transport.connects >= 2


def test_heartbeat_telemetry_and_node_status(rig):
    rig.step(HOVER, np.array([0.2, 0.2]))
    frames = rig.read_frames(rig.gcs, 1.3)
    hb = [f for f in frames if f.msgid == 0 and (f.src_system, f.src_component) == (1, 191)]
    assert hb and hb[0].msg.type == mavlink2.MAV_TYPE_QUADROTOR  # a vehicle, as PX4 is
    assert hb[-1].msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED  # commanding: armed
    names = {f.msg.name for f in frames if f.msgid == mavlink2.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT}
    assert {"h_min", "slack", "solve_us", "interv"} <= names
    dv = [f for f in frames if f.msgid == mavlink2.MAVLINK_MSG_ID_DEBUG_VECT]
    assert dv and dv[0].msg.name == "d_hat"
    kinds = {t.payload._type.full_name for t in rig.drain_can()}
    assert "uavcan.protocol.NodeStatus" in kinds or rig.bridge.can.counters.tx_frames > 0


def test_infeasible_qp_is_flagged_and_output_stays_in_bounds(rig):
    # far outside the keep-in circle, tilted and flying outward: no thrust can satisfy the row
    x = np.array([0.5, 0.8, -0.6, 4.0, 3.0, -5.0])
    u = rig.step(x, np.array([1.0, 1.0]))
    for _ in range(3):
        u = rig.step(x, np.array([1.0, 1.0]))
    assert rig.counters.infeasible >= 1
    assert np.all(np.isfinite(u)) and np.all(u >= 0) and np.all(u <= 2.0)
    texts = [f.msg.text for f in rig.read_frames(rig.gcs) if f.msgid == 253]
    assert any("infeasible" in t for t in texts), texts


def test_mavlink_downstream_keeps_policy_ids():
    r = Rig(downstream="mavlink")
    try:
        r.send_state(HOVER)
        r.wait_until(lambda: r.bridge.x_time_usec == r.t_usec)
        r.send_command(np.array([0.4, 0.4]))
        out = [
            f
            for f in r.read_frames(r.plant)
            if f.msgid == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
        ]
        assert out, "no HIL_ACTUATOR_CONTROLS reached the simulator"
        f = out[0]
        assert (f.src_system, f.src_component) == POLICY_IDS
        assert np.allclose(r.actuators.controls_to_input(f.msg.controls), 0.4, atol=1e-6)
    finally:
        r.close()


def test_hil_state_quaternion_is_a_state_source_too(rig):
    x = np.array([0.1, 0.6, 0.05, 0.2, -0.1, 0.3])
    rig.t_usec += 10_000
    rig.plant.send(wire.encode_hil_state_quaternion("quadrotor2d", x, rig.t_usec))
    rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
    assert np.allclose(rig.bridge.x[:2], x[:2], atol=0.02)  # 1e-7 deg and mm on the wire
    assert abs(rig.bridge.x[2] - x[2]) < 1e-6
    rig.send_command(np.array([0.3, 0.3]))
    (u,) = rig.read_raw_commands(1)
    assert np.all(np.isfinite(u))
    assert rig.counters.commands_filtered == 1


def test_unicycle_commands_go_out_as_differential_wheel_speeds():
    r = Rig(model="unicycle")
    try:
        x = np.array([2.7, 0.0, 0.0])  # clear of every obstacle, heading away from them
        r.send_state(x)
        r.wait_until(lambda: r.bridge.x_time_usec == r.t_usec)
        r.can.receive(10_000)
        r.send_command(np.array([0.5, 0.8]))  # far from the obstacles: passes unchanged
        raw = []

        def raw_commands() -> list:
            frames = r.can.receive()
            raw.extend(t.payload.cmd for t in frames if type_name(t) == RAW_COMMAND)
            return raw

        r.wait_until(raw_commands)
        left, right = list(raw[0])
        assert right > left  # turning left: the right wheel runs faster
        assert np.allclose(r.actuators.raw_to_input([left, right]), [0.5, 0.8], atol=2e-3)
    finally:
        r.close()


def test_a_lost_write_is_retried_for_the_same_state_sample():
    """A command that could not be written does not use up its state sample: in lockstep the
    plant would otherwise wait for it forever."""
    rig = Rig(**{"state.timeout": 5.0, "upstream.timeout": 0.3})
    try:
        rig.step(HOVER, np.array([0.2, 0.2]))
        rig.send_state(HOVER)
        rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
        rig.bridge.can._drop(ConnectionError("test: bus unplugged"))  # down for retry_period
        rig.send_command(np.array([0.3, 0.3]))
        rig.wait_until(lambda: rig.counters.write_failures >= 1)
        rig.can.receive(10_000)
        (u,) = rig.read_raw_commands(1, timeout=3.0)  # the failsafe writes once the bus is back
        assert np.all(np.isfinite(u))
        assert rig.bridge.mode == "FAILSAFE_UPSTREAM_SILENT"
    finally:
        rig.close()


# ------------------------------------------------------------------ scheduled release
L = 0.015  # engine.latency for these rigs (dt 0.01): the window [L - 0.01, L + 0.005]
SCHEDULED = {"engine.latency": L, "engine.release_jitter": 0.005, "engine.release_lead": 0.01}


def _timed_write(rig, command=None) -> float:
    """Wall seconds from just before a new state sample is sent to its RawCommand read (the
    bridge read the sample after the start, so a write at read + L takes at least L)."""
    rig.can.receive(10_000)  # forget what was written before
    t0 = time.monotonic()
    rig.send_state(HOVER)
    if command is not None:
        rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
        rig.send_command(command)
    rig.read_raw_commands(1)
    return time.monotonic() - t0


def test_a_scheduled_release_writes_at_the_samples_read_plus_the_latency():
    rig = Rig(**SCHEDULED)
    try:
        b = rig.bridge
        assert b.latency == pytest.approx((0.005, 0.02)) and b.release_delay == L
        # the first exchange: what the engine assumes the actuators hold (motors off) at once,
        # then the certified command L after that write
        t0 = time.monotonic()
        rig.send_state(HOVER)
        rig.wait_until(lambda: b.x_time_usec == rig.t_usec)
        rig.send_command(np.array([1.0, 1.0]))
        off, u = rig.read_raw_commands(2)
        assert time.monotonic() - t0 >= L
        assert np.allclose(off, 0.0, atol=RAW_STEP) and np.all(u > 0.1)
        for _ in range(2):
            assert _timed_write(rig, np.array([1.0, 1.0])) >= L
        # a sample whose command does not come: the policy's last one, stepped through the
        # filter after command_wait, still goes out at read + L
        assert _timed_write(rig) >= L
        c = rig.counters  # (under load a command may come after command_wait: then reused too)
        assert c.commands_reused >= 1 and c.commands_filtered + c.commands_reused == 4
        n = b.n_sample_latency
        assert n == 4 and b.sample_latencies[:n].min() >= L  # never before read + L
        stats = b.latency_stats()
        assert stats["release"] == "scheduled" and stats["release_delay_s"] == L
        assert stats["window_s"] == pytest.approx([0.005, 0.02])
    finally:
        rig.close()


def test_a_write_later_than_the_windows_top_is_an_overrun():
    rig = Rig(**SCHEDULED, **{"engine.command_wait": "off", "state.timeout": 1.0})
    try:
        rig.send_state(HOVER)  # the first exchange: motors off at once, the command L later
        rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
        rig.send_command(np.array([1.0, 1.0]))
        rig.read_raw_commands(2)
        overruns = rig.counters.latency_overruns  # 0 unless this machine stalled the loop
        rig.send_state(HOVER)
        rig.wait_until(lambda: rig.bridge.x_time_usec == rig.t_usec)
        time.sleep(0.2)  # the command comes 0.2 s after its sample: past read + L + jitter
        rig.send_command(np.array([1.0, 1.0]))
        rig.read_raw_commands(1)  # written as soon as it was computed, late
        assert rig.counters.latency_overruns == overruns + 1
        assert rig.counters.commands_written == 3
        # vehicle seconds (the rig's read intervals make the measured time scale a few)
        assert rig.bridge.sample_latencies[1] > 0.02
    finally:
        rig.close()


@pytest.mark.parametrize(
    "overrides, window",
    [
        ({"engine.latency": L, "engine.release": "immediate", "engine.latency_min": 0.005}, 0.005),
        ({"engine.latency": 0.0}, 0.0),  # window 0: the ideal loop, released at once
    ],
    ids=["immediate", "latency-0"],
)
def test_an_immediate_release_writes_as_soon_as_computed(overrides, window):
    rig = Rig(**overrides)
    try:
        b = rig.bridge
        top = overrides["engine.latency"]
        assert b.latency == pytest.approx((window, top)) and b.release_delay == 0.0
        assert not b.supervisor.scheduled
        for _ in range(3):
            rig.step(HOVER, np.array([1.0, 1.0]))
            assert b.supervisor.pending_releases == 0  # nothing waits
        stats = b.latency_stats()
        assert stats["release"] == "immediate" and stats["window_s"] == pytest.approx([window, top])
        assert rig.counters.commands_written == 3
    finally:
        rig.close()
