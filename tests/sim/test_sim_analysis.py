"""The numbers behind the reproduce tables: violation blocks, convergence rule, step marks."""

import numpy as np
import pytest

from dobcbf.sim.experiments import analysis as an
from dobcbf.sim.experiments.protocol import (
    PAPER,
    SAC_PRESETS,
    job_configs,
    preset_settings,
    quick,
    resized,
)


def _rows(returns, violated=None, length=100):
    violated = violated or [0] * len(returns)
    return [
        {
            "return": r,
            "violated": v,
            "length": length,
            "total_steps": (i + 1) * length,
            "episode_wall_s": 1.0,
            "filter_ms": 10.0,
            "wall_time_s": float(i + 1),
            "est_error_rel": 0.1 * (i % 2),
            "interventions": 0,
        }
        for i, (r, v) in enumerate(zip(returns, violated))
    ]


def test_violation_table_pools_seeds_per_block():
    runs = {0: _rows([0] * 8, [1, 1, 0, 0, 0, 0, 0, 0]), 1: _rows([0] * 8, [1, 0, 0, 0] + [0] * 4)}
    t = an.violation_table(runs, block=4)
    assert t["mean_pct"] == [37.5, 0.0] and t["seeds_per_block"] == [2, 2]
    assert t["per_seed_pct"] == {0: [50.0, 0.0], 1: [25.0, 0.0]}
    assert t["violating_episodes"] == 3 and t["episodes"] == 16


def test_convergence_episode_rule():
    rising = list(np.linspace(-10, 0, 30)) + [0.0] * 40
    ep = an.convergence_episode(rising)
    assert 25 <= ep <= 35  # the moving average lags the raw curve by up to a window
    assert an.convergence_episode([1.0] * 40) is None  # never rises
    assert an.convergence_episode(list(np.linspace(-10, 0, 60))) is None  # still rising
    assert an.convergence_episode([0.0] * 5) is None  # too short
    dip = [-10.0] * 20 + [0.0] * 20 + [-10.0] * 10 + [0.0] * 30
    assert an.convergence_episode(dip) > 50  # must *stay* converged


def test_step_marks_take_the_episode_containing_each_step():
    runs = {0: _rows([0] * 12), 1: _rows([0] * 12)}
    m = an.at_step_marks(runs, "est_error_rel", marks=3)
    assert m["steps"] == [400, 800, 1200]
    assert m["mean"] == pytest.approx([0.1, 0.1, 0.1])
    t = an.time_per_1000(runs)
    assert t["overall_mean"] == pytest.approx(1000 * 12 / 1200)


def test_protocols_match_the_paper_and_shrink():
    uni, quad = PAPER["unicycle"], PAPER["quadrotor2d"]
    assert (uni.seeds, uni.episodes, uni.block) == (5, 200, 50)
    assert (quad.seeds, quad.episodes, quad.block) == (5, 2000, 500)
    labels = ["DOB-CBF", "DOB-CBF (robust)", "GP-CBF", "GP-CBF (w/ pre-training)"]
    assert [m.label for m in quad.methods] == labels
    assert [m.params.get("config") for m in quad.methods[:2]] == ["paper", "robust"]
    small = resized(quad, seeds=1, episodes=400, methods=["dob-cbf-robust"])
    labels = [m.label for m in small.methods]
    assert (small.seeds, small.block, labels) == (1, 100, ["DOB-CBF (robust)"])
    both = resized(quad, methods=["dob-cbf"])
    assert [m.folder for m in both.methods] == ["dob-cbf", "dob-cbf-robust"]
    with pytest.raises(ValueError, match="no method"):
        resized(uni, methods=["shield"])
    first, second = job_configs("root", quick(quad), {})
    assert [c.filter for c in first[:5]] == ["dob-cbf", "dob-cbf", "gp-cbf", "none", "dob-cbf"]
    assert [c.filter_params.get("config") for c in first[:2]] == ["paper", "robust"]
    assert first[0].out != first[1].out
    assert all(c.init_policy.endswith("model.zip") for c in second)
    assert all(not c.disturbance for c in first if c.filter == "none")


def test_violation_table_with_an_unfinished_seed_uses_the_seeds_that_got_there():
    runs = {0: _rows([0] * 8, [1, 0, 0, 0, 1, 1, 0, 0]), 1: _rows([0] * 5, [0] * 5)}
    t = an.violation_table(runs, block=4)
    assert t["mean_pct"] == [12.5, 50.0] and t["seeds_per_block"] == [2, 1]


def test_final_behaviour_reports_how_episodes_ended():
    rows = _rows([1.0] * 30)
    for r in rows:
        r["termination"] = "goal"
    fin = an.final_behaviour({0: rows}, last=20)
    assert fin["mean_return"] == 1.0 and fin["endings"] == {"goal": 20}


def test_filter_activity_pools_steps_per_block_and_marks_missing_columns():
    a, b = _rows([0] * 4, length=100), _rows([0] * 2, length=300)
    for r, (modified, unmet, corner) in zip(
        a, [(50, 10, 0.5), (0, 0, 0.0), (100, 0, 1.0), (20, 20, 0.0)]
    ):
        r.update(interventions=modified, infeasible_steps=unmet, rl_at_corner=corner)
    for r in b:  # a CSV from before the two columns: read as nan
        r.update(interventions=30, infeasible_steps=np.nan, rl_at_corner=np.nan)
    act = an.filter_activity({0: a}, block=2)
    assert act["interventions_pct"] == [25.0, 60.0]  # (50 + 0) / 200, (100 + 20) / 200 steps
    assert act["infeasible_pct"] == [5.0, 10.0]
    assert act["rl_at_corner_pct"] == [25.0, 50.0]  # step-weighted mean of the shares
    both = an.filter_activity({0: a, 1: b}, block=2)
    assert both["interventions_pct"][0] == pytest.approx(100 * (50 + 60) / 800)
    # the old run only reaches the first block: the second is the new run's alone
    assert both["infeasible_pct"] == [None, 10.0] and both["rl_at_corner_pct"] == [None, 50.0]


def test_sac_presets_fast_and_paper_and_their_overrides():
    fast, label = preset_settings("fast")
    assert label == "fast"
    assert fast == {
        "net_arch": (64, 64),
        "train_freq": 4,
        "gradient_steps": 2,
        "gp_max_points": 500,
    }
    paper, _ = preset_settings("paper", {"net_arch": None})  # None: not given
    assert paper == SAC_PRESETS["paper"] and paper["gp_max_points"] == 3000
    changed, label = preset_settings("fast", {"net_arch": (128, 128), "train_freq": 4})
    assert changed["net_arch"] == (128, 128) and label == "fast (changed: net_arch 128x128)"
    with pytest.raises(ValueError, match="unknown protocol 'slow'"):
        preset_settings("slow")
    with pytest.raises(ValueError, match="'batch' is not a protocol setting"):
        preset_settings("fast", {"batch": 3})


def test_quick_protocol_is_labelled_a_smoke_run():
    assert quick(PAPER["unicycle"]).label.startswith("SMOKE RUN (--quick, not a result): ")
    assert not PAPER["unicycle"].label.startswith("SMOKE")


def test_expected_gp_warnings_are_silenced_and_counted_others_shown():
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    from dobcbf.sim.experiments.jobs import quiet_gp_fits, report_silenced

    with pytest.warns(UserWarning, match="keep me"):
        with quiet_gp_fits() as quiet:
            msg = "The optimal value found for dimension 0 of parameter k2__noise_level is close"
            for _ in range(3):  # the same location: counted every time, not once
                warnings.warn(msg, ConvergenceWarning, stacklevel=1)
            warnings.warn("keep me", UserWarning, stacklevel=1)
    assert quiet["silenced"] == 3
    import io

    buf = io.StringIO()
    assert report_silenced([{"gp_warnings_silenced": 3}, None, {}], stream=buf) == 3
    assert "3 expected scikit-learn ConvergenceWarnings" in buf.getvalue()


def test_progress_when_piped_prints_plain_lines(tmp_path, capsys):
    from dobcbf.sim.experiments.jobs import _Progress
    from dobcbf.sim.rl.train import TrainConfig

    run = tmp_path / "r"
    run.mkdir()
    (run / "episodes.csv").write_text("episode\n1\n2\n3\n")
    bar = _Progress([TrainConfig(out=str(run), episodes=4)], enabled=True)
    bar.update(0, force=True)
    bar.update(0)  # within a minute of the last line: nothing
    bar.close()
    err = capsys.readouterr().err
    assert err == "0/1 runs done, 3/4 episodes\n"  # one line, no carriage returns
