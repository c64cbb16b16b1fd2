"""MAVLink 2 signing at the bridge: incoming verified, outgoing signed, keys never forwarded."""

import time

import numpy as np
import pytest
from bridge_rig import HOVER, RAW_STEP, Rig, unknown_frame

from dobcbf.bridge.mavlink_link import load_signing_key, mavlink2

KEY = bytes(range(32))


@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "signing.key"
    p.write_text(KEY.hex() + "\n")
    return str(p)


@pytest.fixture
def signed_rig(key_file):
    r = Rig(key=KEY, key_file=key_file)
    yield r
    r.close()


def test_key_file_formats(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert load_signing_key(raw) == KEY
    bad = tmp_path / "bad.key"
    bad.write_text("not a key")
    with pytest.raises(ValueError, match="32 raw bytes or 64 hex"):
        load_signing_key(bad)
    with pytest.raises(ValueError, match="signing key file"):
        load_signing_key(tmp_path / "missing.key")


def test_signed_commands_are_filtered(signed_rig):
    u = signed_rig.step(HOVER, np.array([0.3, 0.3]))
    assert np.allclose(u, 0.3, atol=RAW_STEP)
    assert signed_rig.bridge.links["upstream"].counters.unsigned_rejected == 0


def test_unsigned_and_badly_signed_commands_are_rejected(signed_rig):
    r = signed_rig
    r.step(HOVER, np.array([0.2, 0.2]))
    unsigned = r.new_policy(key=None)
    forger = r.new_policy(key=bytes(32))  # signs, with the wrong key
    r.send_state(HOVER)
    r.wait_until(lambda: r.bridge.x_time_usec == r.t_usec)
    r.send_command(np.array([1.9, 1.9]), link=unsigned)
    r.send_command(np.array([1.8, 1.8]), link=forger)
    r.policy.send_raw(unknown_frame(42424, b"\x01\x02"))  # unsigned, with an unknown id
    time.sleep(0.15)
    up = r.bridge.links["upstream"].counters
    assert up.unsigned_rejected == 2
    assert up.bad_signature == 1
    assert r.counters.commands_rx == 1  # only the first, signed, command
    assert not [f for f in r.read_frames(r.plant, 0.1) if f.msgid == 42424]
    unsigned.close()
    forger.close()


def test_setup_signing_is_never_forwarded(signed_rig):
    r = signed_rig
    msg = mavlink2.MAVLink_setup_signing_message(1, 1, bytes(32), 0)
    r.policy.send(msg)
    r.wait_until(lambda: r.counters.setup_signing_dropped == 1)
    time.sleep(0.05)
    assert not [f for f in r.read_frames(r.plant, 0.1) if f.msgid == 256]
    assert not [f for f in r.read_frames(r.gcs, 0.1) if f.msgid == 256]


def test_outgoing_messages_are_signed(signed_rig):
    r = signed_rig
    r.step(HOVER, np.array([0.2, 0.2]))
    r.send_state(HOVER)
    odo = [f for f in r.read_frames(r.policy) if f.msgid == mavlink2.MAVLINK_MSG_ID_ODOMETRY]
    assert odo and all(f.signed for f in odo)  # and verified by the policy's link with the key
    hb = [f for f in r.read_frames(r.gcs, 1.2) if f.msgid == 0]
    assert hb and all(f.signed for f in hb)


def test_modified_command_is_re_signed_towards_the_simulator(key_file):
    r = Rig(downstream="mavlink", key=KEY, key_file=key_file)
    try:
        r.send_state(HOVER)
        r.wait_until(lambda: r.bridge.x_time_usec == r.t_usec)
        r.send_command(np.array([0.4, 0.4]))
        hac = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
        out = [f for f in r.read_frames(r.plant) if f.msgid == hac]
        assert out and out[0].signed  # verified by the simulator end's link with the key
        assert (out[0].src_system, out[0].src_component) == (245, 190)
    finally:
        r.close()
