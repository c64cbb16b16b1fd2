"""Progress display for long loops: a tqdm bar on a terminal, and plain periodic lines when the
stream is a pipe or a file (a redrawn bar would pile up there as one huge line of ``\\r``)."""

from __future__ import annotations

import sys
import time

PLAIN_INTERVAL_S = 30.0  # a log gets one line per half minute: enough to see a run is alive


def progress(
    iterable=None,
    *,
    total: int | None = None,
    desc: str = "",
    unit: str = "it",
    initial: int = 0,
    leave: bool = True,
    file=None,
    interval: float = PLAIN_INTERVAL_S,
):
    """A tqdm bar if ``file`` (default stderr) is a terminal, else a :class:`PlainProgress`.
    Both iterate over ``iterable`` and offer ``update``, ``set_postfix``, ``close`` and ``n``."""
    stream = sys.stderr if file is None else file
    if total is None and iterable is not None and hasattr(iterable, "__len__"):
        total = len(iterable)
    if _is_terminal(stream):
        from tqdm import tqdm  # imported only here: the plain path needs nothing beyond stdlib

        return tqdm(
            iterable, total=total, desc=desc, unit=unit, initial=initial, leave=leave, file=stream
        )
    return PlainProgress(iterable, total, desc, unit, initial, leave, stream, interval)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class PlainProgress:
    """One ``desc: n/total unit (p %), t s`` line at most every ``interval`` seconds, and a last
    one on ``close`` when ``leave`` is set or a line was already written."""

    def __init__(self, iterable, total, desc, unit, initial, leave, stream, interval):
        self.iterable, self.total, self.desc, self.unit = iterable, total, desc, unit
        self.n, self.leave, self.stream, self.interval = int(initial), leave, stream, interval
        self.postfix = ""
        self.lines = 0
        self._t0 = self._last = time.monotonic()
        self._closed = False

    def __iter__(self):
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last >= self.interval:
            self._last = now
            self._write()

    def set_postfix(self, **values) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.leave or self.lines:
            self._write(done=True)

    def _write(self, done: bool = False) -> None:
        count = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        share = f" ({100.0 * self.n / self.total:.0f} %)" if self.total else ""
        state = "done in" if done else "after"
        tail = f", {self.postfix}" if self.postfix else ""
        elapsed = time.monotonic() - self._t0
        line = f"{self.desc}: {count} {self.unit}{share} {state} {elapsed:.0f} s{tail}"
        print(line, file=self.stream, flush=True)
        self.lines += 1
