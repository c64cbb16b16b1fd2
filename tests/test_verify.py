"""``dobcbf verify``: small closed-loop sweeps (hundreds of rollouts) and the CLI."""

import json

import numpy as np
import pytest

from dobcbf.cli import main
from dobcbf.filter import DobCbfFilter
from dobcbf.models import Unicycle
from dobcbf.verify import initial_states, run_sweep

# The pose the old start rule (h >= 0.05 only) drew at seed 0 that left the margin in all three
# 10,000-rollout sweeps (see tests/test_filter.py).
CUSP_START = np.array([1.1926606216405706, -0.27223409952424255, -0.6562636992771096])
QUICK = {"timing_rollouts": 2, "progress": False}  # the sweeps' figures only


@pytest.mark.parametrize("policy", ["random", "outward", "tracking"])
def test_robust_quadrotor_sweep_has_no_violation(policy):
    s = run_sweep("quadrotor2d", "robust", policy, samples=300, steps=150, seed=11, **QUICK)
    assert s["violations"] == 0 and s["worst_h"] > 0
    assert s["left_certified_set"] == 0
    assert s["infeasible_steps"] == 0
    assert s["step_vs_batch_max_diff"] == 0.0  # step() and the batch decide identically
    if policy == "random":
        assert s["intervention_rate"] > 0.5


@pytest.mark.parametrize("policy", ["random", "outward"])
def test_paper_quadrotor_configuration_is_not_enough(policy):
    """The contrast: the paper's position-only barrier lets these commands leave the disc."""
    s = run_sweep("quadrotor2d", "paper", policy, samples=40, steps=150, seed=11, **QUICK)
    assert s["violations"] >= 10


def test_unicycle_nominal_cbf_is_not_enough():
    """The contrast for the unicycle: the same barriers without the disturbance estimate let the
    slip carry random commands across the margin."""
    s = run_sweep("unicycle", "nominal", "random", samples=40, steps=100, seed=3, **QUICK)
    assert s["violations"] >= 5 and s["worst_h"] < 0


@pytest.mark.parametrize("policy", ["random", "outward", "tracking"])
def test_unicycle_sweep_has_no_violation(policy):
    s = run_sweep("unicycle", "paper", policy, samples=150, steps=60, seed=3, **QUICK)
    assert s["violations"] == 0 and s["worst_h"] >= 0
    assert s["first_step_infeasible"] == 0  # every start is in the certified set
    assert s["infeasible_rollouts"] <= s["rollouts"] and s["infeasible_max_slack"] >= 0
    if policy == "random":
        # The certified set is a start condition, not an invariant: random commands drive many
        # rollouts out of it (tangent to a margin disc, close in) without any violation.
        assert s["left_certified_set"] >= 10


def test_unicycle_starts_are_certified():
    uni = Unicycle()
    xs = initial_states(uni, np.random.default_rng(0), 400)
    assert xs.shape == (400, 3)
    paper = DobCbfFilter.for_model(uni, config="paper")
    assert all(paper.certified_set(x) for x in xs)
    # the robust configuration has its own certified set (W >= 0), outside every margin disc
    robust = DobCbfFilter.for_model(uni, config="robust", backend="python")  # value, clearance
    rs = robust.sample_certified(np.random.default_rng(0), 400)
    assert np.all(robust.value(rs) >= 0) and np.all(robust.clearance(rs[:, :2]) >= 0)
    assert np.min([[bar.h(x) for bar in paper.barriers] for x in xs]) >= 0.05
    # the rule is not vacuous: h >= 0.05 alone admits poses whose first QP is infeasible, e.g.
    # the cusp start the old rule drew at seed 0
    assert not paper.certified_set(CUSP_START)
    assert np.array_equal(initial_states(uni, np.random.default_rng(0), 400), xs)


def test_sweep_rejects_bad_arguments():
    with pytest.raises(ValueError, match="unknown model"):
        run_sweep("boat", "robust", "random", 10)
    with pytest.raises(ValueError, match="unknown policy"):
        run_sweep("quadrotor2d", "robust", "dance", 10, steps=2, progress=False)
    with pytest.raises(ValueError, match="samples"):
        run_sweep("quadrotor2d", "robust", "random", 0)


def test_cli_writes_summary_figure_and_merges(tmp_path, capsys):
    out = tmp_path / "v"
    args = "verify --model quadrotor2d --samples 30 --steps 30 --policy outward"
    rc = main([*args.split(), "--timing-rollouts", "2", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "summary-quadrotor2d-all-outward.json").read_text())
    configs = {r["config"]: r for r in data["results"]}
    assert set(configs) == {"robust", "paper", "nominal"} and configs["robust"]["violations"] == 0
    assert (out / "worst-quadrotor2d-all-outward.png").stat().st_size > 10_000
    assert main(["verify", "--model", "quadrotor2d", "--merge", "--out", str(out)]) == 0
    merged = json.loads((out / "summary-quadrotor2d.json").read_text())
    assert len(merged["results"]) == 3
    text = capsys.readouterr().out
    assert "violations" in text and "worst h" in text


def test_cli_check_barrier_prints_the_worst_point(tmp_path, capsys):
    args = "verify --check-barrier --no-sweep --grid coarse --layer-samples 2000 --out"
    rc = main([*args.split(), str(tmp_path)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "validity check" in text and "worst point" in text and "random layer" in text
    rep = json.loads((tmp_path / "summary-quadrotor2d-all-all.json").read_text())["validity"]
    assert rep["points"] > 3000 and rep["feasible"] == rep["points"] and rep["valid"]
    rnd = rep["random_layer"]
    assert rnd["drawn"] == 2000 and rnd["points"] > 1000 and rnd["valid"]


def test_cli_errors_are_actionable(tmp_path, capsys):
    assert main(["verify", "--samples", "0", "--out", str(tmp_path)]) == 2
    assert "--samples must be >= 1" in capsys.readouterr().err
    assert main(["verify", "--model", "unicycle", "--check-barrier", "--out", str(tmp_path)]) == 2
    assert "robust quadrotor certificate only" in capsys.readouterr().err
    args = ["verify", "--check-barrier", "--no-sweep", "--layer-samples", "-5"]
    assert main([*args, "--out", str(tmp_path)]) == 2
    assert "--layer-samples must be >= 0" in capsys.readouterr().err
