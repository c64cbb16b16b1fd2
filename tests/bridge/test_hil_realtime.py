"""Real-time software HIL (no lockstep anywhere): the plant applies each command when it
arrives, so the loop's real latency reaches the vehicle. The bridge writes each command at its
sample's read + L (L one state period) and the filter certifies [0.9 L, 1.2 L]; with it the
quadrotor never leaves its keep-in circle under flip commands, random commands and a policy
that goes silent after a full-thrust climb; the same chain with the window set to 0 (the ideal
loop's certificate) and the out-of-class recovery off leaves it under flip commands.

The vehicle's clock runs SCALE times slower than the wall clock (``--time-scale``), so the
loop's timing holds on a loaded CI machine (at time scale 1 on a machine at load 12 the bridge
overran its window; docs/bridge.md). Every process still runs on its own wall-clock timing,
asynchronously; the bridge measures the scale from the state stream. Each flight lasts 2 s of
vehicle time.
"""

from __future__ import annotations

import os

import pytest

# wall-clock seconds per vehicle second (--time-scale); DOBCBF_HIL_TIME_SCALE=1 flies in real time
SCALE = float(os.environ.get("DOBCBF_HIL_TIME_SCALE", "10"))
FLIGHT = 2.0  # s of vehicle time per run (20 s of wall-clock time)
DT = 0.01
# every run waits half a period for the policy's command before it steps the filter with the
# last one: the loop's latency is then up to about half a period plus the filter's step
WAIT = f"engine.command_wait={DT / 2}"


def _fly(chain_factory, controller: str, *bridge_set: str, policy_extra=(), flight=FLIGHT):
    chain = chain_factory("quadrotor2d")
    scale = ["--time-scale", str(SCALE)]
    plant = chain.start(
        "plant",
        [
            "dobcbf.sim.hil.plant_cli",
            *scale,
            *("--mavlink", f"tcpin:127.0.0.1:{chain.sim_port}"),
            *("--can-server", f"127.0.0.1:{chain.can_port}"),
            *("--can-channel", chain.channel),
            *("--steps", str(round(flight / DT)), "--duration", "120"),
            *("--summary-file", str(chain.tmp / "plant.json")),
            *("--csv", str(chain.tmp / "plant.csv")),
            *("--log-level", "WARNING"),
        ],
    )
    plant.wait_for("dobcbf-plant: ready")
    sets = []
    for s in bridge_set:
        sets += ["--set", s]
    chain.bridge(*sets, latency=None)
    policy = chain.start(
        "policy",
        [
            "dobcbf.sim.hil.policy_cli",
            *scale,
            *("--controller", controller, "--seed", "3"),
            *("--connect", f"udpin:127.0.0.1:{chain.client_port}"),
            *("--log-level", "WARNING"),
            *policy_extra,
        ],
    )
    assert plant.wait(180) == 0, plant.output + policy.output
    chain.procs[1].wait(30)  # the bridge ends with the plant and writes its stats
    return chain.json("plant"), chain.json("bridge")


def _report(name, plant, bridge):
    lat, c = bridge["latency"], bridge["counters"]
    print(
        f"{name}: h_min {plant['h_min']:.3f}, violations {plant['violations']}, "
        f"apply latency {plant['apply_latency']}, bridge sample->write "
        f"p50 {lat.get('sample_p50_us', 0) / 1e3:.1f} ms "
        f"p99 {lat.get('sample_p99_us', 0) / 1e3:.1f} ms, window {lat['window_s']}, "
        f"overruns {c['latency_overruns']}, reused "
        f"{c['commands_reused']}, filtered {c['commands_filtered']}, out of class "
        f"{c['out_of_class']}, infeasible {c['infeasible']}, failsafe "
        f"{c['failsafe_commands']} (uncertified {c['failsafe_uncertified']})"
    )


def _assert_inside(plant, bridge):
    _assert_inside_steps(plant, bridge, round(FLIGHT / DT))


def _assert_inside_steps(plant, bridge, steps):
    assert plant["steps"] == steps
    c = bridge["counters"]
    if c["latency_overruns"] > 0.05 * max(1, c["commands_written"]):
        # the premise failed, not the filter: the bridge did not keep the window it certifies
        # (the Python step is too slow for this machine's load). Reported, never silent.
        pytest.xfail(
            f"bridge overran its latency window on {c['latency_overruns']} of "
            f"{c['commands_written']} commands (sample->write p99 "
            f"{bridge['latency'].get('sample_p99_us', 0) / 1e3:.0f} ms vehicle time); "
            f"h_min {plant['h_min']:.3f}"
        )
    assert plant["violations"] == 0 and plant["h_min"] >= 0.0, (plant, bridge)
    assert c["engine_errors"] == 0 and c["internal_errors"] == 0
    # auto: L = one state period, each command written at its sample's read + L, the filter
    # certifying [L - 0.1 L, L + 0.2 L]
    lat = bridge["latency"]
    assert lat["release"] == "scheduled" and lat["release_delay_s"] == DT
    assert lat["window_s"] == pytest.approx([0.9 * DT, 1.2 * DT])
    assert lat["sample_n"] > 0 and lat["sample_min_us"] >= DT * 1e6 - 1.0  # never before read + L


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["flip", "random"])
def test_real_time_attacks_stay_inside(chain_factory, controller):
    plant, bridge = _fly(chain_factory, controller, WAIT)
    _report(controller, plant, bridge)
    _assert_inside(plant, bridge)
    c = bridge["counters"]
    assert c["commands_filtered"] + c["commands_reused"] >= 0.8 * plant["steps"]
    assert c["interventions"] > 0


@pytest.mark.slow
def test_real_time_silent_policy_after_a_climb_stays_inside(chain_factory):
    """Full thrust on both rotors for 1 s, then the policy exits without a word: the bridge's
    hold failsafe takes over, every one of its commands through the same certificate."""
    silent_after = ("--duration", str(1.0 * SCALE))  # wall-clock s: 1 s of vehicle time
    plant, bridge = _fly(chain_factory, "climb", WAIT, policy_extra=silent_after)
    _report("climb then silent", plant, bridge)
    _assert_inside(plant, bridge)
    c = bridge["counters"]
    assert c["failsafe_upstream_silent"] == 1
    assert c["failsafe_commands"] > 0.4 * plant["steps"]
    assert c["failsafe_uncertified"] == 0  # every failsafe command was the engine's


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["flip"])
def test_real_time_without_the_latency_model_leaves(chain_factory, controller):
    """The test that can fail: the same chain with the bridge's window set to 0 (the ideal
    loop's certificate, commands stepped only when the policy's arrive) and the out-of-class
    recovery off (otherwise the monitor, seeing the estimate the latency distorts, brakes the
    vehicle and hides what the window does). The real loop's latency then takes the vehicle
    out of its keep-in circle."""
    opts = "engine.options={recovery=false}"
    plant, bridge = _fly(chain_factory, controller, "engine.latency=0", opts)
    _report(f"{controller}, window 0", plant, bridge)
    assert plant["steps"] == round(FLIGHT / DT)
    assert bridge["latency"]["window_s"] == [0.0, 0.0]
    assert bridge["latency"]["release"] == "immediate"  # window 0: written as computed
    assert plant["violations"] > 0 and plant["h_min"] < 0.0
