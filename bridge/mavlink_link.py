"""MAVLink 2 framing, signing and counters on top of a byte transport.

One ``MavlinkLink`` per transport. Every received frame keeps its exact bytes (``Frame.raw``) so
that unfiltered messages can be forwarded unchanged; the decoded pymavlink message rides along.
Signing follows the MAVLink 2 signing spec through pymavlink's own implementation: with a key,
incoming frames must carry a valid signature (unsigned ones are rejected) and everything this
link packs is signed with a per-link ``link_id``.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from .transport import Transport  # noqa: E402

# Signing timestamps count 10 us ticks since 2015-01-01 00:00:00 UTC (MAVLink spec).
_SIGNING_EPOCH = 1420070400.0

MSG_ID_UNKNOWN = -1  # what we report for ids pymavlink does not know


def load_signing_key(path: str | os.PathLike) -> bytes:
    """Read a 32-byte signing key: raw 32 bytes, or 64 hex characters (whitespace ignored)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"signing key file {str(p)!r}: {exc.strerror}") from None
    if len(data) == 32:
        return data
    text = data.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise ValueError(
        f"signing key file {str(p)!r} must hold 32 raw bytes or 64 hex characters "
        f"(found {len(data)} bytes)"
    )


def signing_timestamp_now() -> int:
    return int((time.time() - _SIGNING_EPOCH) * 100_000)


@dataclass
class Frame:
    """One MAVLink frame read from a link: exact bytes plus what we could decode."""

    raw: bytes
    msg: object | None  # pymavlink message, None for rejected frames
    msgid: int
    src_system: int
    src_component: int
    signed: bool
    link: str
    rx_time: float  # time.perf_counter() when the bytes were read
    error: str | None = None  # reason a frame was rejected


@dataclass
class LinkCounters:
    rx_frames: int = 0
    rx_bytes: int = 0
    tx_frames: int = 0
    tx_failed: int = 0
    bad_crc: int = 0
    bad_signature: int = 0
    unsigned_rejected: int = 0
    malformed: int = 0
    unknown_msgid: int = 0
    rate_limited: int = 0  # datagrams refused by the owner's gate before parsing


def _classify(reason: str) -> str:
    r = reason.lower()
    if "crc" in r:
        return "bad_crc"
    if "signature" in r:
        return "bad_signature"
    return "malformed"


class MavlinkLink:
    """Parse, verify and send MAVLink 2 on one transport."""

    def __init__(
        self,
        name: str,
        transport: Transport,
        system_id: int,
        component_id: int,
        signing_key: bytes | None = None,
        link_id: int = 0,
    ):
        self.name = name
        self.transport = transport
        self.counters = LinkCounters()
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.signing = signing_key is not None
        # gate(link name, datagram) -> False drops a datagram unparsed (per-source rate limits)
        self.gate = None
        if signing_key is not None:
            s = self.mav.signing
            s.secret_key = signing_key
            s.link_id = link_id
            s.sign_outgoing = True
            s.timestamp = signing_timestamp_now()
            # every unsigned or badly signed frame is refused: no exceptions, not even RADIO_STATUS
            s.allow_unsigned_callback = lambda _mav, _msgid: False
            # pymavlink (2.4.50) stores a stream's timestamp before verifying the signature, so
            # one forged frame with timestamp 2^48-1 locks the real sender out: use our check
            self.mav.check_signature = self._check_signature

    # ---------------------------------------------------------------- receiving
    def read(self) -> list[Frame]:
        frames: list[Frame] = []
        for chunk, peer in self.transport.recv_from():
            now = time.perf_counter()
            self.counters.rx_bytes += len(chunk)
            if (
                self.gate is not None
                and self.transport.datagram
                and not self.gate(self.name, chunk)
            ):
                self.counters.rate_limited += 1
                continue
            try:
                msgs = self._parse(chunk)
            except Exception as exc:  # pymavlink raises odd types on garbage; never die on input
                self.counters.malformed += 1
                self._reset_parser()
                frames.append(self._rejected(b"", f"parser error: {exc}", now))
                continue
            valid = False
            for m in msgs:
                f = self._frame(m, now)
                frames.append(f)
                # a peer is answered only once it sent a frame whose CRC (and, with signing, its
                # signature) checked out: unknown ids carry no checkable CRC, so they do not count
                valid |= f.msg is not None and not f.msg.get_type().startswith("UNKNOWN_")
            if valid:
                self.transport.accept_peer(peer)
            if self.transport.datagram and self.mav.buf_len() > 0:
                self.counters.malformed += 1  # a truncated frame at the end of a datagram
                self._reset_parser()
        return frames

    def _parse(self, chunk: bytes) -> list:
        """pymavlink's ``parse_buffer``, without its last call on an empty buffer (which finds
        nothing: a datagram holds whole frames, so that call was every frame's extra pass)."""
        mav = self.mav
        msgs = []
        m = mav.parse_char(chunk)
        while m is not None:
            msgs.append(m)
            if mav.buf_len() == 0:
                break
            m = mav.parse_char(b"")
        return msgs

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _rejected(self, raw: bytes, reason: str, now: float) -> Frame:
        return Frame(raw, None, MSG_ID_UNKNOWN, 0, 0, False, self.name, now, reason)

    def _frame(self, m, now: float) -> Frame:
        raw = bytes(m.get_msgbuf())
        if m.get_type() == "BAD_DATA":
            reason = str(getattr(m, "reason", "bad data"))
            kind = _classify(reason)
            if kind == "bad_signature" and not (len(raw) > 2 and raw[0] == 0xFD and raw[2] & 1):
                kind = "unsigned_rejected"
            setattr(self.counters, kind, getattr(self.counters, kind) + 1)
            return self._rejected(raw, reason, now)
        hdr = m.get_header()
        signed = bool(raw[0] == 0xFD and raw[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
        if m.get_type().startswith("UNKNOWN_"):
            # pymavlink skips CRC and signature checks for ids it does not know: do the latter here
            self.counters.unknown_msgid += 1
            # pymavlink leaves an unknown message's header empty: the ids are in the raw bytes
            src = (raw[5], raw[6]) if raw[0] == 0xFD else (raw[3], raw[4])
            if self.signing and not self._unknown_signature_ok(raw, src, signed):
                return self._rejected(raw, "unsigned or badly signed frame (unknown id)", now)
            msgid = raw[7] | (raw[8] << 8) | (raw[9] << 16) if raw[0] == 0xFD else raw[5]
        else:
            msgid = m.get_msgId()
            src = (hdr.srcSystem, hdr.srcComponent)
        self.counters.rx_frames += 1
        return Frame(raw, m, msgid, src[0], src[1], signed, self.name, now)

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """MAVLink 2 signature check that verifies before it touches the replay state.

        The stream's timestamp (and our own sending timestamp) only advance for a frame whose
        signature is valid; a replayed or old frame of a known stream is refused, a new stream
        at most one minute behind our clock is accepted (the spec's rules)."""
        s = self.mav.signing
        if len(msgbuf) < 13 or s.secret_key is None:
            return False
        digest = hashlib.sha256(s.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (link_id, src_system, src_component)
        last = s.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                return False  # replay or reordering
        elif timestamp + 6_000_000 < s.timestamp:
            return False  # a new stream more than a minute in the past
        s.stream_timestamps[stream] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        return True

    def _unknown_signature_ok(self, raw: bytes, src: tuple[int, int], signed: bool) -> bool:
        if not signed:
            self.counters.unsigned_rejected += 1
            return False
        if not self.mav.check_signature(bytearray(raw), *src):
            self.counters.bad_signature += 1
            return False
        return True

    # ------------------------------------------------------------------ sending
    def send_raw(self, raw: bytes) -> bool:
        ok = self.transport.send(raw)
        if ok:
            self.counters.tx_frames += 1
        else:
            self.counters.tx_failed += 1
        return ok

    def pack(self, msg, src: tuple[int, int] | None = None) -> bytes:
        """Encode (and sign) ``msg``; ``src`` keeps the ids of the component a message came from."""
        mav = self.mav
        if self.signing:
            mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp_now())
        if src is None:
            buf = msg.pack(mav)
        else:
            own = (mav.srcSystem, mav.srcComponent)
            mav.srcSystem, mav.srcComponent = src
            try:
                buf = msg.pack(mav)
            finally:
                mav.srcSystem, mav.srcComponent = own
        mav.seq = (mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg, src: tuple[int, int] | None = None) -> bool:
        return self.send_raw(self.pack(msg, src))

    def poll(self) -> None:
        self.transport.poll()

    def close(self) -> None:
        self.transport.close()
