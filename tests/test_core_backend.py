"""The compiled core (``dobcbf.core``, ``libdobcbf_core``) is the numpy reference filter.

Lock-step closed loops: the plant runs on the reference's command, both filters see the same
measurement, and the core's observer is told the command actually applied
(``set_applied``), so every step compares the two filters on identical inputs rather than two
trajectories drifting apart. Tolerance: ``|c - r| <= 1e-9 max(1, |r|)`` on every output that
is pure arithmetic (barrier values, ``d_hat``, bound, the QP rows, status, the robust
decision); the two agree to ~1e-12 there (summation order). The one exception is a QP's
solution: the core solves it exactly (active set), the reference with piqp, an interior-point
method stopping at ``eps_abs = 1e-10`` on unit-scaled rows (it may sit 1e-10 outside a row,
below the exact optimum), and with a 1e-8 regularisation in its relaxation stage, so there the
claim is that the core's answer is never worse (row violation; objective within 1e-9
relative) and close (1e-7 solved, 1e-5 relaxed, both relative). The robust quadrotor decides
without a QP, so there every output agrees to 1e-9, the class monitor's included, also in the
loop as deployed (latency window, known latency, measurement error) and out of class.
"""

from __future__ import annotations

import copy
import ctypes
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dobcbf.barriers import AutodiffBarrier
from dobcbf.controllers import (
    QuadrotorOutward,
    QuadrotorPdTracker,
    RandomCommand,
    UnicycleAdversarial,
)
from dobcbf.core import (
    CoreFilter,
    CoreOutput,
    CoreParams,
    from_reference,
    library_path,
    load_library,
    make_core_filter,
)
from dobcbf.deployed import delayed_step, measure
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step
from dobcbf.robust import robust_filter

STEPS = 10_000
TOL = 1e-9  # relative where |value| > 1
QP_SOLVED_TOL = 1e-7  # piqp's accuracy on a solved QP (seen: 1.2e-8)
QP_RELAXED_TOL = 1e-5  # piqp's regularised relaxation stage (seen: 1e-6)
DT = Quadrotor2D().dt
SE = (1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2)  # measurement error per state


def _close(a, b, tol=TOL) -> float:
    """Worst ``|a - b| / max(1, |b|)`` (equal infinities count as 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    same_inf = np.isinf(a) & (a == b)
    with np.errstate(invalid="ignore"):  # inf - inf where both are inf: masked below
        err = np.where(same_inf, 0.0, np.abs(a - b) / np.maximum(1.0, np.abs(b)))
    return float(np.max(err, initial=0.0))


CONFIGS = {
    "unicycle-paper": (lambda: Unicycle(), "paper"),
    "unicycle-robust": (lambda: Unicycle(), "robust"),
    "quadrotor-paper": (lambda: Quadrotor2D(wind=(0.5, 1.0)), "paper"),
    "quadrotor-nominal": (lambda: Quadrotor2D(wind=(0.5, 1.0)), "nominal"),
    "quadrotor-robust": (lambda: Quadrotor2D(), "robust"),
}


def _start(model, rng):
    if model.n == 3:
        return np.array([*rng.uniform(-3.0, 3.0, 2), rng.uniform(-math.pi, math.pi)])
    p = rng.uniform(-0.5, 0.5, 2) + [0.0, 0.3]
    return np.array([*p, rng.uniform(-0.3, 0.3), *rng.uniform(-1, 1, 2), rng.uniform(-2, 2)])


def _objective(P, u, u_rl):
    d = u - u_rl
    return float(d @ P @ d)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_core_equals_reference_over_random_closed_loops(name):
    make_model, config = CONFIGS[name]
    model = make_model()
    rng = np.random.default_rng(7)
    core = make_core_filter(model, config)
    ref = DobCbfFilter.for_model(model, config=config)
    if model.n == 3:
        controllers = [RandomCommand(model, 1), UnicycleAdversarial(model)]
    else:
        controllers = [RandomCommand(model, 1), QuadrotorPdTracker(model), QuadrotorOutward(model)]
    worst, statuses, steps = {}, {}, 0
    while steps < STEPS:
        x = _start(model, rng)
        ctrl = controllers[rng.integers(len(controllers))]
        core.reset(x)
        ref.reset(x)
        for k in range(200):
            u_rl = np.asarray(ctrl(k * model.dt, x), float)
            u_c, ic = core.step(x, u_rl)
            u_r, ir = ref.step(x, u_rl)
            core.set_applied(u_r)
            st = ir["status"]
            statuses[st] = statuses.get(st, 0) + 1
            assert set(ic) == set(ir)
            assert ic["status"] == st and ic["intervened"] == ir["intervened"], (x, u_rl)
            for key in ("h", "d_hat", "bound"):
                worst[key] = max(worst.get(key, 0.0), _close(ic[key], ir[key]))
            if "rows" in ir:
                worst["rows"] = max(
                    worst.get("rows", 0.0),
                    _close(ic["rows"][0], ir["rows"][0]),
                    _close(ic["rows"][1], ir["rows"][1]),
                )
            if "out_of_class" in ir:
                _same_monitor(ic, ir, worst)
            if config == "robust" or st == "unchanged":
                worst["u"] = max(worst.get("u", 0.0), _close(u_c, u_r))
                worst["slack"] = max(worst.get("slack", 0.0), _close(ic["slack"], ir["slack"]))
            else:
                A, b = ir["rows"]
                scale = max(1.0, float(np.abs(A).max()))
                viol_c = max(0.0, -float(np.min(A @ u_c + b)))
                viol_r = max(0.0, -float(np.min(A @ u_r + b)))
                # the policy relaxes every row by s* + 1e-9 (1 + s*), and no input beats s*
                assert viol_c <= viol_r + TOL * (1.0 + viol_r) + 1e-12 * scale, (x, u_rl)
                if st == "solved":  # never a worse optimum, and close to piqp's
                    obj_r = _objective(ref.P, u_r, u_rl)
                    assert _objective(ref.P, u_c, u_rl) <= obj_r + TOL * (1.0 + obj_r)
                    assert _close(u_c, u_r) <= QP_SOLVED_TOL, (x, u_rl, u_c, u_r)
                else:
                    assert _close(u_c, u_r) <= QP_RELAXED_TOL, (x, u_rl, u_c, u_r)
                    assert _close(ic["slack"], ir["slack"]) <= QP_RELAXED_TOL
            steps += 1
            x = simulate_step(model, x, u_r)
            if not np.all(np.isfinite(x)) or np.any((x < model.x_min) | (x > model.x_max)):
                break  # a new run (the reference's piqp fails on states far outside)
    assert max(worst.values()) <= TOL, worst
    assert min(statuses.get(s, 0) for s in ("unchanged", "solved", "infeasible_relaxed")) >= 20


def _same_monitor(ic, ir, worst) -> None:
    """The class monitor's keys agree: flags exactly, the loss interval to 1e-9."""
    for key in ("disturbance_in_class", "out_of_class"):
        assert type(ic[key]) is bool and ic[key] == ir[key], key
    li, lc = ir["thrust_loss_interval"], ic["thrust_loss_interval"]
    assert (li is None) == (lc is None), (li, lc)
    if li is not None:
        worst["loss"] = max(worst.get("loss", 0.0), _close(lc, li))


# The robust quadrotor as deployed: loop keywords, the plant's thrust-loss range, run length.
DEPLOYED = {
    "latency-window": ({"latency": DT}, (0.0, 0.25), 200),
    "latency-known": ({"latency": DT, "latency_min": DT}, (0.0, 0.25), 200),
    "state-error": ({"state_error": SE}, (0.0, 0.25), 200),
    "both": ({"latency": DT, "state_error": SE}, (0.0, 0.25), 200),
    "out-of-class": ({}, (0.45, 0.45), 60),
    "out-of-class-latency": ({"latency": DT}, (0.45, 0.45), 60),
    "out-of-class-state-error": ({"state_error": SE}, (0.45, 0.45), 60),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DEPLOYED))
def test_robust_core_equals_reference_in_the_loop_as_deployed(name):
    """10,000 random closed-loop steps of the plant with the latency drawn in the filter's
    window and measurements within state_error (``dobcbf.deployed``), each run with its own
    member of the class (out of class: 45 % thrust loss); both filters see the same
    measurement. Every output agrees to 1e-9; in class the monitor never latches, out of class
    it latches (and stays latched until reset) and the recovery mode takes over, in both."""
    loop, loss_range, run_steps = DEPLOYED[name]
    ref = robust_filter(Quadrotor2D(), **loop)
    core = make_core_filter(Quadrotor2D(), "robust", **loop)
    assert core.deployed == ref.deployed == bool(loop)
    lat_lo, lat_hi = ref.latency_min, ref.latency
    se = ref.state_error
    rng = np.random.default_rng(21)
    nominal = Quadrotor2D()
    controllers = [
        RandomCommand(nominal, 1),
        QuadrotorPdTracker(nominal),
        QuadrotorOutward(nominal),
        lambda t, x: np.array([2.0, 0.0]),  # a flip command
    ]
    worst, statuses, steps, latched_runs = {}, {}, 0, 0
    while steps < STEPS:
        plant = Quadrotor2D(
            thrust_loss=rng.uniform(*loss_range),
            drag=rng.uniform(0.0, 0.3),
            wind=tuple(rng.uniform(-1.0, 1.0, 2)),
        )
        latency = rng.uniform(lat_lo, lat_hi)
        x = ref.sample_certified(rng, 1, speed=0.5, tilt=0.2, rate=1.0)[0]
        u0 = np.full(2, nominal.hover_thrust) + rng.uniform(-0.1, 0.1, 2)
        ref.reset(x, u0)
        core.reset(x, u0)
        assert core.certified_set(x, u0) == ref.certified_set(x, u0)
        ctrl = controllers[rng.integers(len(controllers))]
        cmds, latched = [u0, u0, u0], False
        for k in range(run_steps):
            y = measure(x, se, rng)
            u_rl = np.asarray(ctrl(k * DT, y), float)
            u_r, ir = ref.step(y, u_rl)
            u_c, ic = core.step(y, u_rl)
            st = ir["status"]
            statuses[st] = statuses.get(st, 0) + 1
            assert set(ic) == set(ir)
            assert ic["status"] == st and ic["intervened"] == ir["intervened"], (k, y, u_rl)
            _same_monitor(ic, ir, worst)
            assert ir["out_of_class"] or not latched  # latched until reset
            latched = ir["out_of_class"]
            for key in ("h", "d_hat", "bound", "margin", "slack"):
                worst[key] = max(worst.get(key, 0.0), _close(ic[key], ir[key]))
            worst["u"] = max(worst.get("u", 0.0), _close(u_c, u_r))
            steps += 1
            cmds = [u_r, cmds[0], cmds[1]]
            x = delayed_step(plant, x[None], [c[None] for c in cmds], latency)[0]
            if not np.all(np.isfinite(x)) or np.any(np.abs(x) > [3, 3, 4, 20, 20, 200]):
                break
        latched_runs += latched
    assert max(worst.values()) <= TOL, worst
    if loss_range[0] > 0.25:  # out of class: the monitor trips and recovery acts, in most runs
        assert statuses.get("out_of_class", 0) >= STEPS // 2, statuses
        assert latched_runs >= 20, latched_runs
    else:
        assert min(statuses.get(s, 0) for s in ("unchanged", "solved")) >= 20, statuses
        # in class the monitor stays quiet, with measurement error too (its tolerance)
        assert statuses.get("out_of_class", 0) == 0, statuses


@pytest.mark.slow
@pytest.mark.parametrize(
    "loop",
    [{"latency": 0.2}, {"latency": 0.2, "latency_min": 0.1, "state_error": (0.01, 0.01, 0.01)}],
    ids=["latency", "window-and-error"],
)
def test_robust_unicycle_core_equals_reference_in_the_loop_as_deployed(loop):
    """The robust unicycle (stopping backup) as deployed: 10,000 closed-loop steps from
    certified starts, the latency drawn in the window, measurements within state_error; every
    output agrees to 1e-9."""
    model = Unicycle()
    ref = DobCbfFilter.for_model(model, "robust", backend="python", **loop)
    core = make_core_filter(model, "robust", **loop)
    assert core.backend == "c" and core.deployed
    rng = np.random.default_rng(5)
    controllers = [RandomCommand(model, 1), UnicycleAdversarial(model)]
    se = ref.state_error if np.any(ref.state_error) else None
    worst, statuses, steps = {}, {}, 0
    while steps < STEPS:
        x = ref.sample_certified(rng, 1)[0]
        u0 = rng.uniform(model.u_min, model.u_max)
        ref.reset(x, u0)
        core.reset(x, u0)
        assert core.certified_set(x, u0) == ref.certified_set(x, u0)
        ctrl, lat = controllers[rng.integers(2)], rng.uniform(ref.latency_min, ref.latency)
        cmds = [u0, u0, u0]
        for k in range(100):
            y = measure(x, se, rng)
            u_rl = np.asarray(ctrl(k * model.dt, y), float)
            u_r, ir = ref.step(y, u_rl)
            u_c, ic = core.step(y, u_rl)
            assert set(ic) == set(ir) and ic["status"] == ir["status"], (k, y, u_rl)
            statuses[ir["status"]] = statuses.get(ir["status"], 0) + 1
            for key in ("h", "d_hat", "bound", "margin", "slack"):
                worst[key] = max(worst.get(key, 0.0), _close(ic[key], ir[key]))
            worst["u"] = max(worst.get("u", 0.0), _close(u_c, u_r))
            steps += 1
            cmds = [u_r, cmds[0], cmds[1]]
            x = delayed_step(model, x[None], [c[None] for c in cmds], lat)[0]
    assert max(worst.values()) <= TOL, worst
    assert min(statuses.get(s, 0) for s in ("unchanged", "solved")) >= 20, statuses


def test_the_robust_loop_parameters_reach_the_core():
    """The loop keywords are the reference's (defaults, checks and messages), and the core
    refuses what its own check refuses, by name."""
    core = make_core_filter(Quadrotor2D(), latency=DT, state_error=SE, monitor_steps=5)
    assert core.deployed and core.latency == DT and core.monitor_steps == 5
    assert core._params.loop.monitor_steps == 5 and core._params.loop.recovery == 1
    with pytest.raises(ValueError, match="latency must be at most"):
        make_core_filter(Quadrotor2D(), latency=3 * DT)
    with pytest.raises(ValueError, match="latency_min"):
        make_core_filter(Quadrotor2D(), latency=0.005, latency_min=DT)
    params = CoreParams.from_buffer_copy(bytes(core._params))
    params.loop.monitor_steps = 0  # past the Python check: the C one names it too
    err = ctypes.create_string_buffer(256)
    assert not load_library().dobcbf_core_create(ctypes.byref(params), err, len(err))
    assert b"monitor_steps" in err.value


@pytest.mark.parametrize("name", ["latency-window", "both"])
def test_the_deployed_certified_set_agrees_with_the_reference(name):
    loop = DEPLOYED[name][0]
    ref = robust_filter(Quadrotor2D(), **loop)
    core = make_core_filter(Quadrotor2D(), **loop)
    rng = np.random.default_rng(4)
    xs = np.column_stack(
        [
            rng.uniform(-0.9, 0.9, (300, 2)),
            rng.uniform(-0.3, 0.3, 300),
            rng.uniform(-1.5, 1.5, (300, 2)),
            rng.uniform(-3, 3, 300),
        ]
    )
    u = np.array([0.9, 1.1])
    want = ref.certified_mask(xs, u)
    got = np.array([core.certified_set(x, u) for x in xs])
    assert 20 <= want.sum() <= len(xs) - 20, want.sum()
    assert np.array_equal(got, want)
    assert np.array_equal(core.certified_mask(xs[:50]), ref.certified_mask(xs[:50]))


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_certified_set_agrees_with_the_reference(name):
    make_model, config = CONFIGS[name]
    model = make_model()
    core = make_core_filter(model, config)
    ref = DobCbfFilter.for_model(model, config=config)
    rng = np.random.default_rng(3)
    xs = rng.uniform(model.x_min, model.x_max, (400, model.n))
    if model.n == 6:
        xs[:, :2] = rng.uniform(-0.9, 0.9, (400, 2))
        xs[:, 2:] *= 0.3
    got = np.array([core.certified_set(x) for x in xs])
    want = np.array([ref.certified_set(x) for x in xs])
    assert 20 <= got.sum() <= len(xs) - 20, got.sum()  # both answers occur
    assert np.array_equal(got, want)


def test_the_package_finds_its_compiled_core():
    path = library_path()
    assert path.is_file() and path.parent.name == "dobcbf", path
    filt = make_core_filter(Quadrotor2D())
    assert filt.config == "robust" and filt.backend == "c"
    filt.reset(np.zeros(6))
    u, info = filt.step(np.zeros(6), np.full(2, 0.2))
    assert info["status"] in ("unchanged", "solved") and np.all(np.isfinite(u))


@pytest.mark.slow
def test_a_fresh_install_builds_and_finds_its_core(tmp_path):
    """A wheel built from a copy of the sources (no core in it) carries the core and the step
    extension, and the package imported from where that wheel was installed loads both next
    to itself."""
    root = Path(__file__).resolve().parents[1]
    src = tmp_path / "src"
    skip = shutil.ignore_patterns("__pycache__", "libdobcbf_core.*", "_stepper.*.so")
    for name in ("dobcbf", "sim", "bridge", "fmu_src"):
        shutil.copytree(root / name, src / name, ignore=skip)
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy(root / name, src / name)
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    # no build isolation: the build requirements are installed here (the test stays offline)
    wheels = tmp_path / "wheels"
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", wheels, src], check=True
    )
    (wheel,) = wheels.glob("dobcbf-*.whl")
    assert "none-any" not in wheel.name  # a platform wheel: it holds a binary
    site = tmp_path / "site"
    subprocess.run(
        [*pip, "install", "--no-deps", "--no-index", "--target", site, wheel], check=True
    )
    code = (
        "import numpy as np, dobcbf.core as c; from dobcbf.models import Quadrotor2D;"
        "f = c.make_core_filter(Quadrotor2D()); f.reset(np.zeros(6));"
        "print(c.library_path()); print(f.step(np.zeros(6), np.full(2, 0.2))[1]['status']);"
        "print(c._stepper.__file__ if f._fast else None);"
        "import dobcbf.parameters as p; print(p.default('DobCbfQuadrotor2D', 'robust.tilt_max'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "DOBCBF_CORE_LIBRARY"}
    env["PYTHONPATH"] = str(site)
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=tmp_path,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    assert Path(out[0]) == site / "dobcbf" / "libdobcbf_core.so"
    assert out[1] in ("unchanged", "solved")
    assert Path(out[2]).parent == site / "dobcbf"  # the step's fast path too
    assert Path(out[2]).name.startswith("_stepper.")
    assert float(out[3]) == 0.55  # the FMU variable table travels with the package


def test_bad_input_is_refused_by_name():
    filt = make_core_filter(Unicycle())
    with pytest.raises(RuntimeError, match="before reset"):
        filt.step(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="x0 must have shape"):
        filt.reset(np.zeros(4))
    filt.reset(np.array([-2.5, -2.5, 0.0]))
    with pytest.raises(ValueError, match="x must be finite"):
        filt.step(np.array([np.nan, 0.0, 0.0]), np.zeros(2))
    with pytest.raises(ValueError, match="u_rl must have shape"):
        filt.step(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="u_rl must be finite"):
        filt.step([-2.5, -2.5, 0.0], [0.0, math.inf])
    u, info = filt.step([-2.5, -2.5, 0.0], [0.5, 0.0])  # still usable, lists accepted
    assert np.all(np.isfinite(u))


def test_step_reads_any_array_like_as_float64_and_never_broadcasts():
    """The step's fast path (a float64 array of the right shape) and its checked path (lists,
    other dtypes, strided views) decide alike; a shape that numpy would broadcast is refused."""
    x = np.array([0.25, 0.125, 0.0625, 0.75, -0.375, 1.0])  # exact in float32 too
    u = np.array([0.875, 0.125])  # pushes outward: the filter intervenes
    variants = [
        (x, u),
        (x.tolist(), u.tolist()),
        (x.astype(np.float32), u.astype(np.float32)),
        (np.repeat(x, 2)[::2], np.repeat(u, 2)[::2]),  # non-contiguous views
        (x.astype(">f8"), u.astype(">f8")),  # float64, not the native dtype object
    ]
    results = []
    for xv, uv in variants:
        filt = make_core_filter(Quadrotor2D())
        filt.reset(x)
        results.append(filt.step(xv, uv))
    u0, info0 = results[0]
    assert info0["intervened"]
    for u_k, info_k in results[1:]:
        assert np.array_equal(u_k, u0)
        assert info_k["status"] == info0["status"] and np.array_equal(info_k["h"], info0["h"])
    filt = make_core_filter(Quadrotor2D())
    filt.reset(x)
    with pytest.raises(ValueError, match=r"x must have shape \(6\)"):
        filt.step(np.zeros(1), u)
    with pytest.raises(ValueError, match=r"u_rl must have shape \(2\)"):
        filt.step(x, np.zeros(1))
    with pytest.raises(ValueError, match="u_rl must be finite"):
        filt.step(x, np.array([np.nan, 0.0]))


FAST_LOOPS = {
    **{name: (make, config, {}) for name, (make, config) in CONFIGS.items()},
    "quadrotor-robust-latency": (Quadrotor2D, "robust", {"latency": DT, "state_error": SE}),
    "unicycle-robust-latency": (Unicycle, "robust", {"latency": 0.2}),
}


@pytest.mark.parametrize("name", sorted(FAST_LOOPS))
def test_the_extension_step_is_the_ctypes_step(name):
    """CoreFilter.step's fast path (dobcbf._stepper, built by the install) returns what its
    ctypes path returns, bit for bit and key for key (the clock readings aside), over a closed
    loop of random commands that intervenes: two instances in lock step, one through each."""
    make, config, loop = FAST_LOOPS[name]
    model = make()
    fast, slow = (make_core_filter(model, config, **loop) for _ in range(2))
    assert fast._fast is not None, "the installed package lacks dobcbf._stepper"
    rng = np.random.default_rng(7)
    x = _start(model, rng)
    ctrl = RandomCommand(model, seed=7)
    for f in (fast, slow):
        f.reset(x)
    statuses = set()
    for k in range(300):
        u_rl = ctrl(k * model.dt, x)
        u_f, info_f = fast.step(x, u_rl)
        u_s, info_s = slow._step_ctypes(x, u_rl)
        assert list(info_f) == list(info_s)
        assert u_f.tobytes() == u_s.tobytes() and u_f.flags.owndata
        for key in info_s:
            if key in ("step_us", "solve_us"):
                assert isinstance(info_f[key], float) and info_f[key] >= 0.0
            elif isinstance(info_s[key], np.ndarray):
                assert info_f[key].tobytes() == info_s[key].tobytes(), key
            elif key == "rows":
                assert all(a.tobytes() == b.tobytes() for a, b in zip(info_f[key], info_s[key]))
            else:
                assert info_f[key] == info_s[key] and type(info_f[key]) is type(info_s[key]), key
        statuses.add(info_s["status"])
        x = simulate_step(model, x, u_f)
        if not np.all(np.isfinite(x)) or np.any(np.abs(x[:2]) > 3.0):
            x = _start(model, rng)
            for f in (fast, slow):
                f.reset(x)
    assert statuses & {"solved", "infeasible_relaxed", "out_of_class"}, statuses


def test_the_extension_refuses_what_it_cannot_step_and_leaves_it_to_the_checks():
    """The fast path answers None for anything but a C-contiguous native float64 vector of the
    model's size (the ctypes path converts or names it), the core's code for a non-finite value
    (CoreFilter raises naming the argument); its constructor refuses sizes out of range."""
    from dobcbf import _stepper

    filt = make_core_filter(Quadrotor2D())
    x, u = np.zeros(6), np.full(2, 0.3)
    filt.reset(x)
    for bad in (x.tolist(), x.astype(np.float32), np.repeat(x, 2)[::2], x[None], np.zeros(5)):
        assert filt._fast(bad, u) is None
    for bad in (u.tolist(), u.astype(np.float32), u[None], u.astype(">f8"), np.zeros(3)):
        assert filt._fast(x, bad) is None
    assert filt._fast(np.full(6, np.nan), u) == -2
    with pytest.raises(ValueError, match="x must be finite"):
        filt.step(np.full(6, np.nan), u)
    with pytest.raises(TypeError, match="step takes"):
        filt._fast(x)
    out = CoreOutput()
    args = dict(step_address=1, core=1, out=ctypes.addressof(out), out_owner=out, n=6, m=2)
    with pytest.raises(ValueError, match="out of range"):
        _stepper.Stepper(**args, n_h=2, n_rows=0, kind=7, status_names=("a",) * 5)
    with pytest.raises(ValueError, match="out of range"):
        _stepper.Stepper(**args, n_h=99, n_rows=0, kind=1, status_names=("a",) * 5)


def test_the_bound_step_entry_point_checks_its_arguments_and_equals_step():
    """dobcbf_core_step_bound (what CoreFilter.step's ctypes path calls): refused before any
    bind and for NULL buffers; bound, it steps exactly as dobcbf_core_step with the same
    buffers."""
    lib = load_library()
    ref = DobCbfFilter.for_model(Quadrotor2D(), backend="python")
    params = from_reference(ref)._params
    err = ctypes.create_string_buffer(256)
    a = lib.dobcbf_core_create(ctypes.byref(params), err, len(err))
    b = lib.dobcbf_core_create(ctypes.byref(params), err, len(err))
    try:
        assert a and b, err.value
        x, u = (ctypes.c_double * 6)(), (ctypes.c_double * 2)()
        out_a, out_b = CoreOutput(), CoreOutput()
        ptrs = [ctypes.addressof(v) for v in (x, u, out_a)]
        assert lib.dobcbf_core_step_bound(a) == -4  # nothing bound
        assert lib.dobcbf_core_bind(a, ptrs[0], None, ptrs[2]) == -4
        assert lib.dobcbf_core_bind(a, *ptrs) == 0
        assert lib.dobcbf_core_step_bound(a) == -1  # bound, but not reset
        for h in (a, b):
            assert lib.dobcbf_core_reset(h, ptrs[0], None) == 0
        rng = np.random.default_rng(3)
        for _ in range(50):
            x[:] = (rng.normal(size=6) * [0.3, 0.3, 0.1, 1.0, 1.0, 2.0]).tolist()
            u[:] = rng.uniform(-0.5, 2.5, 2).tolist()
            assert lib.dobcbf_core_step_bound(a) == 0
            assert lib.dobcbf_core_step(b, ptrs[0], ptrs[1], ctypes.addressof(out_b)) == 0
            out_a.solve_us = out_b.solve_us = 0.0  # a clock reading, not a result
            assert bytes(out_a) == bytes(out_b)
        x[0] = math.nan
        assert lib.dobcbf_core_step_bound(a) == -2
    finally:
        for h in (a, b):
            if h:
                lib.dobcbf_core_destroy(h)


def test_what_the_core_lacks_is_named_so_callers_can_fall_back():
    with pytest.raises(ValueError, match="look_ahead_gain.*backend='python'"):
        make_core_filter(Unicycle(), look_ahead_gain=0.1)
    with pytest.raises(ValueError, match="scalar .*bound"):
        make_core_filter(Unicycle(), bound="lemma")
    model = Quadrotor2D()
    ceiling = AutodiffBarrier(model, lambda x: 1.5 - x[1], relative_degree=2, class_k=(10, 10))
    custom = DobCbfFilter(model, [ceiling], None)
    with pytest.raises(ValueError, match="AutodiffBarrier"):
        from_reference(custom)
    with pytest.raises(ValueError, match="alpha_rot"):
        make_core_filter(Quadrotor2D(), alpha_rot=4000.0)


def test_a_copy_is_independent_and_starts_unreset():
    filt = make_core_filter(Quadrotor2D(), "paper")
    filt.reset(np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0]))
    twin = copy.deepcopy(filt)
    assert isinstance(twin, CoreFilter)
    with pytest.raises(RuntimeError, match="before reset"):
        twin.step(np.zeros(6), np.zeros(2))
    twin.reset(np.zeros(6))
    a, _ = filt.step(np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0]), np.full(2, 0.3))
    b, _ = twin.step(np.zeros(6), np.full(2, 2.0))
    assert not np.array_equal(a, b)


def test_for_model_steps_the_core_by_default_and_falls_back_by_itself():
    assert DobCbfFilter.for_model(Quadrotor2D()).backend == "c"
    deployed = DobCbfFilter.for_model(Quadrotor2D(), latency=DT, state_error=SE)
    assert isinstance(deployed, CoreFilter) and deployed.deployed
    ref = DobCbfFilter.for_model(Quadrotor2D(), backend="python")
    assert type(ref) is not CoreFilter and ref.backend == "python"
    lemma = DobCbfFilter.for_model(Unicycle(), bound="lemma")  # not in the core: the reference
    assert lemma.backend == "python" and "scalar" in lemma.core_refused
    with pytest.raises(ValueError, match="slew_rate.*not implemented"):
        DobCbfFilter.for_model(Quadrotor2D(), slew_rate=5.0)
    with pytest.raises(ValueError, match="latency.*only config='robust'"):
        DobCbfFilter.for_model(Quadrotor2D(), config="paper", latency=DT)
    with pytest.raises(ValueError, match="backend must be 'c' or 'python'"):
        DobCbfFilter.for_model(Quadrotor2D(), backend="fmu")


# ---- CoreBatch: n instances stepped by one call (dobcbf_core_step_batch) ----------------------
# Quadrotor loops of the batch lock-step: loop keywords, out-of-class disturbance (None: in class).
BATCH_LOOPS = {
    "known-latency": ({"latency": DT, "latency_min": DT}, None),
    "latency-window": ({"latency": DT}, None),
    "state-error": ({"state_error": SE}, None),
    "out-of-class": ({"latency": DT}, "loss45"),
}


@pytest.mark.parametrize("name", sorted(BATCH_LOOPS))
def test_batch_decides_as_the_reference_in_the_loop_as_deployed(name):
    """A small deployed sweep in lock-step: the numpy reference decides (in class the batch
    decision ``filter_inputs`` from the boxes, out of class one filter per rollout with its
    monitor), the batch of compiled instances decides on the same measurement, and the plant
    runs on the reference's commands. Commands agree to 1e-9, statuses and monitor flags
    exactly."""
    from dobcbf.core import CoreBatch
    from dobcbf.deployed import delayed_batch
    from dobcbf.robust import filter_inputs
    from dobcbf.verify_deployed import batch_disturbance, disturbance_members, flip_policy

    loop, disturbance = BATCH_LOOPS[name]
    model, rng, n = Quadrotor2D(), np.random.default_rng(3), 32
    ref = robust_filter(model, observer=disturbance is not None, **loop)
    batch = CoreBatch(ref, n)
    x = ref.sample_certified(rng, n)
    batch.reset(x)
    refs = []
    if disturbance is not None:
        for xi in x:
            refs.append(robust_filter(model, **loop))
            refs[-1].reset(xi)
    members = disturbance_members(model, disturbance, rng, n)
    lat = np.where(np.arange(n) % 2 == 0, ref.latency_min, ref.latency)
    flip, ctrl = flip_policy(n), QuadrotorOutward(model)
    hover = np.full((n, 2), model.hover_thrust)
    cmds, worst, statuses = [hover, hover, hover], 0.0, {}
    for k in range(60):
        y = measure(x, ref.state_error, rng)
        u_rl = flip(0, y) if k % 2 else np.array([ctrl(k * DT, yi) for yi in y])
        u_c, st_c, sl_c = batch.step(y, u_rl)
        if refs:
            out = [f.step(y[i], u_rl[i]) for i, f in enumerate(refs)]
            u_r = np.array([u for u, _ in out])
            st_r = np.array([info["status"] for _, info in out], object)
            assert np.array_equal(batch.in_class, [i["disturbance_in_class"] for _, i in out])
            assert np.array_equal(batch.out_of_class, [i["out_of_class"] for _, i in out])
        elif ref.deployed:
            boxes = ref.deployed_boxes(y, cmds[:2])
            u_r, st_r, sl_r = filter_inputs(ref, boxes.centre, u_rl, boxes=boxes)
            worst = max(worst, _close(sl_c, sl_r))
        assert np.array_equal(st_c, st_r), (k, st_c, st_r)
        worst = max(worst, _close(u_c, u_r))
        for s in st_r:
            statuses[s] = statuses.get(s, 0) + 1
        cmds = [u_r, cmds[0], cmds[1]]
        x, _ = delayed_batch(model, x, cmds, lat, lambda j: batch_disturbance(model, members, j, 0))
    assert worst <= TOL, worst
    wanted = ("out_of_class",) if disturbance else ("unchanged", "solved")
    assert min(statuses.get(s, 0) for s in wanted) >= 20, statuses


def test_batch_decides_as_the_reference_for_the_unicycle_with_latency():
    from dobcbf.core import CoreBatch
    from dobcbf.deployed import delayed_batch
    from dobcbf.unicycle_robust import RobustUnicycleFilter
    from dobcbf.verify import unicycle_disturbance

    model, rng, n = Unicycle(), np.random.default_rng(4), 32
    ref = RobustUnicycleFilter(model, latency=0.2, latency_min=0.1)
    batch = CoreBatch(ref, n)
    x = ref.sample_certified(rng, n)
    batch.reset(x)
    slip, lat = rng.uniform(0.0, 0.4, n), np.where(np.arange(n) % 2 == 0, 0.1, 0.2)
    ctrl = UnicycleAdversarial(model)
    zero = np.zeros((n, 2))
    cmds, worst, statuses = [zero, zero, zero], 0.0, {}
    for k in range(60):
        u_rl = rng.uniform(model.u_min, model.u_max, (n, 2))
        u_rl[::2] = [ctrl(k * model.dt, xi) for xi in x[::2]]
        u_c, st_c, _ = batch.step(x, u_rl)
        u_r, st_r, _ = ref.decide(x, u_rl, cmds[0])
        assert np.array_equal(st_c, st_r), k
        worst = max(worst, _close(u_c, u_r))
        for s in st_r:
            statuses[s] = statuses.get(s, 0) + 1
        cmds = [u_r, cmds[0], cmds[1]]
        x, _ = delayed_batch(model, x, cmds, lat, lambda j: unicycle_disturbance(slip[j]))
    assert worst <= TOL, worst
    assert min(statuses.get(s, 0) for s in ("unchanged", "solved")) >= 20, statuses


def test_batch_refuses_bad_input_by_rollout_and_steps_nothing():
    from dobcbf.core import CoreBatch

    ref = robust_filter(Quadrotor2D(), latency=DT, observer=False)
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        CoreBatch(ref, 0)
    batch, twin = CoreBatch(ref, 3), CoreBatch(ref, 3)
    x = np.zeros((3, 6))
    u = np.full((3, 2), 2.0)
    with pytest.raises(RuntimeError, match="before reset"):
        batch.step(x, u)
    with pytest.raises(ValueError, match=r"x0 must have shape \(3, 6\)"):
        batch.reset(np.zeros((2, 6)))
    with pytest.raises(ValueError, match="u_applied of rollout 1 must be finite"):
        batch.reset(x, [[0.5, 0.5], [np.nan, 0.5], [0.5, 0.5]])
    batch.reset(x)
    twin.reset(x)
    bad = x.copy()
    bad[2, 4] = np.inf
    with pytest.raises(ValueError, match=r"x of rollout 2 must be finite, got \[0.0"):
        batch.step(bad, u)
    with pytest.raises(ValueError, match="u_rl of rollout 0 must be finite"):
        batch.step(x, [[np.nan, 0.0], [0.0, 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match=r"u_rl must have shape \(3, 2\)"):
        batch.step(x, np.zeros((3, 3)))
    # nothing stepped: the pipelines are still the twin's, which saw no bad input
    for _ in range(3):
        a, b = batch.step(x, u), twin.step(x, u)
        assert all(np.array_equal(p, q) for p, q in zip(a, b))


def test_the_batch_entry_point_checks_its_arguments_in_c():
    """The C function itself (not only its binding): NULL arrays, negative n and instances of
    two models are refused with DOBCBF_CORE_BAD_ARGUMENT, naming the instance at fault."""
    lib = load_library()
    quad = make_core_filter(Quadrotor2D())
    uni = make_core_filter(Unicycle())
    quad.reset(np.zeros(6))
    uni.reset(np.zeros(3))
    handles = (ctypes.c_void_p * 2)(quad._handle, uni._handle)
    x, u = np.zeros(12), np.zeros(4)
    out_u, status, failed = np.zeros(4), np.zeros(2, np.intc), ctypes.c_int(7)
    ptrs = (x.ctypes.data, u.ctypes.data, out_u.ctypes.data, status.ctypes.data, None, None)
    addr = ctypes.addressof(handles)
    assert lib.dobcbf_core_step_batch(addr, 2, *ptrs, ctypes.byref(failed)) == -4
    assert failed.value == 1
    assert lib.dobcbf_core_step_batch(addr, -1, *ptrs, ctypes.byref(failed)) == -4
    assert lib.dobcbf_core_step_batch(addr, 1, None, *ptrs[1:], ctypes.byref(failed)) == -4
    assert lib.dobcbf_core_step_batch(addr, 1, *ptrs, None) == 0  # one quadrotor: fine
    assert status[0] in (0, 1)
