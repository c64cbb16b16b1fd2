"""The failsafe command: what the bridge sends instead of the policy's command.

``failsafe.safe_command`` in the config:

- ``"default"`` / ``"hold"``: the quadrotor holds the position where the failsafe engaged with
  the core's PD tracker (a fixed reference: radius 0), because a constant thrust does not
  stabilise its attitude; the unicycle stops (zero speeds).
- ``"hover"``: hover thrust on every rotor (quadrotor) / zero speeds (unicycle), constant.
- ``"zero"``: all inputs zero.
- a list of numbers: that constant input.

Without a fresh state nothing can be stabilised: every mode then sends its constant fallback
(hover thrust / zero speeds, or the list).
"""

from __future__ import annotations

import numpy as np

from . import wire

NAMED = ("default", "hold", "hover", "zero")


class SafeCommand:
    def __init__(self, model, spec):
        self.model = model
        self.kind = wire.model_kind(model)
        self._hold = None
        if isinstance(spec, str):
            if spec not in NAMED:
                raise ValueError(
                    f"failsafe.safe_command: {spec!r} is not one of {', '.join(NAMED)} or a list"
                )
            self.mode = "hold" if spec == "default" else spec
            if spec == "zero":
                self.constant = np.zeros(model.m)
            else:
                self.constant = wire.default_safe_command(model)
        else:
            u = np.asarray(spec, float)
            if u.shape != (model.m,) or not np.all(np.isfinite(u)):
                raise ValueError(
                    f"failsafe.safe_command: {self.kind} needs {model.m} finite inputs, "
                    f"got {spec!r}"
                )
            if np.any(u < model.u_min) or np.any(u > model.u_max):
                raise ValueError(
                    f"failsafe.safe_command {spec!r} outside the input box "
                    f"[{model.u_min.tolist()}, {model.u_max.tolist()}]"
                )
            self.mode = "constant"
            self.constant = u

    def engage(self, x: np.ndarray | None) -> None:
        """Called when a failsafe starts: fixes the point to hold."""
        self._hold = None
        if self.mode == "hold" and self.kind == "quadrotor2d" and x is not None:
            from dobcbf.controllers import QuadrotorPdTracker

            self._hold = QuadrotorPdTracker(self.model, radius=0.0, center=(x[0], x[1]))

    def __call__(self, t: float, x: np.ndarray | None) -> np.ndarray:
        if x is None:
            return self.constant.copy()
        if self.mode == "hold" and self.kind == "quadrotor2d":
            if self._hold is None:
                self.engage(x)
            return np.asarray(self._hold(t, x), float)
        return self.constant.copy()
