"""The robust quadrotor filter's loop as deployed: the latency window and measurement error it
certifies commands for, and the boxes of true states (:mod:`dobcbf.loop_bounds`) each decision
starts from and leads to."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dobcbf._validate import check_finite_array, check_nonnegative
from dobcbf.loop_bounds import box_centre, command_start_box, next_measurement_box
from dobcbf.models import Quadrotor2D
from dobcbf.robust.certificate import BrakingCertificate


@dataclass(frozen=True)
class DeployedBoxes:
    """Per-rollout inputs of a deployed-loop decision (rows of ``(B, ...)`` arrays): the box the
    command starts from (``centre``, ``half``), the box of true states at the measurement
    (``meas_lo``, ``meas_hi``) and the two pending commands as ``(T, M)``, newest first."""

    centre: np.ndarray
    half: np.ndarray
    meas_lo: np.ndarray
    meas_hi: np.ndarray
    prev_t: np.ndarray
    prev_m: np.ndarray
    prev2_t: np.ndarray
    prev2_m: np.ndarray

    def rows(self, idx) -> DeployedBoxes:
        return DeployedBoxes(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


class DeployedLoop:
    """The loop a :class:`~dobcbf.robust.filter.RobustQuadrotorFilter` certifies its commands
    for: ``latency`` (s, at most ``2 dt``: two commands in the pipeline) with ``latency_min``
    (the window's lower end), ``state_error`` (per-state half-widths of the measurement error,
    ``None``: exact) and ``attitude_box_max`` (the largest attitude half-widths, rad and rad/s,
    of a box the next step must certify from). ``deployed``: latency or measurement error, so
    commands are certified from a box of states."""

    def __init__(
        self,
        model: Quadrotor2D,
        cert: BrakingCertificate,
        latency: float = 0.0,
        state_error=None,
        latency_min: float = 0.0,
        attitude_box_max=(0.03, 2.0),
    ):
        self.model, self.cert = model, cert
        self.latency = check_nonnegative("latency", latency)
        if self.latency > 2.0 * model.dt * (1 + 1e-12):
            raise ValueError(
                f"latency must be at most 2 dt = {2 * model.dt} s (two commands in the "
                f"pipeline), got {latency!r}"
            )
        self.latency_min = check_nonnegative("latency_min", latency_min)
        if self.latency_min > self.latency:
            raise ValueError(f"latency_min ({latency_min!r}) must not exceed latency ({latency!r})")
        self.window = (self.latency_min, self.latency)
        if state_error is None:
            self.state_error = None
        else:
            e = check_finite_array("state_error", state_error, (model.n,))
            if np.any(e < 0):
                raise ValueError(f"state_error must be >= 0 per state, got {e.tolist()}")
            self.state_error = e if np.any(e > 0) else None
        # Latency or measurement error: commands are certified from a box of states.
        self.deployed = self.latency > 0.0 or self.state_error is not None
        self.attitude_box_max = tuple(float(v) for v in attitude_box_max)
        if len(self.attitude_box_max) != 2 or min(self.attitude_box_max) <= 0:
            raise ValueError(
                "attitude_box_max must be two positive half-widths (rad, rad/s), "
                f"got {attitude_box_max!r}"
            )

    def disturbance_bounds(self):
        """The class as :mod:`dobcbf.loop_bounds` takes it: loss interval, drag, wind."""
        dc = self.cert.params.disturbance
        return 0.0, self.cert.lam_max, dc.drag_max, dc.wind_max

    def measured_box(self, x):
        """The box of true states a measurement ``x`` may come from."""
        e = 0.0 if self.state_error is None else self.state_error
        return x - e, x + e

    def start_box(self, lo, hi, pending):
        """The box the next command starts acting from, after the measurement box ``[lo, hi]``
        with ``pending`` (newest first) in the pipeline."""
        tm = [self.cert.inputs_to_tm(u) for u in pending]
        return command_start_box(self.model, lo, hi, tm, self.window, *self.disturbance_bounds())

    def command_box(self, x, pending):
        """Centre and half-widths of the box of true states at which the next command starts
        acting (:func:`dobcbf.loop_bounds.command_start_box`) for measurements ``x (..., 6)``;
        ``pending``: the last two returned commands, newest first."""
        return box_centre(*self.start_box(*self.measured_box(x), pending))

    def boxes(self, x, pending) -> DeployedBoxes:
        """What :func:`~dobcbf.robust.search.filter_inputs` needs to decide for measurements
        ``x (B, 6)`` (``pending``: two commands, newest first, each ``(2,)`` or ``(B, 2)``)."""
        x = np.asarray(x, float)
        lo, hi = self.measured_box(x)
        centre, half = box_centre(*self.start_box(lo, hi, pending))
        shape = x.shape[:-1] + (2,)
        t1, m1 = self.cert.inputs_to_tm(np.broadcast_to(pending[0], shape))
        t2, m2 = self.cert.inputs_to_tm(np.broadcast_to(pending[1], shape))
        return DeployedBoxes(centre, half, lo, hi, t1, m1, t2, m2)

    def lookahead_ok(self, boxes: DeployedBoxes, rows, thrust, moment, extra_axis: bool):
        """Whether, after ``(T, M)`` from the boxes' rows ``rows``, the box the *next* command
        will start from lies in ``S`` with its attitude half-widths within
        :attr:`attitude_box_max` (the premise under which the next step finds a certified input;
        checked numerically by the validity grid, as the ideal loop's)."""
        b = boxes.rows(rows)
        lo, hi, t1, m1, t2, m2 = b.meas_lo, b.meas_hi, b.prev_t, b.prev_m, b.prev2_t, b.prev2_m
        if extra_axis:
            lo, hi, t1, m1 = lo[:, None, :], hi[:, None, :], t1[:, None], m1[:, None]
            t2, m2 = t2[:, None], m2[:, None]
        cls, window, model = self.disturbance_bounds(), self.window, self.model
        held = [(t1, m1), (t2, m2)]
        n_lo, n_hi = next_measurement_box(model, lo, hi, (thrust, moment), held, window, *cls)
        se = 0.0 if self.state_error is None else self.state_error
        n_lo, n_hi = n_lo - se, n_hi + se
        pend = [(thrust, moment), (t1, m1)]
        cc, ee = box_centre(*command_start_box(model, n_lo, n_hi, pend, window, *cls))
        # The next step's own box grows from one measurement (the centre here), not from the
        # spread of all possible next measurements, which only the containment must cover.
        nc = 0.5 * (n_lo + n_hi)
        one = box_centre(*command_start_box(model, nc - se, nc + se, pend, window, *cls))[1]
        cap_th, cap_om = self.attitude_box_max
        small = (one[..., 2] <= cap_th) & (one[..., 5] <= cap_om)
        return small & self.cert.box_contains(cc, ee)
