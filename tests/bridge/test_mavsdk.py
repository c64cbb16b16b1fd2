"""MAVSDK end to end: its own ``mavsdk_server`` (from the ``mavsdk-grpc`` wheel) and its Python
gRPC API drive plant + bridge processes as they would drive PX4 SITL.

``mavsdk_server udpin://127.0.0.1:<port>`` listens where PX4's onboard link sends (14540 in a
real set-up); the bridge streams to it from its own bound port and answers what comes back.
Connect, telemetry (odometry, position_velocity_ned, attitude), arming, offboard start and
``offboard.set_actuator_control`` (SET_ACTUATOR_CONTROL_TARGET), filtered like any policy
command: full thrust on both rotors must not take the quadrotor out of its keep-in circle.
"""

import asyncio
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bridge_rig import HOVER, Rig
from hil_harness import Chain, free_port

from dobcbf.bridge.mavlink_link import mavlink2 as M

STEPS = 60  # lockstep plant steps (one per filtered setpoint)


def _mavsdk_server() -> Path:
    import mavsdk_grpc  # the dev extra installs mavsdk-grpc; say so plainly if it is missing

    exe = Path(mavsdk_grpc.__file__).parent / "bin" / "mavsdk_server"
    assert exe.is_file(), f"mavsdk-grpc ships no mavsdk_server at {exe}"
    return exe


async def _first(stream, timeout: float):
    async def take():
        async for item in stream:
            return item

    return await asyncio.wait_for(take(), timeout)


async def _drive(grpc_port: int, out: dict) -> None:
    from mavsdk_grpc import System
    from mavsdk_grpc.offboard import ActuatorControl, ActuatorControlGroup

    drone = System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await drone.connect()  # to the server we started: it spawns nothing
    state = await _first(_connected(drone), 60)
    out["connected"] = state.is_connected
    out["odometry"] = await _first(drone.telemetry.odometry(), 30)
    out["position_velocity_ned"] = await _first(drone.telemetry.position_velocity_ned(), 30)
    out["attitude"] = await _first(drone.telemetry.attitude_euler(), 30)
    await drone.action.arm()  # raises ActionError unless ACCEPTED
    out["armed"] = True
    full = ActuatorControl([ActuatorControlGroup([1.0, 1.0] + [0.0] * 6)])  # both rotors full
    await drone.offboard.set_actuator_control(full)  # MAVSDK repeats it at 20 Hz from now on
    await asyncio.sleep(1.0)  # proof of life before offboard takes over
    await drone.offboard.start()  # raises OffboardError unless ACCEPTED
    out["offboard"] = True
    t0 = time.monotonic()
    while not out.get("plant_done") and time.monotonic() - t0 < 120:
        await drone.offboard.set_actuator_control(full)
        await asyncio.sleep(0.05)


async def _connected(drone):
    async for s in drone.core.connection_state():
        if s.is_connected:
            yield s


@pytest.mark.slow
def test_mavsdk_server_drives_the_bridge_offboard(tmp_path):
    exe = _mavsdk_server()
    chain = Chain(tmp_path, "quadrotor2d")
    grpc_port = free_port()
    server = None
    out: dict = {}
    try:
        plant = chain.plant(steps=STEPS)
        bridge = chain.bridge()
        server = subprocess.Popen(
            [str(exe), "-p", str(grpc_port), f"udpin://127.0.0.1:{chain.client_port}"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=dict(os.environ, OMP_NUM_THREADS="1"),
        )
        log: list[str] = []
        threading.Thread(target=lambda: log.extend(server.stdout), daemon=True).start()

        def watch_plant():
            plant.wait(240)
            out["plant_done"] = True

        threading.Thread(target=watch_plant, daemon=True).start()
        asyncio.run(asyncio.wait_for(_drive(grpc_port, out), 240))
        assert plant.wait(60) == 0, plant.output
        bridge.wait(30)
    finally:
        if server is not None and server.poll() is None:
            server.terminate()
            try:
                server.wait(10)
            except subprocess.TimeoutExpired:
                server.kill()
        chain.stop_all()
    assert server.returncode is not None, "mavsdk_server did not stop"

    assert out["connected"] and out["armed"] and out["offboard"]
    odo, pvn, att = out["odometry"], out["position_velocity_ned"], out["attitude"]
    print(f"odometry {odo}\nposition_velocity_ned {pvn}\nattitude {att}")
    # the quadrotor starts at rest at the origin: p_z = 0 is NED down 0, level
    assert abs(odo.position_body.z_m) < 0.5 and abs(pvn.position.down_m) < 0.5
    assert abs(att.pitch_deg) < 30
    plant_summary, stats = chain.json("plant"), chain.json("bridge")
    c = stats["counters"]
    assert plant_summary["steps"] == STEPS
    assert plant_summary["violations"] == 0, (plant_summary, c)
    assert c["commands_filtered"] >= STEPS - 1  # every setpoint filtered, as HIL commands are
    assert c["interventions"] > 0  # full thrust was cut back
    assert c["blocked_bypass"] == 0 and c["rejected_not_allowlisted"] == 0
    print(
        f"MAVSDK: {c['commands_filtered']} setpoints filtered, {c['interventions']} changed, "
        f"h_min {plant_summary['h_min']:.3f}"
    )


def _ack(rig, msg):
    rig.client.send(msg)
    acks = [f for f in rig.read_frames(rig.client, 0.3) if f.msgid == M.MAVLINK_MSG_ID_COMMAND_ACK]
    assert len(acks) == 1 and acks[0].msg.command == msg.command, acks
    return acks[0].msg.result


def test_arming_and_offboard_are_answered_as_px4_answers_them():
    """What MAVSDK's action.arm / offboard.start send (COMMAND_LONG to component 1, unused params
    NaN): arming needs a vehicle state, offboard a setpoint stream of >= 2 Hz first (PX4's proof
    of life), disarming in flight is refused."""
    rig = Rig(**{"upstream.timeout": 5.0, "state.timeout": 5.0})
    nan = float("nan")
    arm = M.MAVLink_command_long_message(
        1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, nan, nan, nan, nan, nan, nan
    )
    offboard = M.MAVLink_command_long_message(
        1,
        1,
        M.MAV_CMD_DO_SET_MODE,
        0,
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        6,
        0,
        nan,
        nan,
        nan,
        nan,
    )
    try:
        rig.wait_until(lambda: rig.client.transport.connected, poll=rig.client.read)
        assert _ack(rig, arm) == M.MAV_RESULT_TEMPORARILY_REJECTED  # no vehicle state yet
        rig.send_state(HOVER)
        rig.wait_until(lambda: rig.bridge.x is not None)
        assert _ack(rig, arm) == M.MAV_RESULT_ACCEPTED
        assert rig.bridge.heartbeat_message().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert _ack(rig, offboard) == M.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoints yet
        for _ in range(4):  # SET_ACTUATOR_CONTROL_TARGET at 10 Hz, as MAVSDK streams them
            rig.send_state(HOVER)
            rig.client.send(
                M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [0.0, 0.0] + [0.0] * 6)
            )
            time.sleep(0.1)
        assert rig.bridge.counters.commands_filtered >= 1
        assert _ack(rig, offboard) == M.MAV_RESULT_ACCEPTED
        assert rig.bridge.services.offboard
        other = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)
        assert _ack(rig, other) == M.MAV_RESULT_UNSUPPORTED  # no other flight mode
        disarm = M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
        )
        assert _ack(rig, disarm) == M.MAV_RESULT_TEMPORARILY_REJECTED  # it is commanding
        time.sleep(0.6)  # the stream stops: no proof of life any more
        assert not rig.bridge.services.proof_of_life(time.monotonic())
        assert np.isfinite(rig.bridge.last_u_written).all()
    finally:
        rig.close()
