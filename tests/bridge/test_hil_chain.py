"""Plant + bridge + adversarial policy as separate processes: safe with the bridge, not without."""

import csv
import time

import pytest

STEPS = {"quadrotor2d": 150, "unicycle": 30}
# adversarial commands (dobcbf.controllers): the quadrotor tilts and climbs out of its keep-in
# circle, the unicycle drives at full speed at the nearest obstacle
CONTROLLER = {"quadrotor2d": "adversarial", "unicycle": "adversarial"}


def _violations(path) -> int:
    with open(path) as fh:
        return sum(int(row["violation"]) for row in csv.DictReader(fh))


@pytest.mark.slow
@pytest.mark.parametrize("model", ["quadrotor2d", "unicycle"])
def test_with_bridge_no_violation_without_bridge_violations(chain_factory, model):
    steps = STEPS[model]
    # without the bridge: the policy talks to the plant's simulator port directly
    direct = chain_factory(model)
    plant = direct.plant("--can", "off", steps=steps)
    direct.policy(CONTROLLER[model], direct=True)
    assert plant.wait(120) == 0, plant.output
    unsafe = direct.json("plant")
    assert unsafe["steps"] == steps
    assert unsafe["violations"] > 0, unsafe
    direct.stop_all()

    chain = chain_factory(model)
    t0 = time.monotonic()
    plant = chain.plant(steps=steps)
    bridge = chain.bridge()
    chain.policy(CONTROLLER[model])
    assert plant.wait(120) == 0, plant.output
    elapsed = time.monotonic() - t0
    bridge.stop()
    safe = chain.json("plant")
    stats = chain.json("bridge")
    assert safe["steps"] == steps
    assert safe["violations"] == 0, (safe, stats)
    assert _violations(chain.tmp / "plant.csv") == 0
    assert safe["counters"]["can_commands"] == steps  # every step driven over DroneCAN
    c = stats["counters"]
    assert c["commands_filtered"] >= steps - 1
    assert c["interventions"] > 0  # the filter had to act
    assert c["rejected_invalid"] == 0 and c["engine_errors"] == 0
    assert c["esc_status_rx"] > 0  # esc.Status read back from the plant
    print(f"{model}: {steps} lockstep steps in {elapsed:.1f} s, latency {stats['latency']}")


def test_default_ports_find_each_other(tmp_path):
    """The three commands with no address flags at all (PX4's ports on 127.0.0.1)."""
    from hil_harness import Proc

    procs = []
    try:
        plant = Proc(
            "plant",
            [
                *("dobcbf.sim.hil.plant_cli", "--lockstep", "--steps", "100"),
                *("--summary-file", str(tmp_path / "plant.json"), "--log-level", "WARNING"),
            ],
            tmp_path,
        )
        procs.append(plant)
        plant.wait_for("dobcbf-plant: ready")
        bridge = Proc("bridge", ["dobcbf.bridge.cli", "--log-level", "WARNING"], tmp_path)
        procs.append(bridge)
        bridge.wait_for("dobcbf-bridge: ready")
        procs.append(Proc("policy", ["dobcbf.sim.hil.policy_cli", "--lockstep"], tmp_path))
        assert plant.wait(120) == 0, plant.output
    finally:
        for p in reversed(procs):
            p.stop()
    import json

    summary = json.loads((tmp_path / "plant.json").read_text())
    assert summary["steps"] == 100 and summary["violations"] == 0
    assert summary["counters"]["can_commands"] == 100


def test_sac_policy_drives_the_plant(tmp_path, chain_factory):
    """A saved SAC policy (untrained, but a real network) in the loop, loaded by dobcbf-policy."""
    from stable_baselines3 import SAC

    from dobcbf.sim.rl.train import TrainConfig, make_env

    env = make_env(TrainConfig(env="quadrotor2d", filter="none").validate())
    sac = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, device="cpu", seed=0)
    sac.save(tmp_path / "sac.zip")
    chain = chain_factory("quadrotor2d")
    plant = chain.plant("--can", "off", steps=20)
    policy = chain.policy("pd-track", "--sac", str(tmp_path / "sac.zip"), direct=True)
    assert plant.wait(120) == 0, plant.output + policy.output
    summary = chain.json("plant")
    assert summary["steps"] == 20
    assert summary["counters"]["mavlink_commands"] == 20


@pytest.mark.slow
def test_real_time_chain_stays_safe(chain_factory):
    """Real time (no lockstep anywhere): the plant steps every dt with the last command held."""
    chain = chain_factory("quadrotor2d")
    plant = chain.start(
        "plant",
        [
            "dobcbf.sim.hil.plant_cli",
            *("--mavlink", f"tcpin:127.0.0.1:{chain.sim_port}"),
            *("--can-server", f"127.0.0.1:{chain.can_port}"),
            *("--can-channel", chain.channel),
            *("--duration", "100", "--steps", "150"),
            *("--summary-file", str(chain.tmp / "plant.json")),
            *("--time-scale", "10", "--log-level", "WARNING"),
        ],
    )
    plant.wait_for("dobcbf-plant: ready")
    bridge = chain.bridge(latency=None)  # the latency window: the plant applies on arrival
    policy = chain.start(
        "policy",
        [
            *("dobcbf.sim.hil.policy_cli", "--connect", f"udpout:127.0.0.1:{chain.up_port}"),
            *("--time-scale", "10", "--log-level", "WARNING"),
        ],
    )
    assert plant.wait(120) == 0, plant.output + policy.output
    bridge.wait(30)
    summary = chain.json("plant")
    from test_hil_realtime import _assert_inside_steps

    _assert_inside_steps(summary, chain.json("bridge"), 150)
    assert summary["counters"]["can_commands"] > 50  # the policy's stream, filtered, over CAN
