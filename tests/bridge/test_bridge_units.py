"""Config validation, wire mappings, routing rules and transports, each on its own."""

import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import dronecan
import numpy as np
import pytest
from can_remote.websocket import get_accept_key
from dronecan.transport import Transfer

from dobcbf.bridge import wire
from dobcbf.bridge.can_bus import CLOSE_WAIT, IO_TIMEOUT, open_remote
from dobcbf.bridge.config import load_config, parse_override, release_window, to_toml
from dobcbf.bridge.dronecan_link import DroneCanLink, type_name
from dobcbf.bridge.failsafe import SafeCommand
from dobcbf.bridge.mavlink_link import Frame, mavlink2
from dobcbf.bridge.routing import Router
from dobcbf.bridge.transport import open_transport, parse_address
from dobcbf.models import Quadrotor2D, Unicycle

# ------------------------------------------------------------------------------------ config


def test_defaults_follow_px4_ports():
    cfg = load_config()
    # towards the offboard client the bridge is the vehicle: binds 14580, sends to 14540
    assert cfg.upstream.address == "udpout:127.0.0.1:14540"
    assert cfg.upstream.bind == "127.0.0.1:14580"
    assert cfg.downstream.mavlink == "tcp:127.0.0.1:4560"
    assert cfg.downstream.can_channel == "ws://127.0.0.1:54701/"
    assert cfg.telemetry.address == "udpout:127.0.0.1:14550"


def test_file_then_overrides(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text('model = "unicycle"\n[upstream]\ntimeout = 0.5\nallowlist = [[1, 2], [3, 4]]\n')
    cfg = load_config(str(p), {"upstream.timeout": 0.7})
    assert cfg.model == "unicycle"
    assert cfg.upstream.timeout == 0.7
    assert cfg.upstream.allowlist == [[1, 2], [3, 4]]
    again = tmp_path / "again.toml"
    again.write_text(to_toml(cfg))  # the logged effective config is itself a valid config
    assert load_config(str(again)).to_dict() == cfg.to_dict()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"model": "tricycle"}, "model: 'tricycle'"),
        ({"upstream.address": "udpin:127.0.0.1"}, "upstream.address"),
        ({"upstream.address": "carrier-pigeon:1.2.3.4:5"}, "unknown scheme"),
        ({"downstream.mavlink": "tcp:127.0.0.1:99999"}, "outside 1..65535"),
        ({"upstream.timeout": -1.0}, "upstream.timeout"),
        ({"state.timeout": "soon"}, "state.timeout: expected a number"),
        ({"bridge.system_id": 0}, "bridge.system_id"),
        ({"upstream.allowlist": [[1]]}, "upstream.allowlist"),
        ({"downstream.kind": "carrier"}, "downstream.kind"),
        ({"downstream.node_id": 200}, "downstream.node_id"),
        ({"engine.kind": "fmu"}, "engine.fmu_path"),
        ({"engine.config": "fancy"}, "engine.config"),
        ({"bridge.realtime_priority": 120}, "bridge.realtime_priority"),
        ({"failsafe.safe_command": "panic"}, "failsafe.safe_command"),
        ({"failsafe.safe_command": [0.1, math.nan]}, "finite"),
        ({"signing.key_file": "/nonexistent/key"}, "signing.key_file"),
        ({"upstream.bogus": 1}, "unknown key upstream.bogus"),
        ({"nosuch.key": 1}, "unknown section [nosuch]"),
        ({"params.writable": ["NO_SUCH"]}, "params.writable: unknown parameter 'NO_SUCH'"),
        ({"params.writable": ["SYSID"]}, "params.writable: SYSID cannot be changed"),
        ({"params.writable": ["R_ALPHA_ROT"]}, "R_ALPHA_ROT is a filter parameter"),
        ({"params.writable": ["DOB_A"]}, "DOB_A is a filter parameter"),
        ({"engine.release": "later"}, "engine.release: 'later'"),
        ({"engine.release_jitter": -0.001}, "engine.release_jitter"),
        ({"engine.release_lead": "some"}, "engine.release_lead"),
        ({"engine.latency_min": 0.005}, "engine.latency_min = 0.005 s applies to"),
    ],
)
def test_bad_config_names_the_key(overrides, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_config(None, overrides)


def _engine(**kw):
    return load_config(None, {f"engine.{k}": v for k, v in kw.items()}).engine


def test_the_scheduled_release_certifies_the_window_around_its_latency():
    """[L - release_lead, L + release_jitter]: by default 0.1 L below and 0.2 L above."""
    dt = 0.01
    assert release_window(_engine(), 0.01, dt, False) == pytest.approx((0.009, 0.012))
    e = _engine(release_jitter=0.004, release_lead=0.0)
    assert release_window(e, 0.015, dt, False) == pytest.approx((0.015, 0.019))
    # the derived L follows the state rate up to 2 dt: its window is clipped to [0, 2 dt]
    assert release_window(_engine(), 0.02, dt, True) == pytest.approx((0.018, 0.02))
    assert release_window(_engine(release_lead=0.05), 0.01, dt, True)[0] == 0.0


@pytest.mark.parametrize(
    "kw, latency, message",
    [
        ({}, 0.02, "engine.release_jitter: the certified window's top"),  # 0.024 > 2 dt
        ({"release_jitter": 0.011}, 0.01, "engine.release_jitter: .* 0.021 s, exceeds 2 dt"),
        ({"release_jitter": 0.0}, 0.025, "engine.latency: the certified window's top"),
        ({"release_lead": 0.011}, 0.01, "engine.release_lead: 0.011 s exceeds engine.latency"),
    ],
)
def test_a_release_window_outside_0_to_2_dt_names_the_key(kw, latency, message):
    with pytest.raises(ValueError, match=message):
        release_window(_engine(**kw), latency, 0.01, False)


def test_bad_toml_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("model = \n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(str(p))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_config(str(tmp_path / "missing.toml"))


def test_parse_override_values():
    assert parse_override("upstream.timeout=0.5") == ("upstream.timeout", 0.5)
    assert parse_override("failsafe.safe_command=[0.1, 0.2]") == (
        "failsafe.safe_command",
        [0.1, 0.2],
    )
    assert parse_override("model=unicycle") == ("model", "unicycle")
    with pytest.raises(ValueError, match="SECTION.KEY=VALUE"):
        parse_override("nonsense")


def _run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
    )


def test_cli_help_lists_every_address_and_bad_flag_is_an_error():
    out = _run_cli("dobcbf.bridge.cli", "--help").stdout
    for flag in ("--upstream", "--plant", "--can-channel", "--gcs", "--signing-key", "--allow"):
        assert flag in out
    bad = _run_cli("dobcbf.bridge.cli", "--upstream", "udp:nowhere", "--print-config")
    assert bad.returncode == 2
    assert "upstream.address" in bad.stderr and "Traceback" not in bad.stderr
    for module in ("dobcbf.sim.hil.plant_cli", "dobcbf.sim.hil.policy_cli"):
        helped = _run_cli(module, "--help")
        assert helped.returncode == 0 and "127.0.0.1" in helped.stdout


# -------------------------------------------------------------------------------------- wire


def _roundtrip(kind, x, message="odometry"):
    mav = mavlink2.MAVLink(None, 1, 1)
    if message == "odometry":
        msg = wire.encode_odometry(kind, x, 1234)
    else:
        msg = wire.encode_hil_state_quaternion(kind, x, 1234)
    decoded = mavlink2.MAVLink(None).decode(bytearray(msg.pack(mav)))
    return wire.StateDecoder(kind).decode(decoded)


def test_quadrotor_state_roundtrip_through_ned():
    x = np.array([0.3, 0.7, -0.2, 1.1, -0.4, 2.0])
    got, t = _roundtrip("quadrotor2d", x)
    assert t == 1234
    assert np.allclose(got, x, atol=1e-6)  # float32 on the wire
    got, _ = _roundtrip("quadrotor2d", x, "hil_state_quaternion")
    assert np.allclose(got[:2], x[:2], atol=0.02) and np.allclose(got[3:5], x[3:5], atol=0.01)


def test_unicycle_heading_stays_continuous_across_the_wrap():
    dec = wire.StateDecoder("unicycle")
    mav = mavlink2.MAVLink(None, 1, 1)
    headings = np.linspace(2.5, 9.0, 30)  # more than a full turn
    out = []
    for th in headings:
        raw = wire.encode_odometry("unicycle", [1.0, -2.0, th], 0).pack(mav)
        out.append(dec.decode(mavlink2.MAVLink(None).decode(bytearray(raw)))[0][2])
    assert np.allclose(out, headings, atol=1e-5)


def test_odometry_in_another_frame_is_refused():
    msg = wire.encode_odometry("quadrotor2d", np.zeros(6), 0)
    msg.child_frame_id = mavlink2.MAV_FRAME_BODY_FRD
    with pytest.raises(ValueError, match="child_frame_id"):
        wire.StateDecoder("quadrotor2d").decode(msg)


@pytest.mark.parametrize("kind, channel", [("quadrotor2d", 0), ("quadrotor2d", 5), ("unicycle", 1)])
def test_a_state_with_a_non_finite_value_is_refused(kind, channel):
    """NaN / inf where the model reads its state: refused, naming the message (the unicycle's
    unknown velocity is NaN on the wire and not part of its state, so that passes)."""
    x = np.array([0.3, 0.7, -0.2, 1.1, -0.4, 2.0])[: 6 if kind == "quadrotor2d" else 3]
    dec = wire.StateDecoder(kind)
    assert np.all(np.isfinite(dec.decode(wire.encode_odometry(kind, x, 0))[0]))
    x[channel] = math.inf
    with pytest.raises(ValueError, match="ODOMETRY holds non-finite values for the model state"):
        dec.decode(wire.encode_odometry(kind, x, 0))
    msg = wire.encode_odometry(kind, np.zeros_like(x), 0)
    msg.q = [math.nan, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="non-finite attitude quaternion"):
        dec.decode(msg)


def test_actuator_maps_follow_px4_ranges():
    quad = wire.ActuatorMap(Quadrotor2D())
    assert np.allclose(quad.controls_to_input([0.0, 1.0]), [0.0, 2.0])
    uni = wire.ActuatorMap(Unicycle())
    assert np.allclose(uni.controls_to_input([-1.0, 1.0]), [-1.5, 1.5])
    assert np.allclose(uni.controls_to_input([0.0, 0.0]), [0.0, 0.0])
    for amap, u in ((quad, [0.3, 1.7]), (uni, [0.8, -1.2])):
        assert np.allclose(amap.controls_to_input(amap.input_to_controls(u)[:2]), u)
        raw = amap.input_to_raw(u)
        assert all(-8192 <= r <= 8191 for r in raw)
        assert np.allclose(amap.raw_to_input(raw), u, atol=2e-3)
    with pytest.raises(ValueError, match=r"controls\[0\] is nan"):
        quad.controls_to_input([math.nan, 0.1])
    with pytest.raises(ValueError, match=r"controls\[1\] = 1.5 outside \[0, 1\]"):
        quad.controls_to_input([0.1, 1.5])


@pytest.mark.parametrize("quadratic, idle", [(1.0, 0.05), (0.0, 0.0), (0.4, 0.1)])
def test_per_command_conversions_equal_the_array_formulas(quadratic, idle):
    """The bridge converts each command in plain floats; the results are the array formulas'
    (ThrustCurve.throttle, np.clip, np.rint half to even) to the last bit and the last count."""
    rng = np.random.default_rng(7)
    curve = wire.ThrustCurve(quadratic, idle)
    for amap in (wire.ActuatorMap(Quadrotor2D(), thrust_curve=curve), wire.ActuatorMap(Unicycle())):
        lo, hi = amap.control_range
        for _ in range(2000):
            u = rng.uniform(amap.u_min - 0.5, amap.u_max + 0.5)  # past the box too: clipped
            if amap.kind == "quadrotor2d":
                scaled = curve.throttle(u / amap.u_max)
            else:
                half = 0.5 * amap.wheel_track
                scaled = np.array([u[0] - u[1] * half, u[0] + u[1] * half]) / amap.max_wheel_speed
            expected = np.rint(np.clip(scaled, -1.0, 1.0) * 8191).astype(int).tolist()
            assert amap.input_to_raw(u) == expected
            c = rng.uniform(lo, hi, amap.m)
            ref = amap.u_min + (c - lo) / (hi - lo) * (amap.u_max - amap.u_min)
            assert np.array_equal(amap.controls_to_input(list(c)), ref)
        f = np.append(rng.uniform(-0.2, 1.2, 500), [math.inf, -math.inf])
        assert [curve.throttle_of(v) for v in f] == curve.throttle(f).tolist()
    quad = wire.ActuatorMap(Quadrotor2D())
    with pytest.raises(ValueError, match=r"controls\[1\] = -1.5 outside \[-1, 1\]"):
        quad.target_controls_to_input(0, [0.0, -1.5])
    assert np.array_equal(quad.target_controls_to_input(0, [-1.0, 1.0]), [0.0, 2.0])


def test_unicycle_wheels_are_differential_drive():
    uni = wire.ActuatorMap(Unicycle(), wheel_track=0.4)
    left, right = uni.input_to_raw([0.0, 1.0])  # turning on the spot: opposite wheels
    assert left == -right and right > 0
    left, right = uni.input_to_raw([1.0, 0.0])  # straight: equal wheels
    assert left == right > 0


def test_raw_command_frames_are_dronecans_own():
    """The bridge encodes RawCommand itself: every frame (CAN id, payload, tail byte with the
    transfer id wrapping at 32) equals what dronecan's encoder gives, for 1 to 6 channels (5 and
    6 are multi-frame: dronecan's path), and decodes back to the values on a second node."""
    channel = f"rawcmd-{os.getpid()}"
    tx = DroneCanLink(lambda: can.Bus(interface="virtual", channel=channel), node_id=10)
    rx = DroneCanLink(lambda: can.Bus(interface="virtual", channel=channel), node_id=20)
    spy = can.Bus(interface="virtual", channel=channel)
    rng = np.random.default_rng(3)
    try:
        for k in range(70):
            n = 1 + k % 6
            cmd = [int(c) for c in rng.integers(-8192, 8192, n)]
            cmd[0] = (-8192, 8191, 0, -1)[k % 4] if k < 8 else cmd[0]  # the extremes and 0
            assert tx.send_raw_command(cmd)
            expected = Transfer(
                transfer_id=k % 32,
                source_node_id=10,
                transfer_priority=8,
                payload=dronecan.uavcan.equipment.esc.RawCommand(cmd=cmd),
            ).to_frames()
            for f in expected:
                got = spy.recv(1.0)
                assert (got.arbitration_id, bytes(got.data)) == (f.message_id, bytes(f.bytes))
            (t,) = rx.receive()
            assert type_name(t) == "uavcan.equipment.esc.RawCommand"
            assert list(t.payload.cmd) == cmd
        with pytest.raises(ValueError, match="RawCommand value 8192 outside"):
            tx.send_raw_command([0, 8192])
    finally:
        for bus in (tx, rx):
            bus.close()
        spy.shutdown()


def test_safe_command_modes():
    quad = Quadrotor2D()
    hold = SafeCommand(quad, "default")
    x = np.array([0.2, 0.4, 0.1, 0.0, 0.0, 0.5])
    hold.engage(x)
    u = hold(0.0, x)
    assert u[0] != u[1]  # counters the rotation, unlike a constant thrust
    assert np.allclose(hold(0.0, None), quad.hover_thrust)  # no state: constant hover
    assert np.allclose(SafeCommand(Unicycle(), "default")(0.0, np.zeros(3)), 0.0)
    assert np.allclose(SafeCommand(quad, [0.1, 0.1])(0.0, x), 0.1)
    with pytest.raises(ValueError, match="outside the input box"):
        SafeCommand(quad, [3.0, 0.1])


# ----------------------------------------------------------------------------------- routing


def _frame(link, src, msg):
    return Frame(b"", msg, msg.get_msgId(), src[0], src[1], False, link, 0.0)


def test_routing_rules():
    r = Router(1, 191, ["upstream", "plant", "gcs"])
    hb = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
    r.learn(_frame("plant", (1, 1), hb))
    r.learn(_frame("gcs", (255, 190), hb))
    broadcast = _frame("upstream", (245, 190), hb)
    assert r.destinations(broadcast) == ["plant", "gcs"]  # all but the way it came in
    to_plant = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert r.destinations(_frame("upstream", (245, 190), to_plant)) == ["plant"]
    to_me = mavlink2.MAVLink_command_long_message(1, 191, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert r.destinations(_frame("upstream", (245, 190), to_me)) == []
    to_system = mavlink2.MAVLink_command_long_message(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert r.destinations(_frame("upstream", (245, 190), to_system)) == ["plant"]
    unknown = mavlink2.MAVLink_command_long_message(9, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert r.destinations(_frame("upstream", (245, 190), unknown)) == []
    back = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert r.destinations(_frame("plant", (1, 1), back)) == []  # never back out of its link


# -------------------------------------------------------------------------------- transports


def test_address_parsing():
    a = parse_address("udpin:127.0.0.1:14540")
    assert (a.scheme, a.host, a.port) == ("udpin", "127.0.0.1", 14540)
    for bad in ("udpin:127.0.0.1", "udpin::1", "udpin:h:x", "ftp:h:1"):
        with pytest.raises(ValueError):
            parse_address(bad)


def _port(kind=socket.SOCK_STREAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pump(tr, until, timeout=2.0):
    out = []
    end = time.monotonic() + timeout
    while time.monotonic() < end and not until(out):
        tr.poll()
        out += tr.recv()
        time.sleep(0.002)
    return out


def test_udp_server_answers_every_accepted_peer_only():
    port = _port(socket.SOCK_DGRAM)
    server = open_transport(f"udpin:127.0.0.1:{port}")
    a = open_transport(f"udpout:127.0.0.1:{port}")
    b = open_transport(f"udpout:127.0.0.1:{port}")
    c = open_transport(f"udpout:127.0.0.1:{port}")
    assert not server.connected
    a.send(b"from a")
    b.send(b"from b")
    c.send(b"from c")
    got = []
    end = time.monotonic() + 2.0
    while len(got) < 3 and time.monotonic() < end:
        got += server.recv_from()
        time.sleep(0.002)
    assert sorted(d for d, _ in got) == [b"from a", b"from b", b"from c"]
    assert not server.connected  # hearing a datagram does not make its sender a recipient
    for data, peer in got:
        if data != b"from c":  # the owner vouches for a and b (valid frames), not for c
            server.accept_peer(peer)
    assert server.send(b"to all")
    assert _pump(a, bool) == [b"to all"] and _pump(b, bool) == [b"to all"]
    assert _pump(c, bool, timeout=0.2) == []
    for t in (server, a, b, c):
        t.close()


def test_tcp_client_reconnects_after_the_server_restarts():
    port = _port()
    client = open_transport(f"tcp:127.0.0.1:{port}")  # nobody listening yet: no exception
    assert not client.connected and not client.send(b"x")
    server = open_transport(f"tcpin:127.0.0.1:{port}")
    _pump(client, lambda _o: client.connected)
    _pump(server, lambda _o: server.connected)
    assert client.send(b"hello")
    assert b"".join(_pump(server, lambda o: b"".join(o) == b"hello")) == b"hello"
    server.close()
    _pump(client, lambda _o: not client.connected)
    server = open_transport(f"tcpin:127.0.0.1:{port}")
    _pump(client, lambda _o: client.connected, timeout=3.0)
    assert client.connected and client.connects == 2
    client.close()
    server.close()


def _websocket_server_that_never_closes(listener: socket.socket, held: list) -> None:
    """Answer one python-can-remote client's upgrade and bus request, then read nothing more:
    a server whose handler hung (it never answers the client's CLOSE)."""
    conn, _ = listener.accept()
    held.append(conn)
    request = b""
    while b"\r\n\r\n" not in request:
        request += conn.recv(4096)
    key = next(
        line.split(b":", 1)[1].strip().decode()
        for line in request.split(b"\r\n")
        if line.lower().startswith(b"sec-websocket-key:")
    )
    conn.sendall(
        b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        + f"Sec-WebSocket-Accept: {get_accept_key(key)}\r\n".encode()
        + b"Sec-WebSocket-Protocol: can.binary+json.v1\r\n\r\n"
    )
    conn.recv(4096)  # the bus request (sent after the upgrade, so not in the HTTP read-ahead)
    text = b'{"type": "bus_response", "payload": {"channel_info": "hung"}}'
    conn.sendall(bytes([0x81, len(text)]) + text)  # one unmasked text frame (server to client)


def test_remote_bus_shutdown_is_bounded_when_the_server_never_closes():
    """python-can-remote's own shutdown reads until the server closes, for ever when it never
    does; the bridge's remote bus gives the close handshake CLOSE_WAIT, then closes."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    held: list = []
    server = threading.Thread(target=_websocket_server_that_never_closes, args=(listener, held))
    server.start()
    bus = open_remote(f"ws://127.0.0.1:{listener.getsockname()[1]}/")
    server.join(5)
    done = threading.Event()
    closer = threading.Thread(target=lambda: (bus.shutdown(), done.set()), daemon=True)
    t0 = time.monotonic()
    closer.start()
    closer.join(5)
    took = time.monotonic() - t0
    try:
        assert done.is_set(), "shutdown still waiting for the server after 5 s"
        assert CLOSE_WAIT - 0.05 <= took < CLOSE_WAIT + IO_TIMEOUT + 1.0, took
        assert bus._is_shutdown and bus.socket.fileno() == -1
    finally:
        for s in (*held, listener):
            s.close()


# ---------------------------------------------------------------------------------- examples


EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("bridge_*.toml"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_configs_load(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "signing.key").write_text("00" * 32)  # the signed example names a key file
    cfg = load_config(str(path))
    assert cfg.model in ("quadrotor2d", "unicycle")


def test_there_are_example_configs():
    assert len(EXAMPLES) >= 3
