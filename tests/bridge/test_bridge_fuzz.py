"""Random bytes and random well-formed MAVLink messages on every bridge input: it must stay up,
write only finite in-range commands and serve a valid exchange afterwards."""

import math

import numpy as np
import pytest
from bridge_rig import HOVER, RAW_STEP, Rig

from dobcbf.bridge.mavlink_link import mavlink2

_INT_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "int16_t": (-32768, 32767),
    "uint16_t": (0, 65535),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1.0, -1.0, 0.5]


def _value(rng, ftype: str):
    if ftype in ("float", "double"):
        return float(rng.choice(_SPECIAL)) if rng.random() < 0.3 else float(rng.normal(0, 10))
    if ftype == "char":
        return bytes(rng.integers(32, 127, size=int(rng.integers(0, 8))).tolist())
    lo, hi = _INT_RANGES[ftype]
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 else np.int64))


def random_message(rng):
    cls = mavlink2.mavlink_map[int(rng.choice(list(mavlink2.mavlink_map)))]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths.get(name, 0)
        if n and ftype == "char":
            args.append(bytes(rng.integers(32, 127, size=int(rng.integers(0, n + 1))).tolist()))
        elif n:
            args.append([_value(rng, ftype) for _ in range(n)])
        else:
            args.append(_value(rng, ftype))
    return cls(*args)


def _random_controls(rng) -> list:
    c = rng.uniform(-0.5, 1.5, size=16)
    c[rng.random(16) < 0.1] = np.nan
    return c.tolist()


@pytest.mark.parametrize("seed", [0, 1])
def test_fuzz_inputs_never_break_the_bridge(seed):
    rng = np.random.default_rng(seed)
    rig = Rig()
    try:
        rig.step(HOVER, np.array([0.2, 0.2]))
        rig.wait_until(lambda: rig.gcs.transport.connected, poll=rig.gcs.read)  # heard the bridge
        links = [rig.policy, rig.plant, rig.policy, rig.gcs]  # upstream sees the most traffic
        sent = 0
        for i in range(600):
            link = links[i % len(links)]
            r = rng.random()
            if r < 0.3:
                data = rng.integers(0, 256, size=int(rng.integers(1, 300))).astype(np.uint8)
                link.send_raw(data.tobytes())
            elif r < 0.5:  # commands with random (often invalid) controls
                rig.send_command(controls=_random_controls(rng))
            elif r < 0.6:  # state messages with random content
                x = HOVER + rng.normal(0, 0.3, size=6)
                rig.send_state(x)
            else:
                msg = random_message(rng)
                try:
                    raw = link.pack(msg)
                except Exception:  # pymavlink cannot pack some random values: not our input
                    continue
                if rng.random() < 0.2:  # flip a byte: bad CRC or a different message
                    raw = bytearray(raw)
                    raw[int(rng.integers(0, len(raw)))] ^= 0xFF
                    raw = bytes(raw)
                link.send_raw(raw)
            sent += 1
            if i % 50 == 0:
                rig.plant.poll()
        cmds = rig.drain_can()
        assert rig.thread.is_alive()
        assert rig.counters.internal_errors == 0
        for t in cmds:
            if t.payload._type.full_name == "uavcan.equipment.esc.RawCommand":
                u = rig.actuators.raw_to_input(list(t.payload.cmd))
                assert np.all(np.isfinite(u))
                assert np.all(u >= rig.model.u_min) and np.all(u <= rig.model.u_max)
        assert sent > 500
        u = rig.step(HOVER, np.array([0.25, 0.25]))  # still serving valid commands
        assert np.allclose(u, 0.25, atol=RAW_STEP)
    finally:
        summary = rig.close()
    assert summary["counters"]["rejected_invalid"] > 0
