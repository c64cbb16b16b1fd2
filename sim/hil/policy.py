"""The policy stub: a scripted controller or a saved SAC policy streaming MAVLink commands.

It listens for the vehicle state (``ODOMETRY`` / ``HIL_STATE_QUATERNION``, relayed by the bridge
or sent by the plant directly) and sends ``HIL_ACTUATOR_CONTROLS`` normalised as PX4 does
(see :mod:`dobcbf.bridge.wire`). Real time: one command every ``dt`` from the latest state.
Lockstep: one command per new state sample (for deterministic tests).
"""

from __future__ import annotations

import logging
import math
import select
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dobcbf.bridge import wire
from dobcbf.bridge.mavlink_link import MavlinkLink, mavlink2
from dobcbf.bridge.transport import open_transport

log = logging.getLogger("dobcbf.policy")

STATE_IDS = {mavlink2.MAVLINK_MSG_ID_ODOMETRY, mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION}


class SacController:
    """A SAC policy saved by ``dobcbf train`` (a ``model.zip`` or its run folder), fed the env's
    own observation; its action is the command ``u_rl`` in model units (as in training, where
    the safety-filter wrapper passes it on unchanged).

    The observation layout belongs to the envs in :mod:`dobcbf.sim`: a fresh env of the same
    model builds it from the measured state (``observation_at``, its step from the time).
    """

    def __init__(self, model, path: str):
        from dobcbf.sim.envs.quadrotor import Quadrotor2DEnv
        from dobcbf.sim.envs.unicycle import UnicycleEnv
        from dobcbf.sim.rl.evaluate import load_policy  # training's loader (zip or run dir)

        p = Path(path)
        if not (p.is_file() or (p / "model.zip").is_file()):
            raise FileNotFoundError(f"--sac {path!r}: no such policy zip or run folder")
        self.model = model
        self.sac = load_policy(p)
        env_cls = Quadrotor2DEnv if wire.model_kind(model) == "quadrotor2d" else UnicycleEnv
        self.env = env_cls()
        self.env.reset(seed=0)
        expected = self.env.observation_space.shape
        got = self.sac.observation_space.shape
        if expected != got:
            raise ValueError(
                f"SAC policy {path!r} expects observations {got}, the env gives {expected}"
            )

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        obs = self.env.observation_at(x, int(round(t / self.model.dt)))
        action, _ = self.sac.predict(obs, deterministic=True)
        return np.clip(np.asarray(action, float), self.model.u_min, self.model.u_max)


class ConstantAttack:
    """Quadrotor attack commands for the real-time tests: ``flip`` (one rotor full, the other
    off, the sides swapped every ``switch`` seconds of vehicle time: the worst tumble) and
    ``climb`` (both rotors full)."""

    def __init__(self, model, name: str, switch: float = 0.3):
        self.model, self.name, self.switch = model, name, switch

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        hi = np.asarray(self.model.u_max, float)
        if self.name == "climb":
            return hi.copy()
        u = np.zeros(self.model.m)
        side = int(t // self.switch) % 2
        u[side] = hi[side]
        return u


ATTACKS = ("flip", "climb")


def make_controller(name: str, model, seed: int | None = None, sac_path: str | None = None):
    if sac_path:
        return SacController(model, sac_path)
    if name in ATTACKS:
        if wire.model_kind(model) != "quadrotor2d":
            raise ValueError(f"controller {name!r} is for the quadrotor only")
        return ConstantAttack(model, name)
    from dobcbf.controllers import scripted_controller

    return scripted_controller(name, model, seed=seed)


@dataclass
class PolicyCounters:
    states_rx: int = 0
    commands_sent: int = 0
    send_failures: int = 0
    statustext_rx: int = 0


class PolicyRunner:
    def __init__(
        self,
        model,
        controller,
        address: str = "udpin:127.0.0.1:14540",
        lockstep: bool = False,
        rate: float = 0.0,
        system_id: int = 245,
        component_id: int = 190,
        signing_key: bytes | None = None,
        home=wire.DEFAULT_HOME,
        exit_with_plant: bool = True,
        time_scale: float = 1.0,
    ):
        self.model = model
        self.kind = wire.model_kind(model)
        self.controller = controller
        self.actuators = wire.ActuatorMap(model)
        self.decoder = wire.StateDecoder(self.kind, home)
        self.lockstep = lockstep
        if not (math.isfinite(time_scale) and 1.0 <= time_scale <= 100.0):
            raise ValueError(f"time_scale must be in [1, 100], got {time_scale!r}")
        # wall-clock seconds between commands (time_scale: as the plant's --time-scale)
        self.period = (1.0 / rate if rate > 0 else float(model.dt)) * time_scale
        self.link = MavlinkLink(
            "policy", open_transport(address), system_id, component_id, signing_key, link_id=7
        )
        self.counters = PolicyCounters()
        self.x: np.ndarray | None = None
        self.t_usec = -1
        self._last_commanded_usec = -1
        self._stop = False
        self.statustexts: list[str] = []
        self.exit_with_plant = exit_with_plant
        self.plant_done = False

    def stop(self) -> None:
        self._stop = True

    def _read(self) -> bool:
        """Read what arrived; True when a new state sample came in."""
        new = False
        for frame in self.link.read():
            if frame.msg is None:
                continue
            if frame.msgid in STATE_IDS:
                try:
                    x, t_usec = self.decoder.decode(frame.msg)
                except ValueError:
                    continue
                self.counters.states_rx += 1
                if t_usec != self.t_usec:
                    new = True
                self.x, self.t_usec = x, t_usec
            elif (
                frame.msgid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT
                and frame.msg.system_status == mavlink2.MAV_STATE_POWEROFF
                and self.exit_with_plant
            ):
                self.plant_done = True  # the plant finished its run: so does the policy
                self._stop = True
            elif frame.msgid == mavlink2.MAVLINK_MSG_ID_STATUSTEXT:
                self.counters.statustext_rx += 1
                self.statustexts.append(frame.msg.text)
        return new

    def command(self) -> None:
        t = self.t_usec * 1e-6
        u = np.asarray(self.controller(t, self.x), float)
        msg = self.actuators.hil_actuator_controls(u, self.t_usec)
        if self.link.send(msg):
            self.counters.commands_sent += 1
        else:
            self.counters.send_failures += 1
        self._last_commanded_usec = self.t_usec

    def heartbeat(self) -> None:
        self.link.send(
            mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink2.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
                3,
            )
        )

    def run(self, max_commands: int | None = None, duration: float | None = None) -> None:
        start = time.monotonic()
        end = math.inf if duration is None else start + duration
        next_hb = start
        next_cmd = start
        while not self._stop and time.monotonic() < end:
            if max_commands is not None and self.counters.commands_sent >= max_commands:
                break
            now = time.monotonic()
            self.link.poll()
            fd = self.link.transport.fileno()
            deadline = min(next_hb, next_cmd if not self.lockstep else math.inf)
            timeout = max(0.0, min(0.02, deadline - now))
            try:
                select.select([fd] if fd >= 0 else [], [], [], timeout)
            except (OSError, ValueError):
                pass
            if self._read() and self.lockstep and self.t_usec != self._last_commanded_usec:
                self.command()
            now = time.monotonic()
            if not self.lockstep and now >= next_cmd:
                next_cmd += self.period
                if next_cmd < now - 10 * self.period:
                    next_cmd = now + self.period
                if self.x is not None:
                    self.command()
            if now >= next_hb:
                next_hb = now + 1.0
                self.heartbeat()

    def summary(self) -> dict:
        return {"counters": asdict(self.counters), "t_usec": self.t_usec}

    def close(self) -> None:
        self.link.close()
