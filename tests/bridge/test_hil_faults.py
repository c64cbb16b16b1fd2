"""Process-level faults: kill and restart the policy, then restart the plant (its CAN server and
simulator port go away and come back). The bridge process rides through all of it."""

import time

import pytest


@pytest.mark.slow
def test_policy_kill_restart_and_plant_restart(chain_factory):
    chain = chain_factory("quadrotor2d")
    plant = chain.plant(steps=200)
    # this bridge and policy outlive the first plant's run (they end with it by default)
    bridge = chain.bridge("--set", "bridge.exit_with_plant=false")
    policy = chain.policy("pd-track", "--keep-running")
    policy.wait_for("dobcbf-policy: ready")
    time.sleep(0.5)  # commands flowing
    policy.p.kill()  # no goodbye: the bridge only notices the silence
    policy.wait(10)
    time.sleep(2.0)  # twice the upstream timeout: the silence must outlast it before a restart
    policy2 = chain.policy("pd-track", "--keep-running")
    assert plant.wait(120) == 0, plant.output
    first = chain.json("plant")
    assert first["steps"] == 200 and first["violations"] == 0, first

    plant2 = chain.plant(steps=60)  # a new simulator on the same ports
    assert plant2.wait(120) == 0, plant2.output
    second = chain.json("plant")
    assert second["steps"] == 60 and second["violations"] == 0, second
    assert second["counters"]["can_commands"] == 60  # the bridge re-opened the CAN link

    assert bridge.alive()
    bridge.stop()
    policy2.stop()
    stats = chain.json("bridge")
    c = stats["counters"]
    assert c["failsafe_upstream_silent"] >= 1  # the killed policy
    assert c["failsafe_commands"] > 0
    assert c["state_time_resets"] >= 1  # the second plant's clock restarted
    assert c["internal_errors"] == 0
    assert stats["links"]["plant"]["tx_frames"] > 0
    assert stats["can"]["reconnects"] >= 2
