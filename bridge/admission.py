"""Who may use how much of the bridge: source trust and per-source rate limits.

Trusted sources are the allowlisted policy ids (upstream link), everything on the plant link, and
``routing.trusted``. They have priority: unlimited by default (``limits.trusted_rate_hz``).
Every other ``(link, sysid, compid)`` gets a token bucket of ``limits.unknown_rate_hz`` with a
burst of ``limits.unknown_burst``; the check runs on the frame header's bytes, before the frame
is parsed, so a flood costs a dictionary lookup per datagram rather than a parse.
"""

from __future__ import annotations

import time


def header_source(chunk: bytes) -> tuple[int, int] | None:
    """(sysid, compid) of the first MAVLink frame in ``chunk``, None if it does not start one."""
    if len(chunk) >= 10 and chunk[0] == 0xFD:
        return chunk[5], chunk[6]
    if len(chunk) >= 6 and chunk[0] == 0xFE:
        return chunk[3], chunk[4]
    return None


class _Bucket:
    __slots__ = ("tokens", "t")

    def __init__(self, tokens: float, t: float):
        self.tokens = tokens
        self.t = t


class Admission:
    def __init__(self, cfg):
        self.cfg = cfg
        self.allowlist = {tuple(p) for p in cfg.upstream.allowlist}
        self._buckets: dict[tuple, _Bucket] = {}
        self.dropped = 0  # frames refused by a rate limit

    def trusted(self, link: str, src: tuple[int, int]) -> bool:
        if link == "plant":
            return True
        if link == "upstream" and src in self.allowlist:
            return True
        for s, c in self.cfg.routing.trusted:
            if src[0] == s and c in (0, src[1]):
                return True
        return False

    def admit(self, link: str, chunk: bytes) -> bool:
        """False when the chunk's source is over its rate (the chunk is then not parsed)."""
        src = header_source(chunk)
        if src is None:
            src = (-1, -1)  # garbage: limited like one unknown source per link
        lim = self.cfg.limits
        if self.trusted(link, src):
            rate, burst = lim.trusted_rate_hz, max(lim.unknown_burst, 1)
            if rate <= 0:
                return True
            burst = max(burst, rate)  # a trusted source may burst one second's worth
        else:
            rate, burst = lim.unknown_rate_hz, lim.unknown_burst
        key = (link, src)
        now = time.monotonic()
        b = self._buckets.get(key)
        if b is None:
            if len(self._buckets) >= lim.max_sources:
                key = (link, "overflow")  # a spoofer cycling ids shares one bucket
                b = self._buckets.get(key)
            if b is None:
                b = self._buckets[key] = _Bucket(float(burst), now)
        b.tokens = min(float(burst), b.tokens + (now - b.t) * rate)
        b.t = now
        if b.tokens >= 1.0:
            b.tokens -= 1.0
            return True
        self.dropped += 1
        return False
