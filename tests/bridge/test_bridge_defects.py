"""Regression tests for the four defects of issue 15, each asserting the specified behaviour."""

import socket
import struct
import time

import numpy as np
import pytest
from bridge_rig import HOVER, Rig

from dobcbf.bridge import wire
from dobcbf.bridge.mavlink_link import mavlink2

KEY = bytes(range(32))


def _through_the_wire(dec, kind, x, message):
    mav = mavlink2.MAVLink(None, 1, 1)
    if message == "odometry":
        msg = wire.encode_odometry(kind, x, 0)
    else:
        msg = wire.encode_hil_state_quaternion(kind, x, 0)
    return dec.decode(mavlink2.MAVLink(None).decode(bytearray(msg.pack(mav))))[0]


# ------------------------------------------------------------- (1) pitch past +-90 deg
@pytest.mark.parametrize("message", ["odometry", "hil_state_quaternion"])
def test_pitch_decodes_in_full_and_stays_continuous_when_inverted(message):
    dec = wire.StateDecoder("quadrotor2d")
    for theta in (2.0, 3.0, -2.0, -3.0):  # an asin folds these to 1.142, 0.142, ...
        dec.reset()
        x = np.array([0.1, 0.5, theta, 0.0, 0.0, 0.0])
        assert _through_the_wire(dec, "quadrotor2d", x, message)[2] == pytest.approx(theta, 1e-5)
    dec.reset()
    pitches = np.linspace(-0.5, 13.0, 80)  # two full flips, through +-90 and +-180 deg
    out = [
        _through_the_wire(dec, "quadrotor2d", [0.0, 0.5, th, 0.0, 0.0, 1.0], message)[2]
        for th in pitches
    ]
    assert np.allclose(out, pitches, atol=1e-5)


# --------------------------------------------- (2) a forged frame must not lock signing out
def _forged(frame: bytes) -> bytes:
    """The frame with its signature timestamp at 2^48-1 and a garbage signature (the link id and
    source ids kept: the same stream as the real policy). The CRC does not cover the signature."""
    assert frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED
    body, link_id = frame[:-13], frame[-13]
    return body + bytes([link_id]) + struct.pack("<Q", 2**48 - 1)[:6] + b"\xa5" * 6


def test_one_forged_frame_does_not_lock_the_signed_policy_out(tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text(KEY.hex())
    r = Rig(key=KEY, key_file=str(key_file), **{"upstream.timeout": 5.0})
    try:
        r.step(HOVER, np.array([0.2, 0.2]))
        r.policy.send_raw(_forged(r.command_frame(np.array([1.9, 1.9]))))
        r.wait_until(lambda: r.bridge.links["upstream"].counters.bad_signature >= 1)
        for _ in range(5):  # the real policy keeps being served
            u = r.step(HOVER, np.array([0.3, 0.3]))
            assert np.allclose(u, 0.3, atol=1e-3)
        assert r.counters.commands_filtered == 6
        assert r.bridge.links["upstream"].counters.bad_signature == 1
    finally:
        r.close()


def test_a_replayed_signed_frame_is_still_refused(tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text(KEY.hex())
    r = Rig(key=KEY, key_file=str(key_file), **{"upstream.timeout": 5.0})
    try:
        r.send_state(HOVER)
        r.wait_until(lambda: r.bridge.x_time_usec == r.t_usec)
        frame = r.command_frame(np.array([0.2, 0.2]))
        r.policy.send_raw(frame)
        r.wait_until(lambda: r.counters.commands_rx == 1)
        r.policy.send_raw(frame)  # the same timestamp again: a replay
        r.wait_until(lambda: r.bridge.links["upstream"].counters.bad_signature == 1)
        assert r.counters.commands_rx == 1
    finally:
        r.close()


# ------------------------------------------- (3) garbage must not subscribe anyone to state
def _state_datagrams(sock, seconds):
    end, n = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        try:
            sock.recv(65535)
            n += 1
        except BlockingIOError:
            time.sleep(0.002)
    return n


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_only_a_valid_frame_makes_its_sender_a_state_recipient(tmp_path, signed):
    kw = {"upstream.timeout": 5.0}
    key = None
    if signed:
        key = KEY
        (tmp_path / "k").write_text(KEY.hex())
        kw["key_file"] = str(tmp_path / "k")
    r = Rig(key=key, **kw)
    socks = []
    try:
        for _ in range(10):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setblocking(False)
            s.sendto(b"\x00garbage", ("127.0.0.1", r.up_port))
            socks.append(s)
        unsigned = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        unsigned.setblocking(False)
        # a well-formed frame: valid without signing, refused with it
        hb = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
        unsigned.sendto(hb.pack(mavlink2.MAVLink(None, 200, 1)), ("127.0.0.1", r.up_port))
        time.sleep(0.1)
        for _ in range(10):
            r.send_state(HOVER)
            time.sleep(0.01)
        assert sum(_state_datagrams(s, 0.2) for s in socks) == 0
        got = _state_datagrams(unsigned, 0.2)
        assert (got == 0) if signed else (got > 0)
        r.step(HOVER, np.array([0.2, 0.2]))  # the real policy still gets its state
        r.send_state(HOVER)
        odo = [f for f in r.read_frames(r.policy) if f.msgid == mavlink2.MAVLINK_MSG_ID_ODOMETRY]
        assert odo
    finally:
        for s in socks:
            s.close()
        r.close()


# ----------------------------------- (4) the upstream-silent failsafe serves every sample
def test_silent_upstream_failsafe_sends_one_command_per_state_sample():
    r = Rig(**{"state.timeout": 0.5})
    try:
        r.step(HOVER, np.array([0.2, 0.2]))
        r.wait_until(lambda: r.bridge.mode == "FAILSAFE_UPSTREAM_SILENT", timeout=3.0)
        time.sleep(0.05)
        before = r.counters.failsafe_commands
        n = 200
        t_next = time.monotonic()
        for _ in range(n):  # state at the model's rate, the policy silent
            t_next += r.model.dt
            r.send_state(HOVER)
            time.sleep(max(0.0, t_next - time.monotonic()))
        r.wait_until(lambda: r.bridge.x_time_usec == r.t_usec)
        time.sleep(0.05)
        sent = r.counters.failsafe_commands - before
        assert sent == n, f"{sent} safe commands for {n} state samples"
        assert r.bridge.mode == "FAILSAFE_UPSTREAM_SILENT"
    finally:
        r.close()


def test_silent_upstream_failsafe_does_not_spin_between_samples():
    """Served its sample, the silent failsafe has nothing to do until the next one (or until
    the state goes stale); its timer stayed in the past, so every loop pass found a deadline
    already due and polled without waiting: a whole core for as long as the policy was silent.
    Here almost no pass starts with its next deadline already past."""
    r = Rig(**{"state.timeout": 0.5})
    calls = {"all": 0, "past": 0}
    next_deadline = r.bridge._next_deadline

    def counted(now):
        t = next_deadline(now)
        calls["all"] += 1
        calls["past"] += t <= now
        return t

    try:
        r.step(HOVER, np.array([0.2, 0.2]))
        r.wait_until(lambda: r.bridge.mode == "FAILSAFE_UPSTREAM_SILENT", timeout=3.0)
        r.bridge._next_deadline = counted
        sent_before = r.counters.failsafe_commands
        t_next = time.monotonic()
        for _ in range(100):  # a second of state at the model's rate, the policy silent
            t_next += r.model.dt
            r.send_state(HOVER)
            time.sleep(max(0.0, t_next - time.monotonic()))
        assert r.counters.failsafe_commands - sent_before >= 95  # still one per sample
        assert calls["all"] > 100
        assert calls["past"] < 0.05 * calls["all"], calls
    finally:
        r.close()
