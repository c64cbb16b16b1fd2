"""MAVProxy (non-interactive) as the ground station of plant + bridge + policy processes.

MAVProxy listens on the bridge's GCS port as it would on 14550, takes the bridge for the vehicle,
fetches its parameters and shows the filter's failsafe STATUSTEXT in its console when the policy
goes silent.
"""

import re

import pytest
from hil_harness import Chain

from dobcbf.bridge.params import table_params
from dobcbf.models import Quadrotor2D


@pytest.mark.slow
def test_mavproxy_fetches_parameters_and_shows_the_failsafe(tmp_path):
    import MAVProxy  # noqa: F401 - the dev extra installs it; say so plainly if it is missing

    chain = Chain(tmp_path, "quadrotor2d")
    try:
        chain.plant()
        chain.bridge()
        policy = chain.policy("pd-track")
        mavproxy = chain.start(
            "mavproxy",
            [
                "MAVProxy.mavproxy",
                f"--master=udpin:127.0.0.1:{chain.gcs_port}",
                "--non-interactive",
                "--source-system",
                "255",
                "--state-basedir",
                str(tmp_path),
            ],
        )
        mavproxy.wait_for("Detected vehicle 1:191", timeout=60)  # the bridge, not the plant
        # MAVProxy tries MAVFTP first (not offered), then PARAM_REQUEST_LIST
        mavproxy.wait_for("Saved", timeout=90)
        assert policy.alive(), policy.output
        policy.stop()  # the policy goes silent: the bridge's failsafe takes over
        mavproxy.wait_for("AP: mode FAILSAFE_UPSTREAM_SILENT", timeout=30)
        out = mavproxy.output
    finally:
        chain.stop_all()

    received = re.search(r"Received (\d+) parameters", out)
    names = {p.name for p in table_params(Quadrotor2D())}  # the bridge's own and the filter's
    assert received and int(received.group(1)) == len(names), out
    saved = re.search(r"Saved \d+ parameters to (\S+)", out)
    assert saved, out
    values = {}
    with open(saved.group(1)) as fh:  # MAVProxy's own file of what it fetched
        for line in fh:
            name, value = line.split()[:2]
            values[name] = float(value)
    assert set(values) == names
    assert values["UP_TIMEOUT"] == pytest.approx(1.0)  # the harness's --upstream-timeout
    assert values["THR_IDLE"] == pytest.approx(0.05)
    assert values["SYSID"] == 1 and values["COMPID"] == 191
    print(f"MAVProxy: {len(values)} parameters, failsafe shown")
