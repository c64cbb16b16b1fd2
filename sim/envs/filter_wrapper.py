"""The safety filter as a layer around any benchmark env.

``SafetyFilterWrapper(env, filter="dob-cbf")`` takes the policy's command ``u_rl`` (in the
policy's box, model units), asks the filter for ``u_safe`` at the plant's current state and applies
that to the env. The filter (and its observer) lives here, not in the env, and is reset with it.
``info`` gains ``u_rl``, ``u_safe``, ``d_hat``, ``intervened``, ``filter_status``, ``slack``,
``bound``, ``solve_us``, ``filter_us`` and, when the env's true disturbance is on, ``d_true``
(the env's ``disturbance``: ``d(x_k, u_safe_k)``, or with latency ``d`` of the commands that
acted, over the step the estimate is used for) and
``est_error`` (``||d_hat - d_true||`` over the model's disturbance channels).

With a plant whose commands act ``latency > 0`` after their measurement (the env's
``latency``), a filter named here is built for that loop: ``latency = latency_min = latency``, a
known delay (:func:`loop_filter_params`); filters that model no latency are refused by name. The
filter is reset with the command the plant holds (``hold_command``).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from dobcbf import filter as registry

FILTER_CHOICES = tuple(registry.FILTERS)  # the names of dobcbf.filter.FILTERS
NoFilter = registry.PassThrough  # the ``none`` filter


# The filters that model a known latency: dob-cbf with this configuration (its certificate is
# made for the loop as deployed); ``none`` certifies nothing, so it runs in any loop.
LATENCY_CONFIG = "robust"


def loop_filter_params(name: str, model, latency: float, params: dict | None = None) -> dict:
    """The parameters of filter ``name`` for ``model`` in a loop whose commands act ``latency``
    seconds after their measurement: ``params`` plus ``latency = latency_min = latency`` (the
    delay known exactly) for ``dob-cbf`` with ``config='robust'``, ``params`` alone for ``none``
    or at ``latency = 0``. Any other filter is refused with a ``ValueError`` naming it: it
    certifies the ideal loop (the command acting at its measurement), not this one."""
    params = dict(params or {})
    for key in ("latency", "latency_min"):
        if key in params:
            raise ValueError(
                f"filter parameter {key!r} is set from the plant's latency ({latency!r} s); "
                "pass latency to the env (--latency), not to the filter"
            )
    if latency == 0.0 or name == "none":
        return params
    if name == "dob-cbf":
        config = params.get("config") or registry.default_config(model)
        if config == LATENCY_CONFIG:
            return {**params, "latency": latency, "latency_min": latency}
        what = f"filter 'dob-cbf' with config {config!r}"
    else:
        what = f"filter {name!r}"
    raise ValueError(
        f"latency = {latency!r} s: {what} does not model latency (it certifies the command "
        f"acting at its measurement); only dob-cbf with config {LATENCY_CONFIG!r} "
        "(--filter dob-cbf --config robust) or none run in a delayed loop"
    )


def make_filter(name: str, model, **params):
    """A filter by name for ``model`` (:func:`dobcbf.filter.make_filter`): ``none``,
    ``dob-cbf`` (``config=`` paper, robust or nominal) or ``gp-cbf``; ``params`` go to the
    filter's ``for_model``."""
    return registry.make_filter(model, name, **params)


class SafetyFilterWrapper(gym.Wrapper):
    """Puts a safety filter between the policy and ``env``.

    ``filter``: a name of :data:`FILTER_CHOICES` or any object with ``reset(x0)`` and
    ``step(x, u_rl) -> (u_safe, info)``. ``policy_low``/``policy_high``: the policy's command box
    (default: the env's ``policy_low``/``policy_high``); it becomes this wrapper's
    ``action_space``, while ``u_safe`` may use the plant's full input box.
    """

    def __init__(
        self, env: gym.Env, filter="dob-cbf", policy_low=None, policy_high=None, **filter_params
    ):
        super().__init__(env)
        plant = env.unwrapped
        self.model = plant.model
        self.latency = float(getattr(plant, "latency", 0.0))
        if isinstance(filter, str):
            self.filter_name = filter
            params = loop_filter_params(filter, self.model, self.latency, filter_params)
            self.filter = make_filter(filter, self.model, **params)
        else:
            if filter_params:
                raise ValueError("filter parameters only apply when filter is given by name")
            if not (hasattr(filter, "reset") and hasattr(filter, "step")):
                raise ValueError(
                    f"filter must be one of {FILTER_CHOICES} or have reset() and step(), "
                    f"got {type(filter).__name__}"
                )
            self.filter_name = type(filter).__name__
            self.filter = filter
            hi = getattr(filter, "latency", None)
            lo = getattr(filter, "latency_min", hi)
            covered = hi is not None and lo <= self.latency <= hi
            if self.latency and not isinstance(filter, NoFilter) and not covered:
                raise ValueError(
                    f"the plant's commands act latency = {self.latency!r} s after their "
                    f"measurement, but filter {self.filter_name} was built for latency = "
                    f"{hi!r}: build it for a window holding the plant's latency (or name it: "
                    f"{', '.join(FILTER_CHOICES)})"
                )
        if policy_low is None:
            policy_low = getattr(plant, "policy_low", self.model.u_min)
        if policy_high is None:
            policy_high = getattr(plant, "policy_high", self.model.u_max)
        low, high = policy_low, policy_high
        low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
        if low.shape != (self.model.m,) or high.shape != (self.model.m,) or np.any(low >= high):
            raise ValueError(f"policy box must be two ({self.model.m},) arrays with low < high")
        self.action_space = gym.spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        plant = self.env.unwrapped
        if self.latency:  # the actuators hold this until the first command acts
            self.filter.reset(plant.state.copy(), u_applied=plant.hold_command)
        else:
            self.filter.reset(plant.state.copy())
        return obs, info

    def step(self, action):
        u_rl = np.asarray(action, dtype=float)
        if u_rl.shape != (self.model.m,) or not np.all(np.isfinite(u_rl)):
            raise ValueError(
                f"action must be a finite array of shape ({self.model.m},), got {action!r}"
            )
        plant = self.env.unwrapped
        x = plant.state.copy()
        t0 = time.perf_counter()
        u_safe, finfo = self.filter.step(x, u_rl)
        filter_us = (time.perf_counter() - t0) * 1e6
        obs, reward, terminated, truncated, info = self.env.step(u_safe)
        d_hat = np.asarray(finfo.get("d_hat", np.zeros(self.model.n)), dtype=float)
        info.update(
            u_rl=u_rl,
            u_safe=np.asarray(u_safe, dtype=float),
            d_hat=d_hat,
            intervened=bool(finfo.get("intervened", False)),
            filter_status=str(finfo.get("status", "")),
            slack=float(finfo.get("slack", 0.0)),
            bound=float(np.max(finfo.get("bound", 0.0))),
            solve_us=float(finfo.get("solve_us", 0.0)),
            filter_us=filter_us,
        )
        if plant.disturbance:
            d_true = np.asarray(info["disturbance"], dtype=float)  # d(x, what acted)
            ch = list(self.model.disturbance_channels)
            info["d_true"] = d_true
            info["est_error"] = float(np.linalg.norm(d_hat[ch] - d_true[ch]))
        return obs, reward, terminated, truncated, info
