"""Claims about the robust unicycle filter: its backup keeps the certificate, any command is
filtered safely from the certified set, with latency too, and the ideal-loop filter fails in a
delayed loop."""

import numpy as np
import pytest

from dobcbf.deployed import delayed_step
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Unicycle, simulate_step
from dobcbf.unicycle_robust import RobustUnicycleFilter
from dobcbf.verify import batch_policy, unicycle_disturbance


def _slips(rng, n):
    s = rng.uniform(0.0, 0.4, n)
    s[: n // 4], s[n // 4 : n // 2] = 0.4, 0.0
    return s


def test_backup_never_lowers_the_certificate():
    """One step of the backup from certified states, under slips at the class's ends and inside:
    ``W`` does not decrease (the continuous-time argument, checked on the sampled plant)."""
    model, rng = Unicycle(), np.random.default_rng(0)
    filt = RobustUnicycleFilter(model)
    x = filt.sample_certified(rng, 3000)
    slip = _slips(rng, len(x))
    u = filt.backup(x[:, 2])
    x1 = simulate_step(model, x, u, disturbance=unicycle_disturbance(slip), substeps=8)
    assert np.all(filt.value(x1) >= filt.value(x) - 1e-9)
    assert np.all(filt.worst_margin(x, u, np.zeros_like(u)) >= 0.0)


def _run(filt, model, policy, n, steps, latency, rng):
    x = filt.sample_certified(rng, n)
    slip = _slips(rng, n)
    lat = np.asarray(latency, float) * np.ones(n)
    pol = batch_policy(model, policy, n, rng)
    cmds = [np.zeros((n, 2))] * 3
    worst_clear, worst_w = np.inf, np.inf
    for k in range(steps):
        u, _, _ = filt.decide(x, pol(k * model.dt, x), cmds[0])
        cmds = [u, cmds[0], cmds[1]]
        nxt, sw = np.empty_like(x), np.empty_like(x)
        for ell in np.unique(lat):
            j = np.nonzero(lat == ell)[0]
            nxt[j], sw[j] = delayed_step(
                model,
                x[j],
                [c[j] for c in cmds],
                float(ell),
                unicycle_disturbance(slip[j]),
                return_switch=True,
            )
        x = nxt
        worst_clear = min(worst_clear, float(np.min(filt.clearance(x[:, :2]))))
        worst_w = min(worst_w, float(np.min(filt.value(sw))))
    return worst_clear, worst_w


@pytest.mark.parametrize("policy", ["random", "outward"])
def test_any_command_keeps_the_margin_in_the_ideal_loop(policy):
    model, rng = Unicycle(), np.random.default_rng(1)
    filt = RobustUnicycleFilter(model)
    clear, w = _run(filt, model, policy, 100, 100, 0.0, rng)
    assert clear >= 0.0 and w >= 0.0


@pytest.mark.slow
def test_a_known_latency_of_one_step_keeps_the_margin_and_the_certified_set():
    """``latency = latency_min = 0.2 s`` (one step, as a Jacobi master or a fixed pipeline): the
    scripted adversary never enters a margin disc and ``W`` stays >= 0 wherever a command starts
    acting. (A latency anywhere in ``[0, 0.2]`` is certified step by step too, but the backup
    then does not always pass: docs/robust-unicycle.md gives the measured figures.)"""
    model, rng = Unicycle(), np.random.default_rng(2)
    filt = RobustUnicycleFilter(model, latency=0.2, latency_min=0.2)
    clear, w = _run(filt, model, "outward", 60, 80, 0.2, rng)
    assert clear >= 0.0 and w >= 0.0


@pytest.mark.slow
def test_the_ideal_loop_filter_fails_with_one_step_of_latency():
    """The same filter without the latency model, in a loop whose commands act 0.2 s late: the
    adversary enters the margin. The test that can fail."""
    model, rng = Unicycle(), np.random.default_rng(3)
    clear, _ = _run(RobustUnicycleFilter(model), model, "outward", 60, 80, 0.2, rng)
    assert clear < 0.0


def test_robust_unicycle_is_the_registry_config_and_validates_its_input():
    filt = DobCbfFilter.for_model(Unicycle(), config="robust", latency=0.2, backend="python")
    assert isinstance(filt, RobustUnicycleFilter) and filt.latency == 0.2
    x = filt.sample_certified(np.random.default_rng(4), 1)[0]
    filt.reset(x)
    u, info = filt.step(x, np.array([1.5, 0.0]))
    assert np.all(np.isfinite(u)) and info["status"] in ("unchanged", "solved")
    with pytest.raises(ValueError, match="latency must be at most dt"):
        RobustUnicycleFilter(Unicycle(), latency=0.5)
    with pytest.raises(ValueError, match="latency_min"):
        RobustUnicycleFilter(Unicycle(), latency=0.1, latency_min=0.2)
    with pytest.raises(ValueError, match="state_error"):
        RobustUnicycleFilter(Unicycle(), state_error=[0.1, 0.1])
    with pytest.raises(ValueError, match="u_rl"):
        filt.step(x, np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="unknown robust unicycle parameter"):
        DobCbfFilter.for_model(Unicycle(), config="robust", gamma=3.0)
