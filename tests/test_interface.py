"""Claims: every filter a user can name (dobcbf.filter.FILTERS, each shipped configuration, both
backends) is a dobcbf.interface.SafetyFilter, and its step's info is a FilterInfo: the required
keys with their types, only documented keys, a documented status."""

from __future__ import annotations

import typing

import numpy as np
import pytest

from dobcbf.filter import CONFIGS, FILTERS, make_filter
from dobcbf.interface import REQUIRED_INFO, STATUSES, FilterInfo, SafetyFilter
from dobcbf.models import Quadrotor2D, Unicycle, simulate_step

HINTS = typing.get_type_hints(FilterInfo)
SCALAR_TYPES = {
    "bound": float,
    "slack": float,
    "solve_us": float,
    "step_us": float,
    "intervened": bool,
    "status": str,
    "margin": float,
    "disturbance_in_class": bool,
    "out_of_class": bool,
}


def _cases():
    for model in (Unicycle, Quadrotor2D):
        for name in FILTERS:
            if name == "dob-cbf":
                for config in CONFIGS:
                    for backend in ("c", "python"):
                        yield model, name, {"config": config, "backend": backend}
            else:
                yield model, name, {}


@pytest.mark.parametrize(("model_cls", "name", "params"), list(_cases()))
def test_every_named_filter_speaks_the_protocol(model_cls, name, params):
    model = model_cls()
    filt = make_filter(model, name, **params)
    assert isinstance(filt, SafetyFilter)
    assert filt.backend in ("c", "python")
    rng = np.random.default_rng(0)
    x = model.x0 if hasattr(model, "x0") else np.asarray(getattr(model, "start", np.zeros(3)))
    if isinstance(model, Quadrotor2D):
        x = np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    filt.reset(x, u_applied=np.full(model.m, 0.1))
    for _ in range(5):
        u_rl = rng.uniform(model.u_min, model.u_max)
        u, info = filt.step(x, u_rl)
        assert u.shape == (model.m,) and np.all(np.isfinite(u))
        assert set(REQUIRED_INFO) <= set(info), sorted(set(REQUIRED_INFO) - set(info))
        assert set(info) <= set(HINTS), sorted(set(info) - set(HINTS))
        assert info["status"] in STATUSES
        for key, typ in SCALAR_TYPES.items():
            if key in info:
                assert isinstance(info[key], typ | np.floating | np.bool_), (key, info[key])
        assert np.asarray(info["d_hat"]).shape == (model.n,)
        x = simulate_step(model, x, u)


def test_reset_refuses_a_non_finite_held_command():
    filt = make_filter(Unicycle(), "dob-cbf", config="paper", backend="python")
    with pytest.raises(ValueError, match="u_applied"):
        filt.reset(np.zeros(3), u_applied=np.array([np.nan, 0.0]))
