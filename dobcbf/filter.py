"""The DOB-CBF safety filter (paper eq. 12) and the GP-CBF baseline (Cheng et al. 2019).

One step: observer update with the new measurement and the input applied since the previous one
(``d_hat``), one DOB-CBF row per barrier, then the QP of :mod:`dobcbf.qp`. No I/O.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from dobcbf._validate import check_finite_array
from dobcbf.barriers import Barrier, dob_cbf_row, paper_barriers
from dobcbf.models import ControlAffineModel
from dobcbf.observer import DisturbanceObserver
from dobcbf.qp import CbfQp

# Empirical error bounds (paper Remark 2) of the shipped models' default disturbances, per
# channel, for t >= T (``gamma``) and for the first period where d_hat = 0 (``theta``).
# Measured by ``dobcbf.bounds.measure_default_bound`` (1.5x the worst error seen over random and
# scripted commands); ``tests/test_observer.py`` re-measures them and fails if they stop covering.
DEFAULT_BOUNDS = {
    "Unicycle": {"theta": (0.6, 0.6, 0.0), "gamma": (0.2, 0.2, 0.0)},
    "Quadrotor2D": {
        "theta": (0.0, 0.0, 0.0, 1.0, 4.0, 250.0),
        "gamma": (0.0, 0.0, 0.0, 0.3, 1.0, 150.0),
    },
}


class DobCbfFilter:
    """Minimally modifies ``u_rl`` so that every barrier's DOB-CBF row holds.

    ``step(x, u_rl) -> (u_safe, info)``: ``x`` is the new measurement, ``u_rl`` the policy's
    command. The observer is updated with ``x`` and the previously *returned* ``u_safe`` (the
    command that was applied), then the QP is solved. ``info``: ``h`` (barrier values at ``x``),
    ``d_hat``, ``bound``, ``intervened``, ``slack``, ``status``, ``solve_us``, ``rows``.

    Infeasible QP (input limits): the input in U with the smallest uniform violation of the rows,
    closest to ``u_rl`` among those; ``status = "infeasible_relaxed"``, ``slack`` = that
    violation. ``step`` never raises on infeasibility and never returns NaN; it raises
    ``ValueError`` on bad input (NaN/inf, wrong shape).
    """

    def __init__(self, model: ControlAffineModel, barriers: Sequence[Barrier],
                 observer: DisturbanceObserver | None, P=None):  # fmt: skip
        if not barriers:
            raise ValueError("barriers must hold at least one barrier")
        self.model = model
        self.barriers = list(barriers)
        self.observer = observer
        P = np.eye(model.m) if P is None else check_finite_array("P", P, (model.m, model.m))
        if not np.allclose(P, P.T) or np.min(np.linalg.eigvalsh(P)) <= 0:
            raise ValueError(f"P must be symmetric positive definite, got {P.tolist()}")
        self.P = P
        self.qp = CbfQp(P, model.u_min, model.u_max, len(self.barriers))
        self._mask = np.zeros(model.n)
        self._mask[list(model.disturbance_channels)] = 1.0
        self._u_prev: np.ndarray | None = None
        self._x0: np.ndarray | None = None

    @classmethod
    def for_model(cls, model: ControlAffineModel, config: str = "paper", **params):
        """The shipped configuration for ``model``.

        ``config="paper"``: the paper's barriers (:func:`dobcbf.barriers.paper_barriers`,
        parameters ``margin``, ``look_ahead``, ``gamma``), the DOB with ``a`` (1.0), ``T``
        (``model.dt``) and the empirical bound :data:`DEFAULT_BOUNDS` (override with
        ``theta=``/``bound=``; ``bound="lemma"`` uses Lemma 1 with ``l_d``, ``b_d``), weight ``P``.
        ``config="nominal"``: the same barriers without any disturbance estimate (the nominal-model
        CBF the paper improves on).
        """
        if config not in ("paper", "nominal"):
            raise ValueError(f"unknown config {config!r}; choose 'paper' or 'nominal'")
        obs_keys = ("a", "T", "l_d", "b_d", "theta", "bound", "substeps")
        obs_params = {k: params.pop(k) for k in obs_keys if k in params}
        P = params.pop("P", None)
        barriers = paper_barriers(model, **params)
        if config == "nominal":
            return cls(model, barriers, None, P)
        bound = obs_params.pop("bound", None)
        defaults = DEFAULT_BOUNDS.get(type(model).__name__)
        if bound == "lemma" or (bound is None and defaults is None):
            observer = DisturbanceObserver(model, **obs_params)
        else:
            obs_params.setdefault("theta", defaults["theta"] if defaults else None)
            gamma = defaults["gamma"] if bound is None else bound
            observer = DisturbanceObserver(model, gamma=gamma, **obs_params)
        return cls(model, barriers, observer, P)

    def reset(self, x0) -> None:
        """Start a run at ``x0`` (resets the observer)."""
        self._x0 = check_finite_array("x0", x0, (self.model.n,))
        if self.observer is not None:
            self.observer.reset(self._x0)
        self._u_prev = None

    def step(self, x, u_rl):
        if self._x0 is None:
            raise RuntimeError("DobCbfFilter.step called before reset(x0)")
        x = check_finite_array("x", x, (self.model.n,))
        u_rl = check_finite_array("u_rl", u_rl, (self.model.m,))
        t0 = time.perf_counter()
        if self.observer is not None:
            d_hat = self.observer.update(x, self._u_prev)
            t = self.observer.t
            delta = self.observer.bound(t)
            delta_vec = self.observer.bound_vector(t)
        else:
            d_hat, delta, delta_vec = np.zeros(self.model.n), 0.0, None
        fx, gx = self.model.f(x), self.model.g(x)
        A = np.empty((len(self.barriers), self.model.m))
        b = np.empty(len(self.barriers))
        for i, bar in enumerate(self.barriers):
            A[i], b[i] = dob_cbf_row(bar, x, fx, gx, d_hat, delta, delta_vec, self._mask)
        res = self.qp.solve(u_rl, A, b)
        self._u_prev = res.u
        info = {
            "h": np.array([bar.h(x) for bar in self.barriers]),
            "d_hat": d_hat,
            "bound": delta,
            "intervened": res.status != "unchanged",
            "slack": res.slack,
            "status": res.status,
            "solve_us": res.solve_us,
            "step_us": (time.perf_counter() - t0) * 1e6,
            "rows": (A, b),
        }
        return res.u.copy(), info
