"""The bridge's supervisor: its mode machine, apart from the I/O loop.

The loop (:class:`dobcbf.bridge.runtime.Bridge`) feeds it events (a state sample, a policy
command, an engine reset, step or error, a command written or lost) and asks it what to do:
which command source acts on a policy command (the filter, the failsafe, or nothing because
this sample's command is already on the bus), how a failsafe command goes out (through the
filter or raw), whether the silent-upstream failsafe or a held-command step is due, and when the
loop must wake next. It does no I/O and reads time only from the clock it is given (a callable
returning monotonic seconds; every method also takes the instant explicitly), so each transition
is tested with a fake clock, without sleeping.

Modes (the HEARTBEAT's ``custom_mode`` is the index in :data:`MODES`):

- ``WAITING``: no policy command yet.
- ``ACTIVE``: the latest valid command came with a fresh state.
- ``FAILSAFE_STALE_STATE``: no state sample within ``state_timeout``, seen at a command or, while
  active, at the timer.
- ``FAILSAFE_UPSTREAM_SILENT``: no policy command within ``upstream_timeout``.

Engine readiness: the engine's observer has seen every command applied since its last reset.
It is lost when the plant's time goes back (a restart), the engine fails a step, a failsafe
command goes out without the engine, a write fails (the command assumed applied was not), or a
new certificate is built; the next step then resets the engine first.

The engine's own flags (infeasible QP, disturbance out of class) are tracked here too, so their
transitions are reported once each.

Scheduled release (``engine.release = "scheduled"``, :meth:`schedule`): a command the engine
computed on a state sample is written ``release_delay`` (vehicle seconds) after that sample was
read, not earlier, so the latency the actuators see is a known one and the filter certifies the
narrow window around it. The commands wait in a queue, first in first out; a write later than
``release_late`` after the read is an overrun. ``release_delay = None``: every command is written
at once (``"immediate"``).
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

WAITING = "WAITING"  # no command received yet
ACTIVE = "ACTIVE"
STALE_STATE = "FAILSAFE_STALE_STATE"
UPSTREAM_SILENT = "FAILSAFE_UPSTREAM_SILENT"
MODES = (WAITING, ACTIVE, STALE_STATE, UPSTREAM_SILENT)
FAILSAFE_MODES = (STALE_STATE, UPSTREAM_SILENT)

# which command source acts (on a policy command, or for a held-command step)
HOLD = "hold"  # this sample's command is already on the bus: write nothing
FILTER = "filter"  # step the filter on the policy's command
SAFE = "safe"  # the failsafe command (see safe_route)

# how the failsafe command goes out (safe_route; HOLD as above)
SAFE_FILTERED = "safe_filtered"  # through the filter: a fresh state, filter_safe_command on
SAFE_RAW = "safe_raw"  # as it is: the engine does not see it

# a stream faster than the control rate is stepped once per dt: a sample is due at 0.9 dt
_SAMPLE_FRACTION = 0.9


@dataclass(frozen=True)
class Release:
    """A scheduled command written (:meth:`Supervisor.due_releases`): ``payload`` as given to
    :meth:`Supervisor.schedule`, ``latency`` its sample read -> written (vehicle s) and ``late``
    whether that exceeds ``release_late`` (an overrun)."""

    payload: object
    latency: float
    late: bool


class Supervisor:
    """The mode machine of one bridge (see the module's description).

    ``dt``: the model's control period (s). ``state_timeout``, ``upstream_timeout`` (s),
    ``failsafe_period`` (s between silent-upstream failsafe commands while the state is stale or
    a write failed), ``filter_safe_command`` and ``command_wait`` (s after a sample before it is
    stepped with the policy's last command; None: only a command steps) are attributes the
    bridge updates when a parameter changes. ``on_mode(old, new, now)`` is called at every mode
    change, after it took effect.
    """

    def __init__(
        self,
        dt: float,
        *,
        state_timeout: float,
        upstream_timeout: float,
        failsafe_period: float,
        filter_safe_command: bool = True,
        command_wait: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_mode: Callable[[str, str, float], None] | None = None,
    ):
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: expected a positive number of seconds, got {dt!r}")
        self.dt = float(dt)
        self.state_timeout = state_timeout
        self.upstream_timeout = upstream_timeout
        self.failsafe_period = failsafe_period
        self.filter_safe_command = filter_safe_command
        self.command_wait = command_wait
        self.clock = clock
        self.on_mode = on_mode
        self.mode = WAITING
        # the latest state sample
        self.has_state = False
        self.x_time_usec = -1  # its timestamp (the plant's clock)
        self.x_rx = -math.inf  # when it was handled (the supervisor's clock)
        self.x_read = -math.inf  # when its bytes were read (the same clock; <= x_rx)
        self.x_scale = 1.0  # wall seconds per vehicle second at that sample
        self.sample_deadline = math.inf  # when it is stepped without a command (command_wait)
        # the policy
        self.had_command = False
        self.last_cmd_rx = -math.inf
        self.command_valid = False  # the latest command decoded (else the failsafe acts)
        # the engine
        self.engine_ready = False
        self.last_step_time_usec: int | None = None  # the sample of the last step since reset
        self.infeasible = False
        self.out_of_class = False
        # the silent-upstream failsafe
        self.next_failsafe = clock()
        self.safe_sample = -1  # the state sample it last served
        self.safe_retry = False  # its last write failed
        # scheduled release: vehicle s after the read a command is written (None: at once), and
        # past which its write is an overrun
        self.release_delay: float | None = None
        self.release_late = math.inf
        # (due, read, scale, payload), first in first out
        self._releases: collections.deque = collections.deque()

    # ------------------------------------------------------------------------ queries
    def _now(self, now: float | None) -> float:
        return self.clock() if now is None else now

    @property
    def failsafe(self) -> bool:
        return self.mode in FAILSAFE_MODES

    def state_fresh(self, now: float | None = None) -> bool:
        """A state sample read within ``state_timeout``."""
        return self.has_state and self._now(now) - self.x_rx <= self.state_timeout

    def upstream_silent(self, now: float | None = None) -> bool:
        """No policy command for longer than ``upstream_timeout`` (after a first one)."""
        return self.had_command and self._now(now) - self.last_cmd_rx > self.upstream_timeout

    def has_new_state(self) -> bool:
        """The latest state sample has not been stepped on yet (a reset engine has seen none)."""
        return not self.engine_ready or self.last_step_time_usec != self.x_time_usec

    def sample_due(self) -> bool:
        """The latest sample still needs its step: new, and about dt after the last step (a
        state stream faster than the control rate is stepped once per dt, not per sample)."""
        if not self.engine_ready or self.last_step_time_usec is None:
            return True
        return self.x_time_usec - self.last_step_time_usec >= _SAMPLE_FRACTION * self.dt * 1e6

    def stepped_on_latest(self) -> bool:
        """The command about to be written is the engine's step on the latest sample (its
        latency from the sample's arrival is then the bridge's share of the loop latency)."""
        return self.engine_ready and self.last_step_time_usec == self.x_time_usec

    def next_deadline(self, now: float | None = None) -> float:
        """When the loop must wake for the mode machine (inf: no timer of its own)."""
        now = self._now(now)
        t = self._releases[0][0] if self._releases else math.inf
        return min(t, self._mode_deadline(now))

    def _mode_deadline(self, now: float) -> float:
        if self.mode == UPSTREAM_SILENT:
            if self.state_fresh(now) and not self.safe_retry:
                # the samples drive the failsafe (served as they arrive); its timer matters
                # only once the state is stale: waking at it would spin until the next sample
                return self.x_rx + self.state_timeout
            return self.next_failsafe
        if not self.had_command:
            return math.inf
        t = self.last_cmd_rx + self.upstream_timeout
        if self.mode == ACTIVE:
            t = min(t, self.x_rx + self.state_timeout)
            if self.command_wait is not None and self.sample_due():
                t = min(t, self.sample_deadline)
        return t

    # ---------------------------------------------------------------------- decisions
    def safe_route(self, now: float | None = None) -> str:
        """How the failsafe command goes out now: :data:`SAFE_FILTERED` while the state is fresh
        (and ``filter_safe_command``), :data:`HOLD` when this sample's command is already on the
        bus, :data:`SAFE_RAW` otherwise."""
        if self.filter_safe_command and self.state_fresh(now):
            return SAFE_FILTERED if self.has_new_state() else HOLD
        return SAFE_RAW

    def silent_failsafe_due(self, now: float | None = None) -> bool:
        """While the policy is silent: one safe command per fresh state sample, as the sample
        arrives; every ``failsafe_period`` while the state is stale (or to retry a failed
        write)."""
        now = self._now(now)
        if self.state_fresh(now):
            if self.safe_sample == self.x_time_usec:
                return False
            return not (self.safe_retry and now < self.next_failsafe)
        return now >= self.next_failsafe

    def held_step(self, now: float | None = None) -> str | None:
        """``command_wait`` after a sample without a policy command for it, while active: the
        source that steps the sample (:data:`FILTER` on the policy's last command, :data:`SAFE`
        when that command was invalid), or None when no step is due (the actuators must not
        hold a command longer than the certified latency)."""
        now = self._now(now)
        if (
            self.command_wait is None
            or self.mode != ACTIVE
            or now < self.sample_deadline
            or not self.state_fresh(now)
            or not self.sample_due()
        ):
            return None
        return FILTER if self.command_valid else SAFE

    # ------------------------------------------------------------------------- events
    def _enter(self, mode: str, now: float) -> None:
        if mode == self.mode:
            return
        old, self.mode = self.mode, mode
        if self.on_mode is not None:
            self.on_mode(old, mode, now)

    def on_state(
        self, t_usec: int, now: float | None = None, scale: float = 1.0, read: float | None = None
    ) -> bool:
        """A decoded state sample stamped ``t_usec`` (the plant's clock); ``scale``: wall seconds
        per vehicle second (``command_wait`` is in vehicle seconds); ``read``: when its bytes
        were read (default ``now``), the instant a scheduled release counts from. True when the
        plant's time went back (it restarted): the engine then restarts at its next step."""
        now = self._now(now)
        went_back = t_usec < self.x_time_usec
        if went_back:
            self.engine_ready = False
        if t_usec != self.x_time_usec:  # a new sample: its held-command step is timed from here
            self.sample_deadline = now + (self.command_wait or 0.0) * scale
            self.x_read = now if read is None else min(read, now)
        self.x_scale = scale
        self.x_time_usec = t_usec
        self.x_rx = now
        self.has_state = True
        return went_back

    def on_command(self, valid: bool, now: float | None = None) -> str:
        """A policy command from the allowlisted client (``valid``: it decoded). The source
        that acts on it: :data:`FILTER`, :data:`HOLD` (this sample's command is already on the
        bus: the observer must not step twice on one measurement) or :data:`SAFE` (the command
        was invalid, or the state is stale: mode ``FAILSAFE_STALE_STATE``)."""
        now = self._now(now)
        self.last_cmd_rx = now
        self.had_command = True
        self.command_valid = valid
        if not valid:
            return SAFE  # the mode stays: an invalid command is no proof of a live policy
        if not self.state_fresh(now):
            self._enter(STALE_STATE, now)
            return SAFE
        self._enter(ACTIVE, now)
        return FILTER if self.has_new_state() else HOLD

    def tick(self, now: float | None = None) -> bool:
        """The loop's timer pass: an active bridge whose state went stale enters
        ``FAILSAFE_STALE_STATE`` without waiting for the next command; a silent policy puts it
        in ``FAILSAFE_UPSTREAM_SILENT``. True while the policy is silent (the loop then asks
        :meth:`silent_failsafe_due`)."""
        now = self._now(now)
        if self.had_command and self.mode == ACTIVE and not self.state_fresh(now):
            self._enter(STALE_STATE, now)
        silent = self.upstream_silent(now)
        if silent:
            self._enter(UPSTREAM_SILENT, now)
        return silent

    def on_silent_failsafe(self, ok: bool, now: float | None = None) -> None:
        """The silent-upstream failsafe wrote its command (``ok``) or failed to."""
        now = self._now(now)
        self.safe_retry = not ok
        if ok and self.state_fresh(now):
            self.safe_sample = self.x_time_usec
        self.next_failsafe = now + self.failsafe_period

    def on_engine_reset(self) -> None:
        """The engine restarted from the latest state."""
        self.engine_ready = True
        self.last_step_time_usec = None

    def on_engine_error(self) -> None:
        """The engine's step failed: it restarts at the next step."""
        self.engine_ready = False

    def on_step(self, infeasible: bool, out_of_class: bool) -> list[tuple[str, bool]]:
        """The engine stepped on the latest sample. The flags that changed, in order, as
        ``("infeasible" | "out_of_class", new value)``."""
        self.last_step_time_usec = self.x_time_usec
        changed = []
        if infeasible != self.infeasible:
            self.infeasible = infeasible
            changed.append(("infeasible", infeasible))
        if out_of_class != self.out_of_class:
            self.out_of_class = out_of_class
            changed.append(("out_of_class", out_of_class))
        return changed

    def on_raw_command(self) -> None:
        """A failsafe command goes out without the engine: the engine did not see it and
        restarts later."""
        self.engine_ready = False

    def on_write(self, ok: bool) -> None:
        """A command was handed to the actuators (``ok``) or lost: the engine's observer
        assumed a lost command applied, so the next step restarts the engine."""
        if not ok:
            self.engine_ready = False

    # --------------------------------------------------------------- scheduled release
    @property
    def scheduled(self) -> bool:
        """Commands stepped on a sample wait for their release (``release_delay`` > 0)."""
        return bool(self.release_delay)

    @property
    def pending_releases(self) -> int:
        return len(self._releases)

    def schedule(self, payload, start: float | None = None) -> float:
        """A command the engine computed on the latest sample: queue it for ``release_delay``
        after that sample's read (or after ``start``, when the latency counts from a later
        instant). Returns when it is due."""
        if not self.scheduled:
            raise RuntimeError("schedule: the release is immediate (release_delay not set)")
        t0 = self.x_read if start is None else max(start, self.x_read)
        due = t0 + self.release_delay * self.x_scale
        self._releases.append((due, t0, self.x_scale, payload))
        return due

    def due_releases(self, now: float | None = None) -> list[Release]:
        """The queued commands due by ``now``, in order, each with its read -> now latency
        (vehicle s) and whether it overran ``release_late``. They leave the queue."""
        now = self._now(now)
        out = []
        while self._releases and self._releases[0][0] <= now:
            _, read, scale, payload = self._releases.popleft()
            lat = (now - read) / scale
            out.append(Release(payload, lat, lat > self.release_late))
        return out

    def drop_releases(self) -> int:
        """Forget the queued commands (a raw command or an engine restart overtakes them: the
        actuators then hold what was last written). Returns how many."""
        n = len(self._releases)
        self._releases.clear()
        return n

    def on_new_certificate(self) -> None:
        """A new engine (another latency window): it starts at the next sample."""
        self.engine_ready = False
