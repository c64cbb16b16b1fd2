"""The plant stub's ground-truth safe set: what counts as a violation in its CSV.

Physical sets, without the filter's design margins: the quadrotor's keep-in disc of
``model.safe_radius``; for the unicycle, its position outside every obstacle disc at the
obstacle's real radius (no look-ahead point, no 1.2 margin). Built from the core's barrier
classes so the geometry has one implementation.
"""

from __future__ import annotations

import numpy as np

from dobcbf.barriers import KeepInDisc, KeepOutDisc


class SafeSet:
    def __init__(self, model):
        name = type(model).__name__
        if name == "Quadrotor2D":
            self.barriers = [KeepInDisc(model, model.safe_radius)]
        elif name == "Unicycle":
            self.barriers = [
                KeepOutDisc(model, row[:2], row[2], look_ahead=0.0) for row in model.obstacles
            ]
        else:
            raise ValueError(f"no safe set for model {name}")

    def h_min(self, x: np.ndarray) -> float:
        """Smallest barrier value; negative means the state is outside the safe set."""
        return float(min(b.h(x) for b in self.barriers))
