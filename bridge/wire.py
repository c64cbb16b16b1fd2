"""Wire conventions shared by the bridge, the plant stub and the policy stub.

How a 2D model's state rides in 3D MAVLink messages (local NED, z down) and how its input rides
in ``HIL_ACTUATOR_CONTROLS`` and DroneCAN ``esc.RawCommand``. Both ends import this one module,
so the two sides of a link cannot disagree.

State (``ODOMETRY``: ``frame_id`` and ``child_frame_id`` both ``MAV_FRAME_LOCAL_NED``, so the
velocity is in local NED too):

- quadrotor ``[p_x, p_z, theta, v_x, v_z, omega]``: north = p_x, east = 0, down = -p_z,
  pitch = theta (nose up positive: thrust tilts towards -x, as in the model), pitch rate = omega,
  v_north = v_x, v_down = -v_z.
- unicycle ``[p_x, p_y, theta]``: north = p_x, east = p_y, yaw = theta (from north towards east),
  velocity = the measured ground velocity when known, NaN (MAVLink's "unknown") otherwise.

``HIL_STATE_QUATERNION`` carries the same through a flat-earth tangent plane at ``home``
(lat, lon in degrees, alt in metres); its integer fields quantise position to about 1 cm and
velocity to 1 cm/s.

Commands: ``HIL_ACTUATOR_CONTROLS.controls[i]`` in [0, 1] -> rotor thrust [0, u_max] (PX4's motor
range) for the quadrotor; in [-1, 1] -> [u_min, u_max] for the unicycle's (v, omega). RawCommand
(range [-8192, 8191], scaled by 8191) is what an ESC reads, a throttle: quadrotor one channel per
rotor, the throttle whose thrust is the rotor's (:class:`ThrustCurve`: thrust ~ throttle^2 above
the idle throttle by default, so zero thrust is the idle throttle, never a stopped motor while
armed); unicycle two differential-drive wheel speeds ``v -/+ omega * track / 2`` over the
largest wheel speed the input box allows.
"""

from __future__ import annotations

import math
import os

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from .dronecan_link import RAW_COMMAND_MAX  # noqa: E402

EARTH_RADIUS = 6378137.0  # WGS-84 equatorial radius, m
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home
# float32 controls of exactly the range ends may come back a hair outside: accepted, not clipped
_RANGE_TOLERANCE = 1e-6


def model_kind(model) -> str:
    name = type(model).__name__
    if name == "Quadrotor2D":
        return "quadrotor2d"
    if name == "Unicycle":
        return "unicycle"
    raise ValueError(f"no wire mapping for model {name}")


# ------------------------------------------------------------------------------------- state
def _quat_pitch(theta: float) -> list[float]:
    return [math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0]


def _quat_yaw(theta: float) -> list[float]:
    return [math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)]


def _planar_angles(q) -> tuple[float, float]:
    """(pitch, yaw) of a quaternion as full angles in (-pi, pi].

    Pitch is the body x axis's angle in the north-down plane, atan2 of the rotation matrix's
    entries rather than an asin of one of them: an asin folds at +-90 deg, so an inverted
    quadrotor would decode as upright. Yaw is the body x axis's heading in the north-east plane.
    """
    w, x, y, z = (float(v) for v in q)
    pitch = math.atan2(2 * (w * y - x * z), 1 - 2 * (y * y + z * z))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return pitch, yaw


def _nan3():
    return [math.nan] * 3


def state_to_ned(kind: str, x: np.ndarray, velocity=None):
    """(position NED, quaternion, velocity NED, body rates) for a model state."""
    if kind == "quadrotor2d":
        px, pz, th, vx, vz, om = (float(v) for v in x)
        return [px, 0.0, -pz], _quat_pitch(th), [vx, 0.0, -vz], [0.0, om, 0.0]
    px, py, th = (float(v) for v in x)
    vel = _nan3() if velocity is None else [float(velocity[0]), float(velocity[1]), 0.0]
    return [px, py, 0.0], _quat_yaw(th), vel, [math.nan, math.nan, math.nan]


def encode_odometry(kind: str, x, time_usec: int, velocity=None):
    pos, q, vel, rates = state_to_ned(kind, np.asarray(x, float), velocity)
    nan21 = [math.nan] * 21
    return mavlink2.MAVLink_odometry_message(
        time_usec,
        mavlink2.MAV_FRAME_LOCAL_NED,
        mavlink2.MAV_FRAME_LOCAL_NED,
        *pos,
        q,
        *vel,
        *rates,
        nan21,
        nan21,
        0,
        mavlink2.MAV_ESTIMATOR_TYPE_NAIVE,
        100,
    )


def encode_hil_state_quaternion(kind: str, x, time_usec: int, home=DEFAULT_HOME, velocity=None):
    pos, q, vel, rates = state_to_ned(kind, np.asarray(x, float), velocity)
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(pos[0] / EARTH_RADIUS)
    lon = lon0 + math.degrees(pos[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    alt = alt0 - pos[2]
    vel_cm = [0 if math.isnan(v) else int(round(max(-32767, min(32767, v * 100)))) for v in vel]
    rates = [0.0 if math.isnan(r) else r for r in rates]
    return mavlink2.MAVLink_hil_state_quaternion_message(
        time_usec,
        q,
        *rates,
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1000)),
        *vel_cm,
        0,
        0,
        0,
        0,
        0,
    )


class StateDecoder:
    """Turns ODOMETRY / HIL_STATE_QUATERNION into a model state.

    Decodes the full pitch (quadrotor) or heading (unicycle) angle and keeps it continuous across
    the quaternion's +-pi wrap (the model's angle is not wrapped and the observer differentiates
    it), and rejects messages it cannot use with a
    ValueError saying why.
    """

    def __init__(self, kind: str, home=DEFAULT_HOME):
        self.kind = kind
        self.home = home
        self._last_angle: float | None = None

    def reset(self) -> None:
        self._last_angle = None

    def _continuous(self, angle: float) -> float:
        if self._last_angle is not None:
            angle = self._last_angle + math.remainder(angle - self._last_angle, 2 * math.pi)
        self._last_angle = angle
        return angle

    def decode(self, msg) -> tuple[np.ndarray, int]:
        """(state, time_usec) of a state message."""
        t = msg.get_type()
        if t == "ODOMETRY":
            if msg.frame_id != mavlink2.MAV_FRAME_LOCAL_NED:
                raise ValueError(f"ODOMETRY frame_id {msg.frame_id} is not MAV_FRAME_LOCAL_NED")
            if msg.child_frame_id != mavlink2.MAV_FRAME_LOCAL_NED:
                raise ValueError(
                    f"ODOMETRY child_frame_id {msg.child_frame_id} is not MAV_FRAME_LOCAL_NED "
                    "(velocity must be in local NED)"
                )
            pos = [msg.x, msg.y, msg.z]
            vel = [msg.vx, msg.vy, msg.vz]
            rates = [msg.rollspeed, msg.pitchspeed, msg.yawspeed]
            q = msg.q
        elif t == "HIL_STATE_QUATERNION":
            lat0, lon0, alt0 = self.home
            north = math.radians(msg.lat * 1e-7 - lat0) * EARTH_RADIUS
            east = math.radians(msg.lon * 1e-7 - lon0) * EARTH_RADIUS * math.cos(math.radians(lat0))
            down = alt0 - msg.alt * 1e-3
            pos = [north, east, down]
            vel = [msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01]
            rates = [msg.rollspeed, msg.pitchspeed, msg.yawspeed]
            q = msg.attitude_quaternion
        else:
            raise ValueError(f"{t} is not a state message")
        pitch, yaw = _planar_angles(q)
        if not (math.isfinite(pitch) and math.isfinite(yaw)):
            raise ValueError(f"{t} holds a non-finite attitude quaternion {list(q)}")
        # the model's angle is not wrapped and the observer differentiates it: keep it continuous
        angle = self._continuous(pitch if self.kind == "quadrotor2d" else yaw)
        if self.kind == "quadrotor2d":
            x = [float(pos[0]), -pos[2], angle, float(vel[0]), -vel[2], float(rates[1])]
        else:
            x = [float(pos[0]), float(pos[1]), angle]
        if not all(map(math.isfinite, x)):  # on the floats: numpy's per-call cost is most of it
            raise ValueError(f"{t} holds non-finite values for the model state: {x}")
        return np.array(x), int(msg.time_usec)


# ----------------------------------------------------------------------------------- commands
class ThrustCurve:
    """Normalised rotor thrust f in [0, 1] <-> ESC throttle in [idle, 1] (PX4's THR_MDL_FAC model).

    With s = (throttle - idle) / (1 - idle), f = (1 - k) s + k s^2: ``k`` = ``quadratic`` = 1 is
    a fixed-pitch propeller (thrust ~ rpm^2, rpm ~ throttle), 0 a linear ESC. Zero thrust is the
    idle throttle (the motors spin while armed); throttles below idle give no thrust.
    """

    def __init__(self, quadratic: float = 1.0, idle: float = 0.05):
        if not (math.isfinite(quadratic) and 0.0 <= quadratic <= 1.0):
            raise ValueError(f"thrust curve quadratic share must be in [0, 1], got {quadratic!r}")
        if not (math.isfinite(idle) and 0.0 <= idle < 0.5):
            raise ValueError(f"idle throttle must be in [0, 0.5), got {idle!r}")
        self.k = float(quadratic)
        self.idle = float(idle)

    def throttle(self, f):
        """Throttle in [idle, 1] for normalised thrust ``f`` (clipped to [0, 1])."""
        f = np.clip(np.asarray(f, float), 0.0, 1.0)
        k = self.k
        # the root of k s^2 + (1 - k) s - f = 0 in [0, 1], in its cancellation-free form (the
        # denominator is 0 only for k = 1 and f = 0, whose root is 0)
        den = (1.0 - k) + np.sqrt((1.0 - k) ** 2 + 4.0 * k * f)
        s = np.divide(2.0 * f, den, out=np.zeros_like(f), where=den > 0.0)
        return self.idle + (1.0 - self.idle) * s

    def throttle_of(self, f: float) -> float:
        """:meth:`throttle` of one float, in plain floats (the bridge's per-command path: numpy's
        per-call cost on two values is most of the time); the same operations, the same result."""
        f = min(max(float(f), 0.0), 1.0)  # as np.clip (NaN stays NaN)
        k = self.k
        den = (1.0 - k) + math.sqrt((1.0 - k) ** 2 + 4.0 * k * f)
        s = 2.0 * f / den if den > 0.0 else 0.0
        return self.idle + (1.0 - self.idle) * s

    def thrust(self, throttle):
        """Normalised thrust for ``throttle`` (below idle: 0)."""
        t = np.clip(np.asarray(throttle, float), 0.0, 1.0)
        s = np.clip((t - self.idle) / (1.0 - self.idle), 0.0, 1.0)
        return (1.0 - self.k) * s + self.k * s * s


class ActuatorMap:
    """Model input <-> HIL_ACTUATOR_CONTROLS and RawCommand for one model."""

    def __init__(self, model, wheel_track: float = 0.3, thrust_curve: ThrustCurve | None = None):
        self.kind = model_kind(model)
        self.m = int(model.m)
        self.u_min = np.asarray(model.u_min, float)
        self.u_max = np.asarray(model.u_max, float)
        self.curve = thrust_curve if thrust_curve is not None else ThrustCurve()
        # the same bounds as plain floats, for the per-command conversions
        self._lo_f = [float(v) for v in self.u_min]
        self._hi_f = [float(v) for v in self.u_max]
        if self.kind == "quadrotor2d":
            self.control_range = (0.0, 1.0)
        else:
            self.control_range = (-1.0, 1.0)
            if not (math.isfinite(wheel_track) and wheel_track > 0):
                raise ValueError(
                    f"wheel_track must be a positive number of metres, got {wheel_track}"
                )
            self.wheel_track = float(wheel_track)
            half = 0.5 * self.wheel_track
            v_abs = np.max(np.abs([self.u_min[0], self.u_max[0]]))
            w_abs = np.max(np.abs([self.u_min[1], self.u_max[1]]))
            self.max_wheel_speed = float(v_abs + w_abs * half)

    # HIL_ACTUATOR_CONTROLS ---------------------------------------------------
    def controls_to_input(self, controls) -> np.ndarray:
        """Raise ValueError (naming the channel) for NaN/inf or out-of-range controls."""
        lo, hi = self.control_range
        c = [float(v) for v in list(controls)[: self.m]]  # plain floats: one call per command
        if len(c) != self.m:
            raise ValueError(f"expected {self.m} controls, got {len(c)}")
        for i, v in enumerate(c):
            if not math.isfinite(v):
                raise ValueError(f"controls[{i}] is {v}")
            if v < lo - _RANGE_TOLERANCE or v > hi + _RANGE_TOLERANCE:
                raise ValueError(f"controls[{i}] = {v:.6g} outside [{lo:g}, {hi:g}]")
        u = []
        for v, u_lo, u_hi in zip(c, self._lo_f, self._hi_f):
            v = min(max(v, lo), hi)  # only the float32 tolerance above can be clipped here
            u.append(u_lo + (v - lo) / (hi - lo) * (u_hi - u_lo))
        return np.array(u)

    def target_controls_to_input(self, group: int, controls) -> np.ndarray:
        """SET_ACTUATOR_CONTROL_TARGET (MAVSDK ``offboard.set_actuator_control``): group 0,
        every channel in [-1, 1] as PX4's actuator controls (-1 = output minimum, 1 = maximum):
        quadrotor rotor thrust [0, u_max], unicycle (v, omega) as HIL_ACTUATOR_CONTROLS."""
        if group != 0:
            raise ValueError(f"SET_ACTUATOR_CONTROL_TARGET group {group}: only group 0 drives")
        if self.kind == "unicycle":
            return self.controls_to_input(controls)
        c = [float(v) for v in list(controls)[: self.m]]
        for i, v in enumerate(c):
            if not math.isfinite(v):
                raise ValueError(f"controls[{i}] is {v}")
            if not -1 - _RANGE_TOLERANCE <= v <= 1 + _RANGE_TOLERANCE:
                raise ValueError(f"controls[{i}] = {v:.6g} outside [-1, 1]")
        return self.controls_to_input([min(max((v + 1.0) / 2.0, 0.0), 1.0) for v in c])

    def input_to_controls(self, u) -> list[float]:
        lo, hi = self.control_range
        u = np.asarray(u, float)
        span = np.where(self.u_max > self.u_min, self.u_max - self.u_min, 1.0)
        c = lo + (u - self.u_min) / span * (hi - lo)
        out = [0.0] * 16
        out[: self.m] = [float(v) for v in c]
        return out

    def hil_actuator_controls(self, u, time_usec: int, flags: int = 0):
        return mavlink2.MAVLink_hil_actuator_controls_message(
            time_usec,
            self.input_to_controls(u),
            mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
            flags,
        )

    # DroneCAN RawCommand -----------------------------------------------------
    def input_to_raw(self, u) -> list[int]:
        """RawCommand counts for input ``u``, in plain floats (once per command): the array
        formulas' results (``np.clip``, ``np.rint``: half to even) at a fifth of their cost."""
        u = u.tolist() if isinstance(u, np.ndarray) else [float(v) for v in u]
        if self.kind == "quadrotor2d":  # the ESC's throttle for each rotor's thrust
            scaled = [self.curve.throttle_of(v / hi) for v, hi in zip(u, self._hi_f)]
        else:
            v, om = u
            half, top = 0.5 * self.wheel_track, self.max_wheel_speed
            scaled = [(v - om * half) / top, (v + om * half) / top]
        return [round(min(max(s, -1.0), 1.0) * RAW_COMMAND_MAX) for s in scaled]

    def raw_to_input(self, raw) -> np.ndarray:
        r = np.asarray(list(raw), float)
        if r.shape != (self.m,):
            raise ValueError(f"expected {self.m} RawCommand channels, got {r.size}")
        scaled = r / RAW_COMMAND_MAX
        if self.kind == "quadrotor2d":
            return np.clip(self.curve.thrust(scaled) * self.u_max, self.u_min, self.u_max)
        left, right = scaled * self.max_wheel_speed
        v = 0.5 * (left + right)
        om = (right - left) / self.wheel_track
        return np.clip(np.array([v, om]), self.u_min, self.u_max)


def build_model(name: str, dt: float = 0.0):
    """The shipped model called ``name`` (``quadrotor2d`` or ``unicycle``); ``dt`` > 0 overrides
    its control period (the observer's sampling time follows it)."""
    from dobcbf.models import Quadrotor2D, Unicycle

    kwargs = {"dt": float(dt)} if dt and dt > 0 else {}
    if name == "quadrotor2d":
        return Quadrotor2D(**kwargs)
    if name == "unicycle":
        return Unicycle(**kwargs)
    raise ValueError(f"unknown model {name!r}; choose quadrotor2d or unicycle")


def default_safe_command(model) -> np.ndarray:
    """Hover thrust on every rotor (quadrotor) / zero speeds (unicycle)."""
    if model_kind(model) == "quadrotor2d":
        return np.full(model.m, float(model.hover_thrust))
    return np.zeros(model.m)
