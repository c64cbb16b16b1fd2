"""dobcbf: a disturbance-observer based high-order CBF safety filter for RL controllers.

The math lives here (models, observer, barriers, filter); ``dobcbf.sim`` (environments, training,
experiments, plant stub) and ``dobcbf.bridge`` (the inline MAVLink/CAN process) build on it.
"""

__version__ = "0.1.0"
