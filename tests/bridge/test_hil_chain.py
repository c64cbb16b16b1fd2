"""Plant + bridge + adversarial policy as separate processes: safe with the bridge, not without."""

import csv
import time

import pytest

STEPS = {"quadrotor2d": 250, "unicycle": 60}
# the quadrotor's "adversarial" command is the paper's task: tracking a reference that leaves the
# keep-in circle at its top; the unicycle's drives at full speed at the nearest obstacle
CONTROLLER = {"quadrotor2d": "pd-track", "unicycle": "adversarial"}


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
