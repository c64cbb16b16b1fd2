"""The DOB-CBF safety filter (paper eq. 12) and the GP-CBF baseline (Cheng et al. 2019).

One step: observer update with the new measurement and the input applied since the previous one
(``d_hat``), one DOB-CBF row per barrier, then the QP of :mod:`dobcbf.qp`. No I/O.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence

import numpy as np

from dobcbf._validate import check_finite_array
from dobcbf.barriers import Barrier, dob_cbf_row, paper_barriers
from dobcbf.models import ControlAffineModel, Quadrotor2D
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


def _solve(qp: CbfQp, u_rl, A, b, h, d_hat, bound, t0):
    """Solve the step's QP and assemble the ``info`` every filter reports."""
    res = qp.solve(u_rl, A, b)
    info = {
        "h": h,
        "d_hat": d_hat,
        "bound": bound,
        "intervened": res.status != "unchanged",
        "slack": res.slack,
        "status": res.status,
        "solve_us": res.solve_us,
        "step_us": (time.perf_counter() - t0) * 1e6,
        "rows": (A, b),
    }
    return res.u, info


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

    backend = "python"  # the numpy reference (dobcbf.core.CoreFilter: "c")

    def __init__(
        self,
        model: ControlAffineModel,
        barriers: Sequence[Barrier],
        observer: DisturbanceObserver | None,
        P=None,
    ):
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
        self._check_qp: CbfQp | None = None  # certified_set's feasibility test
        self._mask = np.zeros(model.n)
        self._mask[list(model.disturbance_channels)] = 1.0
        self._u_prev: np.ndarray | None = None
        self._x0: np.ndarray | None = None

    @classmethod
    def for_model(
        cls,
        model: ControlAffineModel,
        config: str | None = None,
        *,
        backend: str = "c",
        latency: float = 0.0,
        state_error=None,
        slew_rate=None,
        **params,
    ):
        """The shipped configuration for ``model``.

        ``backend="c"`` (default): the filter stepped by the compiled core
        (:class:`dobcbf.core.CoreFilter`, the same code as the FMUs) wherever the core
        implements the configuration; otherwise (custom barriers or models, ``bound="lemma"``,
        the robust unicycle, ...) the numpy reference, chosen automatically. ``backend="python"``:
        the numpy reference always (its internals: ``cert``, ``deployed_boxes``, ``qp``, ...).
        ``filt.backend`` says which was built (``"c"`` or ``"python"``); a reference built in
        place of the core keeps the core's reason in ``filt.core_refused``.

        ``latency`` (s) and ``state_error`` (per state): the loop as deployed, certified by
        ``config="robust"`` only (any other configuration refuses a non-zero value, by name).
        ``slew_rate`` is not implemented yet: a value is refused, not ignored.

        ``config=None`` (default): ``"robust"`` for the quadrotor, ``"paper"`` otherwise.
        ``config="robust"``: :func:`dobcbf.robust.robust_filter` (quadrotor: the braking
        certificate valid for any command; unicycle: the stopping-backup certificate).

        ``config="paper"``: the paper's barriers (:func:`dobcbf.barriers.paper_barriers`,
        parameters ``margin``, ``look_ahead``, ``gamma``), the DOB with ``a`` (1.0), ``T``
        (``model.dt``) and the empirical bound :data:`DEFAULT_BOUNDS` (override with
        ``theta=``/``bound=``; ``bound="lemma"`` uses Lemma 1 with ``l_d``, ``b_d``), weight ``P``.
        ``config="nominal"``: the same barriers without any disturbance estimate (the nominal-model
        CBF the paper improves on).
        """
        if backend not in ("c", "python"):
            raise ValueError(f"backend must be 'c' or 'python', got {backend!r}")
        if slew_rate is not None:
            raise ValueError(
                f"slew_rate = {slew_rate!r}: a slew-rate limit is not implemented yet; "
                "leave slew_rate=None"
            )
        filt = cls._reference(model, config, latency, state_error, params)
        if backend == "python" or type(filt) is GpCbfFilter:
            return _mark_python(filt, None)
        from dobcbf import core

        try:
            return core.from_reference(filt)
        except ValueError as exc:  # what the core does not implement: the reference steps
            return _mark_python(filt, str(exc))
        except (OSError, RuntimeError) as exc:  # no usable library: say so, keep working
            msg = f"dobcbf: the compiled core is unavailable ({exc}); stepping the Python reference"
            warnings.warn(msg, RuntimeWarning, stacklevel=2)
            return _mark_python(filt, str(exc))

    @classmethod
    def _reference(cls, model, config, latency, state_error, params):
        """The numpy reference of :meth:`for_model` (its parameters, checks and messages)."""
        if config is None:
            config = default_config(model)
        deployed = latency != 0.0 or state_error is not None
        if config == "robust":
            from dobcbf.robust import robust_filter

            if deployed:  # only passed when set: models without a deployed loop refuse by name
                params = {**params, "latency": latency, "state_error": state_error}
            return robust_filter(model, **params)
        if config not in ("paper", "nominal"):
            raise ValueError(f"unknown config {config!r}; choose 'robust', 'paper' or 'nominal'")
        if deployed:
            raise ValueError(
                f"latency = {latency!r} / state_error = {state_error!r}: only config='robust' "
                f"certifies the loop as deployed, not config={config!r}"
            )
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

    def certified_set(self, x) -> bool:
        """Start states the guarantee's premise holds at: every barrier ``h(x) >= 0`` *and* the
        first step's QP is feasible (:meth:`first_step_feasible`).

        The DOB-CBF argument (rows hold at every step, so no ``h`` crosses zero) needs a
        feasible QP; at ``reset`` the observer has no estimate yet (``d_hat = 0``) and the rows
        carry its largest bound (the first period's ``theta``), so a state with ``h >= 0`` can
        still have no input in the box satisfying every row (the unicycle: a heading tangent to a
        margin disc, or the cusp between two overlapping ones). This is the premise at the first
        step only: it does not prove the QP stays feasible later (not an invariance proof).
        """
        x = check_finite_array("x", x, (self.model.n,))
        if not all(bar.h(x) >= 0 for bar in self.barriers):
            return False
        return self.first_step_feasible(x)

    def first_step_rows(self, x) -> tuple[np.ndarray, np.ndarray]:
        """The rows ``A u + b >= 0`` the first ``step`` after ``reset(x)`` solves: ``d_hat = 0``
        and the observer's bound at ``t = 0``."""
        x = check_finite_array("x", x, (self.model.n,))
        if self.observer is None:
            delta, delta_vec = 0.0, None
        else:
            delta, delta_vec = self.observer.bound(0.0), self.observer.bound_vector(0.0)
        zero = np.zeros(self.model.n)
        A, b, _ = self._rows(x, self.model.f(x), self.model.g(x), zero, delta, delta_vec)
        return A, b

    def first_step_feasible(self, x) -> bool:
        """Whether some input in the box satisfies every first-step row (:meth:`first_step_rows`),
        decided by the filter's own QP (its own QP object, so ``step``'s solver is untouched): the
        same feasibility test ``step`` applies, to ~1e-9 of the rows' scale. A solver failure
        counts as infeasible."""
        A, b = self.first_step_rows(x)
        if self._check_qp is None:
            self._check_qp = CbfQp(self.P, self.model.u_min, self.model.u_max, len(self.barriers))
        centre = 0.5 * (self.model.u_min + self.model.u_max)
        return self._check_qp.solve(centre, A, b).status in ("unchanged", "solved")

    def reset(self, x0, u_applied=None) -> None:
        """Start a run at ``x0`` (resets the observer). ``u_applied``, the command the actuators
        hold (:class:`dobcbf.interface.SafetyFilter`), is checked but changes nothing: in the
        ideal loop this filter certifies, the first step's command acts from ``x0`` on."""
        if u_applied is not None:
            check_finite_array("u_applied", u_applied, (self.model.m,))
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
            obs = self.observer
            # x and u_prev were validated here and by the QP; skip the observer's own checks
            d_hat = obs.update(x, None) if self._u_prev is None else obs._propagate(x, self._u_prev)
            delta, delta_vec = obs.bound(obs.t), obs.bound_vector(obs.t)
        else:
            d_hat, delta, delta_vec = np.zeros(self.model.n), 0.0, None
        fx, gx = self.model.f(x), self.model.g(x)
        A, b, h = self._rows(x, fx, gx, d_hat, delta, delta_vec)
        u_safe, info = _solve(self.qp, u_rl, A, b, h, d_hat, delta, t0)
        self._u_prev = u_safe
        return u_safe.copy(), info

    def _rows(self, x, fx, gx, d_hat, delta, delta_vec):
        """One DOB-CBF row per barrier: ``A u + b >= 0``, and the barrier values ``h``."""
        k = len(self.barriers)
        A, b, h = np.empty((k, self.model.m)), np.empty(k), np.empty(k)
        for i, bar in enumerate(self.barriers):
            A[i], b[i], h[i] = dob_cbf_row(bar, x, fx, gx, d_hat, delta, delta_vec, self._mask)
        return A, b, h


def _mark_python(filt, refused: str | None):
    """``filt`` (a numpy filter) labelled as the Python backend, with the core's reason."""
    filt.backend = "python"
    if refused is not None:
        filt.core_refused = refused
    return filt


class GpCbfFilter:
    """The paper's baseline (Cheng et al. 2019): a Gaussian-process model of the disturbance,
    learned from the filter's own transitions, in the same QP.

    One scikit-learn GP per disturbance channel maps the state to the disturbance observed on
    the last transition, ``(x_k - x_{k-1}) / dt - (F(x_{k-1}) + F(x_k)) / 2`` with
    ``F = f + g u_{k-1}`` (a trapezoidal estimate of the residual). The rows use the GP mean as
    ``d_hat`` and the per-channel margin ``k_d * sigma`` (the ``-k_d |dh/dx| sigma`` term).
    Before the first fit the model is the nominal one (mean 0, no margin), as in the paper.

    ``max_points`` caps the data (the newest kept), ``refit_every`` refits after that many new
    points (``None``: at every ``reset``, i.e. once an episode), learning stops after
    ``learn_episodes`` episodes.
    """

    backend = "python"  # the numpy reference (dobcbf.core.CoreFilter: "c")

    def __init__(
        self,
        model: ControlAffineModel,
        barriers: Sequence[Barrier],
        k_d: float = 3.0,
        max_points: int = 3000,
        refit_every: int | None = None,
        learn_episodes: int = 100,
        P=None,
        seed: int = 0,
    ):
        from dobcbf._validate import check_positive

        self.k_d = check_positive("k_d", k_d)
        if int(max_points) < 2:
            raise ValueError(f"max_points must be >= 2, got {max_points!r}")
        if refit_every is not None and int(refit_every) < 1:
            raise ValueError(f"refit_every must be >= 1 or None, got {refit_every!r}")
        self.max_points, self.refit_every = int(max_points), refit_every
        self.learn_episodes, self.seed = int(learn_episodes), seed
        self._inner = DobCbfFilter(model, barriers, None, P)
        self.model, self.barriers = model, self._inner.barriers
        self.channels = list(model.disturbance_channels)
        self._X: list[np.ndarray] = []
        self._Y: list[np.ndarray] = []
        self._new_points = 0
        self._gps = None
        self.episodes = 0
        self.fit_seconds = 0.0
        self._x_prev: np.ndarray | None = None
        self._u_prev: np.ndarray | None = None

    @classmethod
    def for_model(cls, model: ControlAffineModel, **params):
        """The paper's barriers (as :meth:`DobCbfFilter.for_model`) with the GP baseline."""
        keys = ("k_d", "max_points", "refit_every", "learn_episodes", "P", "seed")
        own = {k: params.pop(k) for k in keys if k in params}
        return cls(model, paper_barriers(model, **params), **own)

    @property
    def learning(self) -> bool:
        return self.episodes <= self.learn_episodes

    def reset(self, x0, u_applied=None) -> None:
        if self._new_points and self.refit_every is None and self.learning:
            self.fit()
        self._inner.reset(x0, u_applied)
        self.episodes += 1
        self._x_prev = None
        self._u_prev = None

    def fit(self) -> None:
        """Fit one GP per channel on the stored data (hyper-parameters by marginal likelihood)."""
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

        if len(self._X) < 2:
            return
        t0 = time.perf_counter()
        X, Y = np.array(self._X), np.array(self._Y)
        gps = []
        for j in range(Y.shape[1]):
            kernel = ConstantKernel(1.0) * RBF(np.ones(X.shape[1])) + WhiteKernel(1e-2)
            gp = GaussianProcessRegressor(kernel, normalize_y=True, random_state=self.seed)
            gps.append(gp.fit(X, Y[:, j]))
        self._gps = gps
        self._new_points = 0
        self.fit_seconds += time.perf_counter() - t0

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GP mean and standard deviation of the disturbance at ``x`` (full-state vectors)."""
        mean, std = np.zeros(self.model.n), np.zeros(self.model.n)
        if self._gps is not None:
            for j, gp in zip(self.channels, self._gps):
                mu, sd = gp.predict(x[None, :], return_std=True)
                mean[j], std[j] = mu[0], sd[0]
        return mean, std

    def _record(self, x: np.ndarray) -> None:
        mdl, u = self.model, self._u_prev
        nominal = 0.5 * (mdl.f(self._x_prev) + mdl.g(self._x_prev) @ u + mdl.f(x) + mdl.g(x) @ u)
        residual = (x - self._x_prev) / mdl.dt - nominal
        self._X.append(self._x_prev.copy())
        self._Y.append(residual[self.channels])
        if len(self._X) > self.max_points:
            del self._X[0], self._Y[0]
        self._new_points += 1
        if self.refit_every is not None and self._new_points >= self.refit_every:
            self.fit()

    def step(self, x, u_rl):
        if self.episodes == 0:
            raise RuntimeError("GpCbfFilter.step called before reset(x0)")
        x = check_finite_array("x", x, (self.model.n,))
        u_rl = check_finite_array("u_rl", u_rl, (self.model.m,))
        if self._x_prev is not None and self.learning:
            self._record(x)
        t0 = time.perf_counter()
        mean, std = self.predict(x)
        inner = self._inner
        fx, gx = self.model.f(x), self.model.g(x)
        A, b, h = inner._rows(x, fx, gx, mean, 0.0, self.k_d * std)
        bound = float(np.linalg.norm(self.k_d * std))
        u_safe, info = _solve(inner.qp, u_rl, A, b, h, mean, bound, t0)
        self._x_prev, self._u_prev = x, u_safe
        return u_safe.copy(), info


# ---- the registry: every CLI and config reads filter names and configurations from here ------

# DobCbfFilter.for_model's configurations (None: the model's own, robust for the quadrotor).
CONFIGS = ("robust", "paper", "nominal")


def default_config(model) -> str:
    """The configuration :meth:`DobCbfFilter.for_model` builds without ``config``: ``robust``
    for the quadrotor, ``paper`` otherwise."""
    return "robust" if isinstance(model, Quadrotor2D) else "paper"


class PassThrough:
    """The ``none`` filter: ``u_rl`` unchanged, with the filter ``info`` keys."""

    backend = "python"

    def __init__(self, model):
        self.model = model

    def reset(self, x0, u_applied=None) -> None:
        pass

    def step(self, x, u_rl):
        u = np.array(u_rl, dtype=float)
        info = {
            "d_hat": np.zeros(self.model.n),
            "bound": 0.0,
            "intervened": False,
            "slack": 0.0,
            "status": "none",
            "solve_us": 0.0,
        }
        return u, info


def _none(model, **params):
    if params:
        raise ValueError(f"filter 'none' takes no parameters, got {sorted(params)}")
    return PassThrough(model)


# name -> factory(model, **params): the filters a run, an evaluation or the bridge can name.
FILTERS = {
    "none": _none,
    "dob-cbf": lambda model, **params: DobCbfFilter.for_model(model, **params),
    "gp-cbf": lambda model, **params: GpCbfFilter.for_model(model, **params),
}
# Former names and what they are now (one way to name each filter).
RENAMED = {"nominal-cbf": "dob-cbf with config='nominal' (--filter dob-cbf --config nominal)"}


def make_filter(model, name: str, **params):
    """The filter ``name`` of :data:`FILTERS` for ``model``: ``none`` (pass-through),
    ``dob-cbf`` (:meth:`DobCbfFilter.for_model`, ``config=`` one of :data:`CONFIGS`; the
    nominal-model CBF is ``config="nominal"``) or ``gp-cbf`` (the GP baseline); ``params`` go
    to the filter's ``for_model``."""
    if name in RENAMED:
        raise ValueError(f"filter {name!r} is now {RENAMED[name]}")
    try:
        factory = FILTERS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown filter {name!r}; choose one of {', '.join(FILTERS)}") from None
    return factory(model, **params)
