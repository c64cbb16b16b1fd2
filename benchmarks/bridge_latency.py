"""Bridge latency benchmark: policy -> bridge -> DroneCAN -> plant, real time, over loopback.

Starts ``dobcbf-plant`` (real time, CAN served by python-can-remote, state published at the rate),
``dobcbf-bridge`` (``--engine-kind``: the compiled core by default, as the bridge) and
``dobcbf-policy`` (PD tracker answering every state sample, as an offboard controller on the
state callback does) as separate processes with the model's
control period set to ``1 / rate``, lets them run, and reports from the bridge's own counters:

- the latency the bridge adds, from a command's arrival (bytes read from the socket) to its safe
  command written on the bus: median and p99, and the ratio to the bare ``engine.step`` time
  measured in this process (the baseline: how much the bridge adds around the filter); of it,
  the engine step and the transport's share (the bus write: RawCommand frames handed to
  python-can-remote's TCP socket) separately, and the plant's view of the whole loop (state
  sample taken -> first command read after it, which adds the state's and the policy's trips);
- dropped commands (sent by the policy, never read by the bridge), commands held (arrived before
  a new state sample, so not written), late ones (written more than one period after arrival);
- the bridge's CPU share of one core over the run (from /proc).

``--sweep`` repeats short runs at rising rates and reports the highest sustained one: no drops,
at least 95 % of the rate reached, at most 1 % of the commands held or late. The 1-minute load
average is printed beside each figure: on a shared machine the p99 follows it. Every process
runs at normal priority unless ``--realtime-priority`` is given.

Run: ``python benchmarks/bridge_latency.py --rate 400 --duration 60``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def _port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(args: list[str], log: Path) -> subprocess.Popen:
    fh = open(log, "w")  # noqa: SIM115 - closed when the process is reaped
    return subprocess.Popen([sys.executable, "-m", *args], env=ENV, stdout=fh, stderr=fh)


def _wait_ready(log: Path, proc: subprocess.Popen, text: str, timeout: float = 90.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in log.read_text():
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{log.name} exited early:\n{log.read_text()}")
        time.sleep(0.05)
    raise RuntimeError(f"{log.name}: not ready in {timeout} s")


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def baseline_step_us(
    model_name: str, dt: float, config: str, kind: str = "core", n: int = 2000
) -> tuple[float, float]:
    """Median and p99 of the bare engine step on a closed loop, in this process, with the latency
    window the bridge derives at this rate (``engine.latency = "auto"``: one period)."""
    from dobcbf.bridge.config import load_config
    from dobcbf.bridge.engine import LatencyUnsupported, make_engine
    from dobcbf.bridge.wire import build_model
    from dobcbf.controllers import scripted_controller
    from dobcbf.models import simulate_step

    model = build_model(model_name, dt)
    cfg = load_config(None, {"model": model_name, "engine.kind": kind, "engine.config": config})
    try:
        engine = make_engine(model, cfg, model.dt, 0.0)
    except LatencyUnsupported:
        engine = make_engine(model, cfg)
    ctl = scripted_controller("pd-track", model)
    x = np.zeros(model.n)
    engine.reset(x)
    times = []
    for k in range(n):
        u = ctl(k * model.dt, x)
        t0 = time.perf_counter()
        u, _ = engine.step(x, u)
        times.append(time.perf_counter() - t0)
        x = simulate_step(model, x, u)
    us = np.array(times) * 1e6
    return float(np.median(us)), float(np.percentile(us, 99))


def run_once(
    rate: float,
    duration: float,
    model: str,
    workdir: Path,
    config: str = "default",
    warmup: float = 2.0,
    priority: int = 0,
    kind: str = "core",
    release: str = "scheduled",
) -> dict:
    dt = 1.0 / rate
    sim, canp = _port(), _port()
    up, gcs = _port(socket.SOCK_DGRAM), _port(socket.SOCK_DGRAM)
    stats = workdir / f"bridge-{rate:g}.json"
    pol_summary = workdir / f"policy-{rate:g}.json"
    plant_summary = workdir / f"plant-{rate:g}.json"
    plant_log, bridge_log, policy_log = (
        workdir / f"{n}-{rate:g}.log" for n in ("plant", "bridge", "policy")
    )
    common = ["--model", model, "--model-dt", repr(dt), "--log-level", "WARNING"]
    plant = _start(
        [
            "dobcbf.sim.hil.plant_cli",
            *common,
            "--mavlink",
            f"tcpin:127.0.0.1:{sim}",
            "--can-server",
            f"127.0.0.1:{canp}",
            "--can-channel",
            f"bench-{sim}",
            "--summary-file",
            str(plant_summary),
        ],
        plant_log,
    )
    procs = [plant]
    try:
        _wait_ready(plant_log, plant, "dobcbf-plant: ready")
        bridge = _start(
            [
                "dobcbf.bridge.cli",
                *common,
                "--upstream",
                f"udpin:127.0.0.1:{up}",
                "--plant",
                f"tcp:127.0.0.1:{sim}",
                "--can-channel",
                f"ws://127.0.0.1:{canp}/",
                "--gcs",
                f"udpout:127.0.0.1:{gcs}",
                "--stats-file",
                str(stats),
                "--set",
                "telemetry.log_interval=0",
                "--set",
                f"engine.config={config!r}",
                "--set",
                f"engine.kind={kind!r}",
                "--set",
                f"engine.release={release!r}",
                "--set",
                f"bridge.realtime_priority={priority}",
            ],
            bridge_log,
        )
        procs.append(bridge)
        _wait_ready(bridge_log, bridge, "dobcbf-bridge: ready")
        policy = _start(
            [
                "dobcbf.sim.hil.policy_cli",
                *common,
                "--controller",
                "pd-track",
                "--lockstep",
                "--connect",
                f"udpout:127.0.0.1:{up}",
                "--duration",
                repr(warmup + duration),
                "--summary-file",
                str(pol_summary),
            ],
            policy_log,
        )
        procs.append(policy)
        _wait_ready(policy_log, policy, "dobcbf-policy: ready")
        time.sleep(warmup)
        cpu0, t0 = _cpu_seconds(bridge.pid), time.monotonic()
        load0 = os.getloadavg()[0]
        policy.wait(duration + 60)
        cpu1, t1 = _cpu_seconds(bridge.pid), time.monotonic()
        load1 = os.getloadavg()[0]
        time.sleep(0.3)  # the last commands drain
        _stop(bridge)
        s = json.loads(stats.read_text())
        p = json.loads(pol_summary.read_text())
    finally:
        for proc in reversed(procs):
            _stop(proc)
    plant_view = json.loads(plant_summary.read_text())["apply_latency"]
    c = s["counters"]
    sent = p["counters"]["commands_sent"]
    achieved = sent / (warmup + duration)
    return {
        "rate_hz": rate,
        "achieved_rate_hz": achieved,
        "load_average": [load0, load1],
        "duration_s": duration,
        "commands_sent": sent,
        "commands_received": c["commands_rx"],
        "dropped": sent - c["commands_rx"],
        "held": c["commands_held"],
        "late": c["late_commands"],
        "written": c["commands_written"],
        "failsafes": c["failsafe_stale_state"] + c["failsafe_upstream_silent"],
        "interventions": c["interventions"],
        "latency": s["latency"],
        "latency_overruns": c["latency_overruns"],
        "plant_apply_latency_ms": plant_view,
        "cpu_share": (cpu1 - cpu0) / (t1 - t0),
        "engine_kind": kind,
    }


def sustained(out: dict) -> bool:
    """No drops, the rate reached (95 %), at most 1 % of commands held or late."""
    sent = max(out["commands_sent"], 1)
    return (
        out["dropped"] == 0
        and out["achieved_rate_hz"] >= 0.95 * out["rate_hz"]
        and (out["held"] + out["late"]) <= 0.01 * sent
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=400.0, help="command rate, Hz (default 400)")
    ap.add_argument("--duration", type=float, default=60.0, help="measured seconds (default 60)")
    ap.add_argument("--model", default="quadrotor2d", choices=["quadrotor2d", "unicycle"])
    ap.add_argument(
        "--engine-config",
        default="default",
        choices=["default", "robust", "paper", "nominal"],
        help="the Python engine's configuration (default: the core's choice for the model)",
    )
    ap.add_argument(
        "--sweep",
        type=float,
        nargs="*",
        metavar="HZ",
        help="also find the highest sustained rate among these (default 400..1600)",
    )
    ap.add_argument(
        "--engine-kind",
        default="core",
        choices=["core", "python"],
        help="the bridge's engine.kind (default core: the compiled filter, the bridge's default)",
    )
    ap.add_argument(
        "--release",
        default="scheduled",
        choices=["scheduled", "immediate"],
        help="engine.release (default scheduled, the bridge's: each command written at its "
        "sample's read time + L, so the added latency includes that wait; immediate: written "
        "as soon as computed)",
    )
    ap.add_argument("--sweep-duration", type=float, default=10.0)
    ap.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority for the bridge (bridge.realtime_priority; default 0: off)",
    )
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    workdir = Path(tempfile.mkdtemp(prefix="bridge-bench-"))
    base50, base99 = baseline_step_us(
        args.model, 1.0 / args.rate, args.engine_config, args.engine_kind
    )
    print(f"baseline engine.step (this process): median {base50:.0f} us, p99 {base99:.0f} us")
    res = run_once(
        args.rate,
        args.duration,
        args.model,
        workdir,
        args.engine_config,
        priority=args.realtime_priority,
        kind=args.engine_kind,
        release=args.release,
    )
    res["engine_config"] = args.engine_config
    res["release"] = args.release
    lat = res["latency"]
    res["baseline_step_us"] = {"p50": base50, "p99": base99}
    res["ratio_p50_to_baseline"] = lat["p50_us"] / base50
    res["ratio_p99_to_baseline"] = lat["p99_us"] / base99
    print(
        f"{args.rate:g} Hz for {args.duration:g} s: latency median {lat['p50_us']:.0f} us, "
        f"p99 {lat['p99_us']:.0f} us (x{res['ratio_p50_to_baseline']:.2f} / "
        f"x{res['ratio_p99_to_baseline']:.2f} the bare engine step), max {lat['max_us']:.0f} us; "
        f"sent {res['commands_sent']}, dropped {res['dropped']}, held {res['held']}, "
        f"late {res['late']}; achieved {res['achieved_rate_hz']:.0f} Hz; bridge CPU "
        f"{100 * res['cpu_share']:.1f}% of one core; load average {res['load_average'][1]:.1f}"
    )
    print(
        f"  parts: engine step median {lat.get('engine_p50_us', float('nan')):.0f} us, "
        f"p99 {lat.get('engine_p99_us', float('nan')):.0f} us; transport (bus write) median "
        f"{lat.get('write_p50_us', float('nan')):.0f} us, p99 "
        f"{lat.get('write_p99_us', float('nan')):.0f} us; state sample read -> written median "
        f"{lat.get('sample_p50_us', float('nan')):.0f} us, p99 "
        f"{lat.get('sample_p99_us', float('nan')):.0f} us (window {lat.get('window_s')}, "
        f"overruns {res['latency_overruns']})"
    )
    pv = res["plant_apply_latency_ms"]
    if pv.get("n"):
        print(
            f"  plant's view (sample taken -> first command read after it): median "
            f"{pv['p50_ms']:.2f} ms, p99 {pv['p99_ms']:.2f} ms, over one period {pv['over_dt']}"
            f" of {pv['n']}"
        )
    if args.sweep is not None:
        rates = args.sweep or [400.0, 600.0, 800.0, 1200.0, 1600.0]
        best = None
        res["sweep"] = []
        for r in rates:
            out = run_once(
                r,
                args.sweep_duration,
                args.model,
                workdir,
                args.engine_config,
                priority=args.realtime_priority,
                kind=args.engine_kind,
                release=args.release,
            )
            ok = sustained(out)
            res["sweep"].append(out)
            print(
                f"  sweep {r:g} Hz: achieved {out['achieved_rate_hz']:.0f} Hz, dropped "
                f"{out['dropped']}, held {out['held']}, late {out['late']}, p50 "
                f"{out['latency'].get('p50_us', float('nan')):.0f} us, p99 "
                f"{out['latency'].get('p99_us', float('nan')):.0f} us, CPU "
                f"{100 * out['cpu_share']:.1f}%, load {out['load_average'][1]:.1f} -> "
                f"{'sustained' if ok else 'not sustained'}"
            )
            if ok:
                best = r
        res["max_sustained_rate_hz"] = best
        print(f"highest sustained rate: {best} Hz")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
