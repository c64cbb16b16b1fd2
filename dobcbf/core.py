"""The compiled filter core (``libdobcbf_core``, built by ``pip install``) behind the Python
filter interface: ``reset(x0)``, ``step(x, u_rl) -> (u_safe, info)``, ``certified_set(x)``.

ctypes, no extra dependency. The C core is the same code as the FMUs (``fmu_src/``); the numpy
filters of :mod:`dobcbf.filter` and :mod:`dobcbf.robust` stay the reference, and
``tests/test_core_backend.py`` checks that both agree. The parameters come from a built
reference filter (:func:`from_reference`), so defaults, validation and error messages are the
Python ones; anything the core does not implement raises ``ValueError`` naming it, so a caller
can fall back to the Python filter.
"""

from __future__ import annotations

import ctypes
import inspect
import math
import os
import struct
import sys
import time
import weakref
from pathlib import Path

import numpy as np

from dobcbf._validate import check_finite_array
from dobcbf.robust.filter import LOOP_ARGUMENTS

try:  # CoreFilter.step's fast path (dobcbf/_stepper.c), built by pip install with the core
    from dobcbf import _stepper
except ImportError:  # e.g. sources on PYTHONPATH without an install: the ctypes path alone
    _stepper = None

# Overrides where the library is loaded from (e.g. a build/fmu/libdobcbf_core.so).
LIBRARY_ENV = "DOBCBF_CORE_LIBRARY"
LIBRARY_NAME = "libdobcbf_core" + (".dylib" if sys.platform == "darwin" else ".so")
ABI = 5  # DOBCBF_CORE_ABI of fmu_src/src/dobcbf_core.h
MODEL_CODES = {"Unicycle": 1, "Quadrotor2D": 2}
CONFIG_CODES = {"paper": 1, "nominal": 2, "robust": 3}
STATUS_NAMES = ("unchanged", "solved", "infeasible_relaxed", "solver_failed", "out_of_class")
# The core's finite stand-in for the reference's slack = inf (no input keeps the envelope).
SLACK_OUTSIDE_ENVELOPE = 1e300
# The channels the C core estimates the disturbance on (the shipped models' own).
CORE_CHANNELS = {"Unicycle": (0, 1), "Quadrotor2D": (3, 4, 5)}
# for_model keywords the core implements, per configuration (robust: RobustParams fields too).
PAPER_KEYS = frozenset(
    ["a", "T", "l_d", "b_d", "theta", "bound", "substeps", "P"]  # observer and QP
    + ["margin", "look_ahead", "gamma", "power"]  # barriers
)
# The robust quadrotor's loop (RobustQuadrotorFilter keywords, DobcbfCoreLoop fields).
LOOP_KEYS = LOOP_ARGUMENTS
ROBUST_EXTRA_KEYS = frozenset(("P", "observer", *LOOP_KEYS))

_dbl = ctypes.c_double
_int = ctypes.c_int
# CoreFilter.step's fast path: names bound once.
_NDARRAY, _F64, _INF, _perf_counter = np.ndarray, np.dtype(np.float64), math.inf, time.perf_counter


class _Barrier(ctypes.Structure):
    _fields_ = [
        ("kind", _int),
        ("center", _dbl * 2),
        ("radius", _dbl),
        ("look_ahead", _dbl),
        ("gain1", _dbl),
        ("gain_last", _dbl),
        ("power_last", _dbl),
    ]


class _Robust(ctypes.Structure):
    _fields_ = [
        ("facets", _int),
        ("alpha_rot", _dbl),
        ("tilt_max", _dbl),
        ("a_brake", _dbl),
        ("tau", _dbl),
        ("brake_thrusts", _dbl * 2),
        ("drag_speed_margin", _dbl),
        ("rot_thrust_factor", _dbl),
        ("bisection_steps", _int),
        ("refine_rounds", _int),
        ("integration_margin", _dbl),
        ("loss_intervals", _int),
        ("thrust_loss_max", _dbl),
        ("drag_max", _dbl),
        ("wind_max", _dbl * 2),
    ]


class _UniRobust(ctypes.Structure):
    _fields_ = [
        ("slip_max", _dbl),
        ("margin", _dbl),
        ("turn_rate", _dbl),
        ("grid", _int),
        ("bisection_steps", _int),
        ("n_obstacles", _int),
        ("obstacles", (_dbl * 3) * 8),
    ]


class _Loop(ctypes.Structure):
    _fields_ = [
        ("latency", _dbl),
        ("latency_min", _dbl),
        ("state_error", _dbl * 6),
        ("attitude_box_max", _dbl * 2),
        ("monitor_steps", _int),
        ("recovery", _int),
    ]


class CoreParams(ctypes.Structure):
    """Mirror of ``DobcbfCoreParams`` (sizes checked against the library at load)."""

    _fields_ = [
        ("abi", _int),
        ("model", _int),
        ("config", _int),
        ("mass", _dbl),
        ("inertia", _dbl),
        ("arm_length", _dbl),
        ("gravity", _dbl),
        ("safe_radius", _dbl),
        ("dt", _dbl),
        ("observer", _int),
        ("obs_a", _dbl),
        ("obs_T", _dbl),
        ("obs_substeps", _int),
        ("theta", _dbl * 6),
        ("gamma", _dbl * 6),
        ("n_barriers", _int),
        ("barriers", _Barrier * 8),
        ("P", _dbl * 4),
        ("u_min", _dbl * 2),
        ("u_max", _dbl * 2),
        ("robust", _Robust),
        ("uni", _UniRobust),
        ("loop", _Loop),
    ]


class CoreOutput(ctypes.Structure):
    """Mirror of ``DobcbfCoreOutput``."""

    _fields_ = [
        ("u_safe", _dbl * 2),
        ("d_hat", _dbl * 6),
        ("h", _dbl * 8),
        ("n_h", _int),
        ("bound", _dbl),
        ("slack", _dbl),
        ("margin", _dbl),
        ("solve_us", _dbl),
        ("status", _int),
        ("n_rows", _int),
        ("A", _dbl * 16),
        ("b", _dbl * 8),
        ("in_class", _int),
        ("out_of_class", _int),
        ("loss_lo", _dbl),
        ("loss_hi", _dbl),
    ]


# The scalars of a step's output, in one struct.unpack_from (fewer Python-level reads per step
# than one attribute per field).
OUTPUT_SCALARS = (
    "bound",
    "slack",
    "margin",
    "solve_us",
    "status",
    "in_class",
    "out_of_class",
    "loss_lo",
    "loss_hi",
)


def _scalar_reader(struct_type, names) -> struct.Struct:
    """A ``struct.Struct`` reading the scalar fields ``names`` of ``struct_type`` (in layout
    order) from a buffer of it at offset 0."""
    codes = {ctypes.sizeof(_dbl): "d", ctypes.sizeof(_int): "i"}
    fields = dict(struct_type._fields_)
    fmt, pos = "=", 0
    for name in names:
        desc, size = getattr(struct_type, name), ctypes.sizeof(fields[name])
        if desc.offset < pos or fields[name] not in (_dbl, _int):
            raise TypeError(f"{name}: not a scalar after the previous field")
        fmt += "x" * (desc.offset - pos) + codes[size]
        pos = desc.offset + size
    return struct.Struct(fmt)


_READ_OUTPUT = _scalar_reader(CoreOutput, OUTPUT_SCALARS)


def library_path() -> Path:
    """Where the core is loaded from: ``$DOBCBF_CORE_LIBRARY``, else next to this module."""
    override = os.environ.get(LIBRARY_ENV)
    return Path(override) if override else Path(__file__).resolve().parent / LIBRARY_NAME


_LIB: ctypes.CDLL | None = None


def load_library() -> ctypes.CDLL:
    """The core, loaded once and checked against these mirrors (ABI and struct sizes)."""
    global _LIB
    if _LIB is not None:
        return _LIB
    path = library_path()
    if not path.is_file():
        raise FileNotFoundError(
            f"the compiled filter core {path} is missing: reinstall the package "
            f"(pip install -e .) or point {LIBRARY_ENV} at a built {LIBRARY_NAME}"
        )
    lib = ctypes.CDLL(str(path))
    vp = ctypes.c_void_p
    lib.dobcbf_core_abi.restype = _int
    lib.dobcbf_core_params_size.restype = ctypes.c_size_t
    lib.dobcbf_core_output_size.restype = ctypes.c_size_t
    lib.dobcbf_core_create.restype = vp
    lib.dobcbf_core_create.argtypes = [ctypes.POINTER(CoreParams), ctypes.c_char_p, ctypes.c_size_t]
    lib.dobcbf_core_destroy.restype = None
    lib.dobcbf_core_destroy.argtypes = [vp]
    lib.dobcbf_core_reset.restype = _int
    lib.dobcbf_core_reset.argtypes = [vp, vp, vp]
    lib.dobcbf_core_step.restype = _int
    lib.dobcbf_core_step.argtypes = [vp, vp, vp, vp]
    lib.dobcbf_core_set_applied.restype = _int
    lib.dobcbf_core_set_applied.argtypes = [vp, vp]
    lib.dobcbf_core_certified.restype = _int
    lib.dobcbf_core_certified.argtypes = [vp, vp, vp]
    lib.dobcbf_core_step_batch.restype = _int
    lib.dobcbf_core_step_batch.argtypes = [vp, _int, vp, vp, vp, vp, vp, vp, vp]
    lib.dobcbf_core_bind.restype = _int
    lib.dobcbf_core_bind.argtypes = [vp, vp, vp, vp]
    lib.dobcbf_core_step_bound.restype = _int
    lib.dobcbf_core_step_bound.argtypes = [vp]
    found = (lib.dobcbf_core_abi(), lib.dobcbf_core_params_size(), lib.dobcbf_core_output_size())
    want = (ABI, ctypes.sizeof(CoreParams), ctypes.sizeof(CoreOutput))
    if found != want:
        raise RuntimeError(
            f"{path} does not match dobcbf.core (ABI, params, output sizes {found} != {want}): "
            "rebuild it (pip install -e .)"
        )
    _LIB = lib
    return lib


def _unsupported(what: str) -> ValueError:
    return ValueError(f"the compiled core does not support {what}; use backend='python'")


def _params_from_reference(filt) -> tuple[CoreParams, str]:
    """The core's parameters of a built Python filter, and its configuration name."""
    from dobcbf.barriers import KeepInDisc, KeepOutDisc
    from dobcbf.filter import DobCbfFilter
    from dobcbf.models import Quadrotor2D, Unicycle
    from dobcbf.observer import DisturbanceObserver
    from dobcbf.robust import RobustQuadrotorFilter
    from dobcbf.unicycle_robust import RobustUnicycleFilter

    if type(filt) not in (DobCbfFilter, RobustQuadrotorFilter, RobustUnicycleFilter):
        raise _unsupported(f"the filter {type(filt).__name__}")
    model = filt.model
    if type(model) not in (Unicycle, Quadrotor2D):
        raise _unsupported(f"the model {type(model).__name__} (only Unicycle, Quadrotor2D)")
    name = type(model).__name__
    if tuple(model.disturbance_channels) != CORE_CHANNELS[name]:
        raise _unsupported(f"disturbance channels {model.disturbance_channels}")
    p = CoreParams()
    p.abi, p.model, p.dt = ABI, MODEL_CODES[name], float(model.dt)
    if name == "Quadrotor2D":
        p.mass, p.inertia, p.arm_length = model.mass, model.inertia, model.arm_length
        p.gravity, p.safe_radius = model.gravity, model.safe_radius
    P = getattr(filt, "P", np.eye(2))  # the unicycle's robust decision has no weight
    p.P[:] = [float(v) for v in np.asarray(P, float).ravel()]
    p.u_min[:] = [float(v) for v in model.u_min]
    p.u_max[:] = [float(v) for v in model.u_max]
    obs = filt.observer
    if obs is not None:
        if type(obs) is not DisturbanceObserver:
            raise _unsupported(f"the observer {type(obs).__name__}")
        if obs.theta_vector is None or obs.gamma_vector is None:
            raise _unsupported("a scalar (norm) observer bound such as bound='lemma'")
        p.observer, p.obs_a, p.obs_T, p.obs_substeps = 1, obs.a, obs.T, obs.substeps
        p.theta[: model.n] = [float(v) for v in obs.theta_vector]
        p.gamma[: model.n] = [float(v) for v in obs.gamma_vector]
    if type(filt) is RobustUnicycleFilter:
        _uni_params(filt, p)
        return p, "robust"
    if type(filt) is RobustQuadrotorFilter:
        lp = p.loop
        lp.latency, lp.latency_min = filt.latency, filt.latency_min
        if filt.state_error is not None:
            lp.state_error[:] = [float(v) for v in filt.state_error]
        lp.attitude_box_max[:] = [float(v) for v in filt.attitude_box_max]
        lp.monitor_steps, lp.recovery = filt.monitor_steps, int(filt.recovery)
        rp, dc = filt.params, filt.params.disturbance
        r = p.robust
        for f, _ in _Robust._fields_:
            if f not in ("brake_thrusts", "thrust_loss_max", "drag_max", "wind_max"):
                setattr(r, f, getattr(rp, f))
        if len(rp.brake_thrusts) != 2:
            raise _unsupported(f"{len(rp.brake_thrusts)} brake_thrusts (exactly 2)")
        r.brake_thrusts[:] = [float(v) for v in rp.brake_thrusts]
        r.thrust_loss_max, r.drag_max = dc.thrust_loss_max, dc.drag_max
        r.wind_max[:] = [float(v) for v in dc.wind_max]
        p.config = CONFIG_CODES["robust"]
        return p, "robust"
    if type(filt) is not DobCbfFilter:
        raise _unsupported(f"the filter {type(filt).__name__}")
    if len(filt.barriers) > 8:
        raise _unsupported(f"{len(filt.barriers)} barriers (at most 8)")
    p.n_barriers = len(filt.barriers)
    for k, bar in enumerate(filt.barriers):
        c = p.barriers[k]
        ks = bar.class_k
        if any(g.gain is None for g in ks):
            raise _unsupported("a callable class-K function (power laws only)")
        if type(bar) is KeepOutDisc and name == "Unicycle":
            if list(bar.pos) != [0, 1] or bar.heading != 2:
                raise _unsupported("a keep-out disc on other state indices")
            c.kind, c.look_ahead = 0, bar.look_ahead
        elif type(bar) is KeepInDisc and name == "Quadrotor2D":
            if list(bar.pos) != [0, 1] or list(bar.vel) != [3, 4] or ks[0].power != 1.0:
                raise _unsupported("a keep-in disc on other states or with a nonlinear phi_1")
            c.kind, c.gain1 = 1, ks[0].gain
        else:
            raise _unsupported(f"the barrier {type(bar).__name__} on {name}")
        c.center[:] = [float(v) for v in bar.center]
        c.radius, c.gain_last, c.power_last = bar.radius, ks[-1].gain, ks[-1].power
    config = "nominal" if obs is None else "paper"
    p.config = CONFIG_CODES[config]
    return p, config


def _uni_params(filt, p: CoreParams) -> None:
    """The robust unicycle's fields of ``p`` (:class:`RobustUnicycleFilter`)."""
    obst = np.asarray(filt.model.obstacles, float)
    if len(obst) > 8:
        raise _unsupported(f"{len(obst)} obstacles (at most 8)")
    u = p.uni
    u.slip_max, u.margin, u.turn_rate = filt.slip_max, filt.margin, filt.turn_rate
    u.grid, u.bisection_steps = int(round(math.sqrt(len(filt.grid)))), filt.bisection_steps
    u.n_obstacles = len(obst)
    for k, row in enumerate(obst):
        u.obstacles[k][:] = [float(v) for v in row]
    p.loop.latency, p.loop.latency_min = filt.latency, filt.latency_min
    p.loop.state_error[:3] = [float(v) for v in filt.state_error]
    p.config = CONFIG_CODES["robust"]


# The robust unicycle's attributes a CoreFilter copies from its reference.
UNI_KEYS = (
    "slip_max",
    "margin",
    "turn_rate",
    "kappa",
    "latency",
    "latency_min",
    "state_error",
    "grid",
    "bisection_steps",
    "centres",
    "radii",
)


class CoreFilter:
    """A shipped filter configuration stepped by the compiled core.

    Same interface as the reference it was built from (:class:`dobcbf.filter.DobCbfFilter` or
    :class:`dobcbf.robust.RobustQuadrotorFilter`): ``reset(x0)``, ``step(x, u_rl) -> (u_safe,
    info)`` with the same ``info`` keys (``h``, ``d_hat``, ``bound``, ``intervened``, ``slack``,
    ``status``, ``solve_us``, ``step_us``, and ``rows`` or, robust, ``margin`` and the class
    monitor's ``disturbance_in_class``, ``out_of_class``, ``thrust_loss_interval``) and
    ``certified_set(x)``. The robust quadrotor runs the loop as deployed (``latency``,
    ``latency_min``, ``state_error``: commands certified from the box of states they may start
    from, with the look-ahead) and the class monitor with its recovery mode (status
    ``"out_of_class"``). ``solve_us`` is the C step (observer, rows, QP or certificate);
    ``step_us`` the whole Python call. ``reference`` is the Python filter the parameters came
    from (never stepped; ``None`` in a copy). A copy or unpickled filter must be ``reset``.
    """

    backend = "c"

    def __init__(self, reference):
        params, config = _params_from_reference(reference)
        self.reference = reference
        self.model = reference.model
        self.P = getattr(reference, "P", None)
        self.config = config
        self._kind = "rows" if config != "robust" else ("quad" if self.model.n == 6 else "uni")
        if self._kind == "uni":
            for k in UNI_KEYS:
                setattr(self, k, getattr(reference, k))
            self.deployed = bool(self.latency > 0 or np.any(self.state_error > 0))
        elif config == "robust":
            self.cert, self.params = reference.cert, reference.params
            self.candidates = reference.candidates
            for k in LOOP_KEYS + ("deployed",):
                setattr(self, k, getattr(reference, k))
            self.hover = np.full(self.model.m, self.model.hover_thrust)
        else:
            self.barriers = reference.barriers
        self._params = params
        self._open()

    def _open(self) -> None:
        lib = load_library()
        err = ctypes.create_string_buffer(512)
        handle = lib.dobcbf_core_create(ctypes.byref(self._params), err, len(err))
        if not handle:
            raise ValueError(f"compiled core: {err.value.decode()}")
        self._lib, self._handle = lib, handle
        self._finalizer = weakref.finalize(self, lib.dobcbf_core_destroy, handle)
        n, m = self.model.n, self.model.m
        self._n, self._m = n, m
        self._x = (_dbl * n)()
        self._u = (_dbl * m)()
        self._out = CoreOutput()
        self._x_ptr = ctypes.addressof(self._x)
        self._u_ptr = ctypes.addressof(self._u)
        self._out_ptr = ctypes.addressof(self._out)
        # step writes x and u_rl into these buffers and calls the core with one argument
        if lib.dobcbf_core_bind(handle, self._x_ptr, self._u_ptr, self._out_ptr) != 0:
            raise RuntimeError("compiled core: dobcbf_core_bind refused the step buffers")
        self._handle_arg = ctypes.c_void_p(handle)
        self._step_fn = lib.dobcbf_core_step_bound
        self._shape_x, self._shape_u = (n,), (m,)
        self._x_view = np.frombuffer(self._x, float)
        self._u_in_view = np.frombuffer(self._u, float)
        # numpy views of the output struct, copied into each info
        buf, off = self._out, CoreOutput
        self._u_view = np.frombuffer(buf, float, m, CoreOutput.u_safe.offset)
        self._d_view = np.frombuffer(buf, float, n, CoreOutput.d_hat.offset)
        n_h = {"quad": 2, "uni": 1}.get(self._kind, self._params.n_barriers)
        self._h_view = np.frombuffer(buf, float, n_h, off.h.offset)
        k = self._params.n_barriers
        self._a_view = np.frombuffer(buf, float, k * m, off.A.offset).reshape(k, m)
        self._b_view = np.frombuffer(buf, float, k, off.b.offset)
        self._robust = self._kind == "quad"  # the quadrotor's certificate and class monitor
        self._fast = self._fast_step(n_h, k)

    def _fast_step(self, n_h: int, n_rows: int):
        """The extension's step for this instance, or ``None`` without the extension."""
        if _stepper is None:
            return None
        if _stepper.ABI != ABI:
            raise RuntimeError(
                f"dobcbf._stepper was built for core ABI {_stepper.ABI}, not {ABI}: rebuild it "
                "(pip install -e .)"
            )
        stepper = _stepper.Stepper(
            step_address=ctypes.cast(self._lib.dobcbf_core_step, ctypes.c_void_p).value,
            core=self._handle,
            out=self._out_ptr,
            out_owner=self._out,
            n=self._n,
            m=self._m,
            n_h=n_h,
            n_rows=n_rows,
            kind={"rows": 0, "quad": 1, "uni": 2}[self._kind],
            status_names=STATUS_NAMES,
        )
        return stepper.step

    _STATIC = (
        "model",
        "P",
        "config",
        "_kind",
        "cert",
        "params",
        "barriers",
        "candidates",
        "hover",
        "deployed",
        *LOOP_KEYS,
        *UNI_KEYS,
    )

    def __getstate__(self):
        # The reference holds piqp solvers (not picklable): a copy keeps the parameters only.
        state = {k: getattr(self, k) for k in self._STATIC if hasattr(self, k)}
        state["_params"] = bytes(self._params)
        return state

    def __setstate__(self, state):
        params = CoreParams.from_buffer_copy(state.pop("_params"))
        self.__dict__.update(state)
        self.reference, self._params = None, params
        self._open()

    def _applied_ptr(self, u_applied):
        """``u_applied`` as the C argument (``None``: NULL, the actuators hold hover)."""
        if u_applied is None:
            return None, None
        u = check_finite_array("u_applied", u_applied, (self._m,))
        buf = (_dbl * self._m)(*u.tolist())
        return buf, ctypes.addressof(buf)

    def reset(self, x0, u_applied=None) -> None:
        """Start a run at ``x0`` (fresh observer, class monitor cleared); ``u_applied``: the
        command the actuators hold at ``x0`` (robust quadrotor with latency: it acts until the
        first returned command arrives; default hover)."""
        x0 = check_finite_array("x0", x0, (self._n,))
        self._x[:] = x0.tolist()
        _keep, ptr = self._applied_ptr(u_applied)
        self._lib.dobcbf_core_reset(self._handle, self._x_ptr, ptr)

    def step(self, x, u_rl):
        """One filter step: ``(u_safe, info)`` as the reference's ``step``.

        C-contiguous float64 arrays of the right shapes go to the core as they are, through the
        extension (:mod:`dobcbf._stepper`) where it is built; anything else through
        :meth:`_step_ctypes`, whose checks name the argument. The core refuses a non-finite
        value, and the error names the argument."""
        fast = self._fast
        if fast is not None:
            result = fast(x, u_rl)
            if result.__class__ is tuple:
                return result
            if result is not None:
                self._raise(result, x, u_rl)
        return self._step_ctypes(x, u_rl)

    def _step_ctypes(self, x, u_rl):
        """:meth:`step` through ctypes: the inputs copied into the core's bound buffers (a
        float64 array of the right shape as it is, anything else through the checks of
        ``reset``), the info built in Python. The same result as the extension's."""
        t0 = _perf_counter()
        if type(x) is _NDARRAY and x.dtype is _F64 and x.shape == self._shape_x:
            self._x_view[...] = x
        else:
            self._x_view[...] = check_finite_array("x", x, self._shape_x)
        if type(u_rl) is _NDARRAY and u_rl.dtype is _F64 and u_rl.shape == self._shape_u:
            self._u_in_view[...] = u_rl
        else:
            self._u_in_view[...] = check_finite_array("u_rl", u_rl, self._shape_u)
        rc = self._step_fn(self._handle_arg)
        if rc != 0:
            self._raise(rc, x, u_rl)
        bound, slack, margin, solve_us, st, in_class, out_of_class, loss_lo, loss_hi = (
            _READ_OUTPUT.unpack_from(self._out)
        )
        u_safe = self._u_view.copy()
        if self._robust:
            return u_safe, {
                "h": self._h_view.copy(),
                "d_hat": self._d_view.copy(),
                "bound": bound,
                "intervened": st != 0,
                "slack": _INF if slack >= SLACK_OUTSIDE_ENVELOPE else slack,
                "status": STATUS_NAMES[st],
                "solve_us": solve_us,
                "margin": margin,
                "disturbance_in_class": in_class != 0,
                "out_of_class": out_of_class != 0,
                "thrust_loss_interval": (loss_lo, loss_hi) if in_class else None,
                "step_us": (_perf_counter() - t0) * 1e6,
            }
        info = {
            "h": self._h_view.copy(),
            "d_hat": self._d_view.copy(),
            "bound": bound,
            "intervened": st != 0,
            "slack": _INF if slack >= SLACK_OUTSIDE_ENVELOPE else slack,
            "status": STATUS_NAMES[st],
            "solve_us": solve_us,
        }
        if self._kind == "uni":
            info["margin"] = margin
        else:
            info["rows"] = (self._a_view.copy(), self._b_view.copy())
        info["step_us"] = (_perf_counter() - t0) * 1e6
        return u_safe, info

    def _raise(self, rc: int, x, u_rl):
        if rc == -1:
            raise RuntimeError(f"{type(self).__name__}.step called before reset(x0)")
        if rc == -2:
            bad = "x" if not np.all(np.isfinite(np.asarray(x, float))) else "u_rl"
            raise ValueError(f"{bad} must be finite, got {x if bad == 'x' else u_rl!r}")
        if rc == -3:
            raise FloatingPointError(f"the filter rows overflow at x = {np.asarray(x).tolist()}")
        raise RuntimeError(f"compiled core step failed with code {rc}")

    def set_applied(self, u) -> None:
        """The command actually applied since the last ``step``, if it was not the returned
        ``u_safe`` (a saturated actuator, a failsafe): the next observer update uses it."""
        u = check_finite_array("u", u, (self._m,))
        buf = (_dbl * self._m)(*u.tolist())
        if self._lib.dobcbf_core_set_applied(self._handle, ctypes.addressof(buf)) != 0:
            raise RuntimeError("set_applied needs a step since the last reset(x0)")

    def certified_set(self, x, u_applied=None) -> bool:
        """As the reference: robust, ``x`` in ``{W <= rho, E <= 0}`` (deployed loop: the box the
        next command starts from, ``u_applied`` held, default hover, lies in it and some input
        is certified from it); paper / nominal, every ``h(x) >= 0`` and the first step's rows
        feasible (decided by the core's exact QP)."""
        x = check_finite_array("x", x, (self._n,))
        buf = (_dbl * self._n)(*x.tolist())
        _keep, ptr = self._applied_ptr(u_applied)
        return self._lib.dobcbf_core_certified(self._handle, ctypes.addressof(buf), ptr) == 1

    def certified_mask(self, xs, u_applied=None) -> np.ndarray:
        """:meth:`certified_set` of a batch ``(B, n)``."""
        xs = np.asarray(xs, float)
        return np.array([self.certified_set(x, u_applied) for x in xs], bool)

    def sample_certified(self, rng, size: int = 1, **ranges) -> np.ndarray:
        """Robust only: the reference's sampler over the same certificate, kept where
        :meth:`certified_set` holds (the deployed loop's smaller set)."""
        from dobcbf.robust.sampling import sample_certified_states, sample_kept

        if self._kind == "uni":  # the reference's arena sampler, decided by the core
            m = self.model

            def draw_poses(missing):
                n = 4 * missing + 16
                return np.column_stack(
                    [
                        rng.uniform(m.x_min[0], m.x_max[0], n) * 0.9,
                        rng.uniform(m.x_min[1], m.x_max[1], n) * 0.9,
                        rng.uniform(-math.pi, math.pi, n),
                    ]
                )

            return sample_kept(draw_poses, self.certified_mask, size)
        if not self._robust:
            raise AttributeError("sample_certified exists for the robust configuration only")
        if not self.deployed:
            return sample_certified_states(self.cert, rng, size, **ranges)
        return sample_kept(
            lambda missing: sample_certified_states(self.cert, rng, max(4 * missing, 16), **ranges),
            self.certified_mask,
            size,
            "; narrow the ranges",
        )

    def first_step_rows(self, x):
        """Paper / nominal: the first step's rows after ``reset(x)``, by the reference."""
        if self.reference is None:
            raise AttributeError("first_step_rows needs the reference (not kept by a copy)")
        return self.reference.first_step_rows(x)


def _destroy_all(lib, handles) -> None:
    for h in handles:
        if h:
            lib.dobcbf_core_destroy(h)


class CoreBatch:
    """``n`` instances of one compiled filter configuration stepped together, one C call per
    step for the whole batch (``dobcbf_core_step_batch``): a sweep's rollouts, each with its own
    observer, actuator pipeline and class monitor, exactly as ``n`` :class:`CoreFilter` would
    step them.

    ``filt``: a :class:`CoreFilter` or a reference filter it is built from (kept as
    :attr:`filter`, e.g. for ``sample_certified``). ``reset(x0 (n, nx), u_applied=None)``;
    ``step(x (n, nx), u_rl (n, m)) -> (u_safe (n, m), status (n,) names, slack (n,))`` as
    :func:`dobcbf.robust.filter_inputs` returns them (slack ``inf`` outside the envelope), and
    the class monitor of that step in :attr:`in_class` and :attr:`out_of_class` (bool ``(n,)``).
    Bad input raises before any instance steps, naming the rollout.
    """

    backend = "c"

    def __init__(self, filt, n: int):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        core = filt if isinstance(filt, CoreFilter) else from_reference(filt)
        self.filter, self.model, self.n = core, core.model, int(n)
        self._nx, self._m = core.model.n, core.model.m
        lib = load_library()
        err = ctypes.create_string_buffer(512)
        handles = (ctypes.c_void_p * self.n)()
        self._finalizer = weakref.finalize(self, _destroy_all, lib, handles)
        for i in range(self.n):
            h = lib.dobcbf_core_create(ctypes.byref(core._params), err, len(err))
            if not h:
                raise ValueError(f"compiled core: {err.value.decode()}")
            handles[i] = h
        self._lib, self._handles = lib, handles
        self._u = np.zeros((self.n, self._m))
        self._status = np.zeros(self.n, np.intc)
        self._slack = np.zeros(self.n)
        self._flags = np.zeros(self.n, np.intc)
        self._failed = _int(-1)
        self.in_class = np.ones(self.n, bool)
        self.out_of_class = np.zeros(self.n, bool)
        self._is_reset = False

    def _rows(self, name: str, value, width: int) -> np.ndarray:
        a = np.ascontiguousarray(value, dtype=float)
        if a.shape != (self.n, width):
            raise ValueError(f"{name} must have shape ({self.n}, {width}), got {a.shape}")
        return a

    def _finite_rows(self, name: str, value, width: int) -> np.ndarray:
        a = self._rows(name, value, width)
        bad = np.nonzero(~np.all(np.isfinite(a), 1))[0]
        if bad.size:
            raise ValueError(f"{name} of rollout {bad[0]} must be finite, got {a[bad[0]].tolist()}")
        return a

    def reset(self, x0, u_applied=None) -> None:
        """Start every instance's run: row ``i`` of ``x0`` for instance ``i``; ``u_applied``
        (``(m,)`` for all or ``(n, m)``, default ``None``: hover / zero as
        :meth:`CoreFilter.reset`) the command its actuators hold."""
        x0 = self._finite_rows("x0", x0, self._nx)
        if u_applied is not None:
            u = np.asarray(u_applied, float)
            u = u if u.ndim == 2 else np.tile(u, (self.n, 1))
            u_applied = self._finite_rows("u_applied", u, self._m)
        x_buf, u_buf = (_dbl * self._nx)(), (_dbl * self._m)()
        for i, h in enumerate(self._handles):
            x_buf[:] = x0[i].tolist()
            ptr = None
            if u_applied is not None:
                u_buf[:] = u_applied[i].tolist()
                ptr = ctypes.addressof(u_buf)
            self._lib.dobcbf_core_reset(h, ctypes.addressof(x_buf), ptr)
        self._is_reset = True

    def step(self, x, u_rl):
        """One filter step of every instance: ``(u_safe, status, slack)``."""
        if not self._is_reset:
            raise RuntimeError("CoreBatch.step called before reset(x0)")
        x = self._rows("x", x, self._nx)
        u_rl = self._rows("u_rl", u_rl, self._m)
        out = (self._u, self._status, self._slack, self._flags)
        rc = self._lib.dobcbf_core_step_batch(
            ctypes.addressof(self._handles),
            self.n,
            x.ctypes.data,
            u_rl.ctypes.data,
            *(a.ctypes.data for a in out),
            ctypes.byref(self._failed),
        )
        if rc != 0:
            self._raise(rc, self._failed.value, x, u_rl)
        self.in_class = (self._flags & 1) != 0
        self.out_of_class = (self._flags & 2) != 0
        slack = np.where(self._slack >= SLACK_OUTSIDE_ENVELOPE, math.inf, self._slack)
        return self._u.copy(), _STATUS_ARRAY[self._status], slack

    def _raise(self, rc: int, i: int, x, u_rl):
        if rc == -2:
            bad, row = ("x", x[i]) if not np.all(np.isfinite(x[i])) else ("u_rl", u_rl[i])
            raise ValueError(f"{bad} of rollout {i} must be finite, got {row.tolist()}")
        if rc == -3:
            raise FloatingPointError(
                f"the filter rows overflow at rollout {i}, x = {x[i].tolist()} (the rollouts "
                f"before it have stepped)"
            )
        raise RuntimeError(f"compiled core batch step failed with code {rc} at rollout {i}")


_STATUS_ARRAY = np.array(STATUS_NAMES, dtype=object)


def from_reference(filt) -> CoreFilter:
    """The compiled twin of a built Python filter (``DobCbfFilter.for_model(...)``);
    ``ValueError`` naming what the core does not implement (custom barriers or models, scalar
    observer bounds, a GP filter, ...)."""
    return CoreFilter(filt)


def make_core_filter(model, config: str | None = None, **params) -> CoreFilter:
    """``DobCbfFilter.for_model(model, config, **params)`` stepped by the compiled core.

    ``ValueError`` for a keyword the core does not implement (e.g. a paper-configuration
    keyword it does not know), naming it, and for everything :func:`from_reference` refuses;
    the caller may then use the Python filter.
    """
    from dobcbf.filter import DobCbfFilter
    from dobcbf.models import Quadrotor2D, Unicycle
    from dobcbf.robust import RobustParams

    if (
        config == "robust"
        and isinstance(model, Quadrotor2D)
        or (config is None and isinstance(model, Quadrotor2D))
    ):
        known = ROBUST_EXTRA_KEYS | set(RobustParams.__dataclass_fields__)
    elif config == "robust" and isinstance(model, Unicycle):  # RobustUnicycleFilter's keywords
        known = {
            "slip_max",
            "margin",
            "turn_rate",
            "latency_min",
            "grid",
            "bisection_steps",
            "observer",
        }
    else:
        known = PAPER_KEYS
    unknown = set(params) - known - {"latency", "state_error", "backend"}
    if unknown:
        raise _unsupported(f"the parameter(s) {', '.join(sorted(unknown))}")
    kwargs = dict(params)
    if "backend" in inspect.signature(DobCbfFilter.for_model).parameters:
        kwargs["backend"] = "python"  # the reference itself, never the core again
    return from_reference(DobCbfFilter.for_model(model, config=config, **kwargs))
