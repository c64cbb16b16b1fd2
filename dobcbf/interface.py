"""What every safety filter offers its callers: the :class:`SafetyFilter` protocol and the typed
``info`` (:class:`FilterInfo`) its ``step`` returns.

The envs, the bridge, ``dobcbf verify`` and the FMU cross-checks read filters through this and
nothing else, whichever class (numpy reference, compiled core, GP baseline, pass-through) steps.
"""

from __future__ import annotations

from typing import Protocol, TypedDict, runtime_checkable

import numpy as np

# Decisions a step reports in ``info["status"]``.
STATUSES = (
    "unchanged",  # u_rl was safe and is returned as it is
    "solved",  # u_rl was changed to the nearest safe input
    "infeasible_relaxed",  # no input meets every row: the least violating one (``slack`` > 0)
    "solver_failed",  # the QP solver failed: the failsafe input
    "out_of_class",  # robust quadrotor: the disturbance left its class, the recovery input
    "none",  # the pass-through filter: nothing was checked
)


class FilterInfo(TypedDict, total=False):
    """``info`` of one step. Every filter reports the first seven keys; the others where they
    mean something (the QP rows for the QP filters, the certificate's margin for the robust
    ones, the class monitor for the robust quadrotor)."""

    d_hat: np.ndarray  # disturbance estimate used for this step, per state
    bound: float  # norm of the observer error bound in force
    intervened: bool  # u_safe differs from u_rl
    slack: float  # largest row violation of u_safe (0 unless infeasible_relaxed)
    status: str  # one of STATUSES
    solve_us: float  # the decision itself (QP or certificate), microseconds
    step_us: float  # the whole step call, microseconds
    h: np.ndarray  # barrier values at the measurement (>= 0: safe)
    rows: tuple[np.ndarray, np.ndarray]  # the QP's constraint rows (A, b): A u >= b
    margin: float  # robust: certificate margin (>= 0: the measurement is certified)
    disturbance_in_class: bool  # robust quadrotor: d_hat is explained by the declared class
    out_of_class: bool  # robust quadrotor: latched once the estimate left the class
    thrust_loss_interval: tuple[float, float] | None  # robust quadrotor: the loss d_hat admits


REQUIRED_INFO = ("d_hat", "bound", "intervened", "slack", "status", "solve_us")


@runtime_checkable
class SafetyFilter(Protocol):
    """A safety filter between a policy and the actuators.

    ``reset(x0, u_applied=None)`` starts an episode at ``x0`` (``u_applied``: the command the
    actuators hold, where the loop has latency); ``step(x, u_rl)`` takes the new measurement and
    the policy's command and returns the command to apply and its :class:`FilterInfo`.
    ``backend`` says what steps it (``"c"``: the compiled core, ``"python"``: numpy).
    """

    backend: str
    model: object

    def reset(self, x0, u_applied=None) -> None: ...

    def step(self, x, u_rl) -> tuple[np.ndarray, FilterInfo]: ...
