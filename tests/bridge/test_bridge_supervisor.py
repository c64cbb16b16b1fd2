"""The bridge supervisor's mode machine, driven by a fake clock: every transition, no sleeping.

Each test is one claim of :mod:`dobcbf.bridge.supervisor` (the loop that feeds it events is
covered by test_bridge_faults.py and test_bridge_defects.py, which run the real bridge)."""

from __future__ import annotations

import math

import pytest

from dobcbf.bridge.supervisor import (
    ACTIVE,
    FILTER,
    HOLD,
    MODES,
    SAFE,
    SAFE_FILTERED,
    SAFE_RAW,
    STALE_STATE,
    UPSTREAM_SILENT,
    WAITING,
    Supervisor,
)

DT = 0.01
STATE_TIMEOUT = 0.1
UPSTREAM_TIMEOUT = 0.25
FAILSAFE_PERIOD = 0.02
DT_USEC = int(DT * 1e6)


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> float:
        self.t += seconds
        return self.t


class Machine:
    """A supervisor on a fake clock, with the mode changes it reported and a plant clock."""

    def __init__(self, command_wait=None, filter_safe_command=True):
        self.clock = FakeClock()
        self.changes: list[tuple[str, str, float]] = []
        self.sup = Supervisor(
            DT,
            state_timeout=STATE_TIMEOUT,
            upstream_timeout=UPSTREAM_TIMEOUT,
            failsafe_period=FAILSAFE_PERIOD,
            filter_safe_command=filter_safe_command,
            command_wait=command_wait,
            clock=self.clock,
            on_mode=lambda old, new, now: self.changes.append((old, new, now)),
        )
        self.t_usec = 0

    def sample(self, scale: float = 1.0) -> bool:
        """The next state sample, one dt of plant time after the last."""
        self.t_usec += DT_USEC
        return self.sup.on_state(self.t_usec, scale=scale)

    def step(self) -> None:
        """The engine steps on the latest sample (reset first when it is not ready)."""
        if not self.sup.engine_ready:
            self.sup.on_engine_reset()
        assert self.sup.on_step(False, False) == []

    def active(self) -> None:
        """A filtered exchange: sample, command, step, write."""
        self.sample()
        assert self.sup.on_command(True) == FILTER
        self.step()
        self.sup.on_write(True)
        assert self.sup.mode == ACTIVE


@pytest.fixture
def m() -> Machine:
    return Machine()


# ------------------------------------------------------------------------------- modes
def test_it_waits_without_timers_until_the_first_command(m):
    assert m.sup.mode == WAITING and MODES.index(WAITING) == 0
    m.clock.advance(60.0)  # a minute with no policy: no failsafe, nothing to wake for
    assert m.sup.tick() is False
    assert m.sup.mode == WAITING and m.changes == []
    assert m.sup.next_deadline() == math.inf
    m.sample()
    assert m.sup.next_deadline() == math.inf  # the state alone starts nothing


def test_a_valid_command_with_a_fresh_state_activates_and_is_filtered(m):
    m.sample()
    assert m.sup.on_command(True) == FILTER
    assert m.sup.mode == ACTIVE
    assert m.changes == [(WAITING, ACTIVE, m.clock.t)]


def test_a_mode_is_reported_once_per_change(m):
    m.active()
    m.active()
    m.active()
    assert m.changes == [(WAITING, ACTIVE, pytest.approx(m.clock.t))]


def test_one_filtered_command_per_state_sample(m):
    m.active()
    assert m.sup.on_command(True) == HOLD  # same sample: the actuators hold its command
    assert m.sup.has_new_state() is False
    m.sample()
    assert m.sup.has_new_state() is True
    assert m.sup.on_command(True) == FILTER


def test_a_command_without_any_state_is_a_stale_state_failsafe(m):
    assert m.sup.on_command(True) == SAFE
    assert m.sup.mode == STALE_STATE
    assert m.sup.safe_route() == SAFE_RAW  # nothing to filter on


def test_a_command_on_a_stale_state_is_a_failsafe_and_a_fresh_one_recovers(m):
    m.active()
    m.clock.advance(STATE_TIMEOUT + 1e-3)
    assert m.sup.on_command(True) == SAFE
    assert m.sup.mode == STALE_STATE
    m.sample()
    assert m.sup.on_command(True) == FILTER
    assert [c[:2] for c in m.changes] == [
        (WAITING, ACTIVE),
        (ACTIVE, STALE_STATE),
        (STALE_STATE, ACTIVE),
    ]


def test_an_active_bridge_sees_the_state_go_stale_at_its_timer(m):
    m.active()
    t_rx = m.clock.t
    assert m.sup.next_deadline() == pytest.approx(t_rx + STATE_TIMEOUT)
    m.clock.t = t_rx + STATE_TIMEOUT  # the timeout itself is still fresh
    m.sup.tick()
    assert m.sup.mode == ACTIVE
    m.clock.t = t_rx + STATE_TIMEOUT + 1e-6
    assert m.sup.tick() is False  # stale, not silent
    assert m.sup.mode == STALE_STATE  # without waiting for the next command


def test_a_silent_policy_is_a_failsafe_after_the_upstream_timeout(m):
    m.active()
    t_cmd = m.sup.last_cmd_rx
    m.clock.t = t_cmd + UPSTREAM_TIMEOUT  # not yet: the timeout is exceeded strictly
    m.sample()  # (the state stays fresh)
    assert m.sup.tick() is False and m.sup.mode == ACTIVE
    m.clock.t = t_cmd + UPSTREAM_TIMEOUT + 1e-6
    m.sample()
    assert m.sup.tick() is True
    assert m.sup.mode == UPSTREAM_SILENT and m.sup.failsafe
    assert m.changes[-1] == (ACTIVE, UPSTREAM_SILENT, m.clock.t)


def test_the_policy_back_ends_the_silent_failsafe(m):
    m.active()
    m.clock.advance(UPSTREAM_TIMEOUT + 0.01)
    m.sample()
    m.sup.tick()
    m.sample()
    assert m.sup.on_command(True) == FILTER
    assert m.sup.mode == ACTIVE and not m.sup.failsafe
    assert m.sup.tick() is False


def test_an_invalid_command_gets_the_failsafe_and_changes_no_mode(m):
    m.active()
    m.sample()
    assert m.sup.on_command(False) == SAFE
    assert m.sup.mode == ACTIVE
    m.clock.advance(UPSTREAM_TIMEOUT + 0.01)
    m.sample()
    m.sup.tick()
    assert m.sup.mode == UPSTREAM_SILENT
    m.sample()
    assert m.sup.on_command(False) == SAFE
    assert m.sup.mode == UPSTREAM_SILENT  # an invalid command does not end the failsafe
    assert m.sup.tick() is False  # ... but it restarted the silence timer


# ------------------------------------------------------------------- silent failsafe
def _silent(m: Machine) -> None:
    m.active()
    m.clock.advance(UPSTREAM_TIMEOUT + 0.01)
    m.sample()
    assert m.sup.tick() is True


def test_silent_failsafe_serves_each_fresh_sample_once(m):
    _silent(m)
    assert m.sup.silent_failsafe_due()
    m.sup.on_silent_failsafe(True)
    for _ in range(3):  # the timer does not repeat it on the same sample
        m.clock.advance(FAILSAFE_PERIOD)
        assert not m.sup.silent_failsafe_due()
    m.sample()
    assert m.sup.silent_failsafe_due()


def test_silent_failsafe_with_a_fresh_state_waits_for_the_samples_not_its_timer(m):
    _silent(m)
    m.sup.on_silent_failsafe(True)
    assert m.sup.next_deadline() == pytest.approx(m.sup.x_rx + STATE_TIMEOUT)


def test_silent_failsafe_on_a_stale_state_repeats_at_its_period(m):
    _silent(m)
    m.clock.advance(STATE_TIMEOUT + 0.01)
    assert m.sup.silent_failsafe_due()
    m.sup.on_silent_failsafe(True)
    assert m.sup.next_deadline() == pytest.approx(m.clock.t + FAILSAFE_PERIOD)
    m.clock.advance(FAILSAFE_PERIOD - 1e-6)
    assert not m.sup.silent_failsafe_due()
    m.clock.advance(1e-6)
    assert m.sup.silent_failsafe_due()


def test_a_failed_silent_failsafe_write_is_retried_at_its_period(m):
    _silent(m)
    m.sup.on_silent_failsafe(False)
    t_fail = m.clock.t
    assert m.sup.next_deadline() == pytest.approx(t_fail + FAILSAFE_PERIOD)
    m.clock.advance(FAILSAFE_PERIOD / 2)
    assert not m.sup.silent_failsafe_due()  # the same sample, not before the period
    m.clock.t = t_fail + FAILSAFE_PERIOD
    assert m.sup.silent_failsafe_due()
    m.sup.on_silent_failsafe(True)
    assert not m.sup.silent_failsafe_due()  # served now


# ---------------------------------------------------------------------- failsafe route
def test_the_failsafe_command_is_filtered_once_per_fresh_sample(m):
    m.sample()
    assert m.sup.safe_route() == SAFE_FILTERED
    m.step()
    assert m.sup.safe_route() == HOLD
    m.sample()
    assert m.sup.safe_route() == SAFE_FILTERED


def test_the_failsafe_command_goes_out_raw_on_a_stale_state(m):
    m.sample()
    m.clock.advance(STATE_TIMEOUT + 1e-3)
    assert m.sup.safe_route() == SAFE_RAW


def test_the_failsafe_command_goes_out_raw_when_not_to_be_filtered():
    m = Machine(filter_safe_command=False)
    m.sample()
    assert m.sup.safe_route() == SAFE_RAW


# ------------------------------------------------------------------- engine readiness
def test_the_engine_starts_unready_and_a_step_makes_the_sample_done(m):
    assert not m.sup.engine_ready and m.sup.has_new_state()
    m.sample()
    m.sup.on_engine_reset()
    assert m.sup.engine_ready and m.sup.has_new_state()  # reset: no step on this sample yet
    assert not m.sup.stepped_on_latest()
    m.sup.on_step(False, False)
    assert not m.sup.has_new_state() and m.sup.stepped_on_latest()
    m.sup.on_write(True)
    assert m.sup.engine_ready  # a written command keeps it


@pytest.mark.parametrize(
    "event",
    ["plant_time_back", "engine_error", "raw_command", "write_failed", "new_certificate"],
)
def test_the_engine_restarts_after_what_its_observer_did_not_see(m, event):
    m.active()
    assert m.sup.on_command(True) == HOLD
    if event == "plant_time_back":  # the plant restarted: its clock begins again
        m.t_usec = 0
        assert m.sup.on_state(m.t_usec) is True
    elif event == "engine_error":
        m.sup.on_engine_error()
    elif event == "raw_command":  # a failsafe command the engine did not compute
        m.sup.on_raw_command()
    elif event == "write_failed":  # the observer assumed a command applied that was lost
        m.sup.on_write(False)
    else:  # a new latency window: a new engine
        m.sup.on_new_certificate()
    assert not m.sup.engine_ready
    assert m.sup.has_new_state() and not m.sup.stepped_on_latest()
    assert m.sup.on_command(True) == FILTER  # the same sample is stepped by a reset engine


def test_a_later_sample_is_not_a_plant_restart(m):
    assert m.sample() is False
    m.step()
    assert m.sample() is False
    assert m.sup.engine_ready


# ---------------------------------------------------------------- held-command steps
def test_no_held_steps_without_command_wait(m):
    m.active()
    m.sample()
    m.clock.advance(STATE_TIMEOUT / 2)
    assert m.sup.held_step() is None


def test_a_sample_without_its_command_is_stepped_after_command_wait():
    m = Machine(command_wait=0.004)
    m.active()
    m.sample()
    t_rx = m.clock.t
    assert m.sup.next_deadline() == pytest.approx(t_rx + 0.004)
    m.clock.t = t_rx + 0.004 - 1e-6
    assert m.sup.held_step() is None
    m.clock.t = t_rx + 0.004
    assert m.sup.held_step() == FILTER  # the policy's last command
    m.step()
    assert m.sup.held_step() is None  # stepped: nothing due until the next sample
    assert m.sup.next_deadline() == pytest.approx(t_rx + STATE_TIMEOUT)


def test_command_wait_is_in_vehicle_seconds():
    m = Machine(command_wait=0.004)
    m.active()
    m.sample(scale=10.0)  # a plant run 10x slower than real time
    t_rx = m.clock.t
    m.clock.t = t_rx + 0.039
    assert m.sup.held_step() is None
    m.clock.t = t_rx + 0.040
    assert m.sup.held_step() == FILTER


def test_a_held_step_after_an_invalid_command_is_the_failsafe():
    m = Machine(command_wait=0.004)
    m.active()
    m.sample()
    assert m.sup.on_command(False) == SAFE
    m.clock.advance(0.005)
    assert m.sup.held_step() == SAFE


def test_a_state_faster_than_the_control_rate_is_stepped_once_per_dt():
    m = Machine(command_wait=0.004)
    m.active()
    m.t_usec += int(0.5 * DT_USEC) - DT_USEC  # the next sample half a period after the step
    m.sample()
    m.clock.advance(0.005)
    assert not m.sup.sample_due() and m.sup.held_step() is None
    m.t_usec += int(0.45 * DT_USEC) - DT_USEC  # 0.95 dt after the step (>= 0.9 dt): due
    m.sample()
    m.clock.advance(0.005)
    assert m.sup.sample_due() and m.sup.held_step() == FILTER


def test_no_held_steps_outside_the_active_mode():
    m = Machine(command_wait=0.004)
    m.sample()
    m.clock.advance(0.005)
    assert m.sup.held_step() is None  # waiting: the policy has not started
    m.active()
    m.clock.advance(STATE_TIMEOUT + 0.01)
    m.sup.tick()
    assert m.sup.mode == STALE_STATE and m.sup.held_step() is None


# ------------------------------------------------------------------------ engine flags
def test_engine_flags_are_reported_once_per_change(m):
    m.sample()
    m.sup.on_engine_reset()
    assert m.sup.on_step(True, False) == [("infeasible", True)]
    assert m.sup.on_step(True, False) == []
    assert m.sup.on_step(True, True) == [("out_of_class", True)]
    assert m.sup.on_step(False, False) == [("infeasible", False), ("out_of_class", False)]
    assert not m.sup.infeasible and not m.sup.out_of_class


# ---------------------------------------------------------------------------- clock
def test_queries_read_the_injected_clock_unless_given_an_instant(m):
    m.sample()
    t_rx = m.clock.t
    assert m.sup.state_fresh()
    m.clock.advance(STATE_TIMEOUT + 1e-3)
    assert not m.sup.state_fresh()
    assert m.sup.state_fresh(t_rx + STATE_TIMEOUT)  # an explicit instant wins


def test_tunables_changed_at_run_time_take_effect(m):
    m.active()
    m.clock.advance(0.2)
    m.sample()
    m.sup.upstream_timeout = 0.1  # a PARAM_SET of UP_TIMEOUT
    assert m.sup.tick() is True


@pytest.mark.parametrize("dt", [0.0, -0.01, math.nan, math.inf])
def test_a_bad_control_period_is_refused_by_name(dt):
    with pytest.raises(ValueError, match="dt: expected a positive number"):
        Supervisor(dt, state_timeout=0.1, upstream_timeout=0.2, failsafe_period=0.01)


# ------------------------------------------------------------------ scheduled release
def scheduled(delay=0.01, late=0.012, **kw) -> Machine:
    m = Machine(**kw)
    m.sup.release_delay, m.sup.release_late = delay, late
    return m


def test_a_scheduled_command_is_released_at_the_read_plus_the_delay_not_before():
    m = scheduled()
    m.sample()
    read = m.clock.t - 0.0004
    m.t_usec += DT_USEC
    m.sup.on_state(m.t_usec, read=read)  # its bytes were read 0.4 ms before it was handled
    assert m.sup.on_command(True) == FILTER
    m.step()
    assert m.sup.schedule("u") == pytest.approx(read + 0.01)
    assert m.sup.next_deadline() == pytest.approx(read + 0.01)
    assert m.sup.due_releases(read + 0.01 - 1e-6) == []  # not before
    (r,) = m.sup.due_releases(read + 0.01)
    assert r.payload == "u" and r.latency == pytest.approx(0.01) and not r.late
    assert m.sup.pending_releases == 0 and m.sup.due_releases(read + 1.0) == []


def test_the_release_delay_is_in_vehicle_seconds():
    m = scheduled()
    m.sample(scale=10.0)  # a plant run 10x slower than real time
    t_read = m.clock.t
    m.sup.schedule("u")
    assert m.sup.due_releases(t_read + 0.099) == []
    (r,) = m.sup.due_releases(t_read + 0.100)
    assert r.latency == pytest.approx(0.01)


def test_a_release_past_the_windows_top_is_late():
    m = scheduled()
    m.sample()
    t_read = m.clock.t
    m.sup.schedule("u")
    (r,) = m.sup.due_releases(t_read + 0.0121)  # the loop woke 2.1 ms after the due time
    assert r.late and r.latency == pytest.approx(0.0121)


def test_releases_go_out_in_order_and_a_raw_command_drops_them():
    m = scheduled(delay=0.015, late=0.02)
    m.sample()
    t0 = m.clock.t
    m.sup.schedule("first")
    m.clock.advance(DT)
    m.sample()
    m.sup.schedule("second")
    assert m.sup.pending_releases == 2
    assert [r.payload for r in m.sup.due_releases(t0 + 0.015)] == ["first"]
    m.sup.schedule("third")
    assert m.sup.drop_releases() == 2 and m.sup.pending_releases == 0
    assert m.sup.due_releases(t0 + 1.0) == []


def test_an_immediate_release_schedules_nothing(m):
    assert not m.sup.scheduled
    m.active()
    with pytest.raises(RuntimeError, match="immediate"):
        m.sup.schedule("u")
    m.sup.release_delay = 0.0  # latency 0: immediate too
    assert not m.sup.scheduled
