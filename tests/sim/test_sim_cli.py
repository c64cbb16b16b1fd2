"""``dobcbf train``/``eval``/``reproduce`` end to end on tiny budgets, and their input errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dobcbf.cli import main

TINY = ["--net", "16x16", "--learning-starts", "20", "--batch-size", "16"]
QUIET = ["--no-progress", "--no-tensorboard"]


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "dobcbf.cli", *args], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    "args, needle",
    [
        (["train", "--env", "cartpole", "--out", "x"], "invalid choice: 'cartpole'"),
        (["train", "--env", "unicycle", "--filter", "cbf", "--out", "x"], "invalid choice: 'cbf'"),
        (["train", "--env", "unicycle", "--net", "big", "--out", "x"], "--net must look like"),
        (["reproduce", "--out", "x", "--systems", "pendulum"], "unknown system"),
        (["reproduce", "--out", "x", "--protocol", "slow"], "invalid choice: 'slow'"),
        (
            ["train", "--env", "unicycle", "--intervention-penalty", "-1", "--out", "x"],
            "intervention_penalty must be a finite number >= 0",
        ),
        (["train", "--env", "unicycle", "--env-kwargs", "distance", "--out", "x"], "KEY:VALUE"),
        (
            ["train", "--env", "unicycle", "--env-kwargs", "distance:manhattan", "--out", "x"],
            "unknown distance 'manhattan'",
        ),
        (
            ["train", "--env", "unicycle", "--env-kwargs", "colour:red", "--out", "x"],
            "env_params {'colour': 'red'} of unicycle",
        ),
        (
            ["train", "--env", "unicycle", "--gp-max-points", "500", "--out", "x"],
            "--gp-max-points applies to --filter gp-cbf, not 'dob-cbf'",
        ),
        (
            "train --env unicycle --filter gp-cbf --gp-max-points 0 --out x".split(),
            "--gp-max-points must be an integer >= 1",
        ),
    ],
)
def test_cli_rejects_unknown_env_filter_and_bad_options(args, needle, capsys):
    try:
        rc = main(args)
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    assert rc == 2
    assert needle in capsys.readouterr().err


def test_train_then_eval_with_and_without_filter(tmp_path, capsys):
    out = tmp_path / "run"
    args = "train --env unicycle --filter dob-cbf --episodes 2 --max-episode-steps 30".split()
    rc = main([*args, "--out", str(out), *QUIET, *TINY])
    assert rc == 0
    assert (out / "episodes.csv").exists() and (out / "model.zip").exists()
    assert (out / "checkpoint" / "model.zip").exists()
    args = "--env unicycle --filters dob-cbf,none --episodes 1".split()
    rc = main(["eval", str(out), *args, "--out", str(tmp_path / "eval")])
    assert rc == 0
    for filt in ("dob-cbf", "none"):
        summary = json.loads((tmp_path / "eval" / f"trajectories_{filt}.json").read_text())
        assert summary[0]["length"] == 400  # eval uses the env's own episode length
        assert 0 <= summary[0]["infeasible_steps"] <= 400
        if filt == "none":
            assert summary[0]["infeasible_steps"] == 0
        assert (tmp_path / "eval" / f"trajectories_{filt}.npz").exists()
    printed = capsys.readouterr().out
    assert "episodes violated" in printed and "infeasible QP steps" in printed


def test_train_takes_env_kwargs_into_its_config(tmp_path):
    out = tmp_path / "run"
    args = "train --env unicycle --episodes 1 --max-episode-steps 20".split()
    kwargs = ["--env-kwargs", "distance:geodesic", "reward_scale:5"]
    assert main([*args, *kwargs, "--out", str(out), *QUIET, *TINY]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["env_params"] == {"distance": "geodesic", "reward_scale": 5, "max_episode_steps": 20}


def test_train_takes_the_gp_data_cap_into_its_config(tmp_path):
    out = tmp_path / "run"
    args = "train --env unicycle --filter gp-cbf --gp-max-points 50 --episodes 1".split()
    assert main([*args, "--max-episode-steps", "20", "--out", str(out), *QUIET, *TINY]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["filter"] == "gp-cbf" and cfg["filter_params"] == {"max_points": 50}


def test_train_and_eval_take_the_filter_configuration(tmp_path, capsys):
    out = tmp_path / "quad"
    args = "train --env quadrotor2d --filter dob-cbf --config paper --episodes 1".split()
    rc = main([*args, "--max-episode-steps", "20", "--out", str(out), *QUIET, *TINY])
    assert rc == 0
    assert json.loads((out / "config.json").read_text())["filter_params"] == {"config": "paper"}
    (out / "model.zip").unlink()  # an unfinished run: eval takes its last checkpoint
    u_safe = {}
    for extra, label in (([], "paper"), (["--config", "robust"], "robust")):
        ev = tmp_path / f"eval-{label}"
        args = "--env quadrotor2d --filters dob-cbf --episodes 1".split()
        rc = main(["eval", str(out), *args, "--out", str(ev), *extra])
        assert rc == 0
        u_safe[label] = np.load(ev / "trajectories_dob-cbf.npz")["u_safe_0"]
    n = min(len(u_safe["paper"]), len(u_safe["robust"]))
    assert not np.allclose(u_safe["paper"][:n], u_safe["robust"][:n])  # two different filters
    args = "train --env unicycle --filter gp-cbf --config paper".split()
    rc = main([*args, "--out", str(tmp_path / "x")])
    assert rc == 2 and "--config applies to --filter dob-cbf" in capsys.readouterr().err


def test_eval_errors_are_clear(tmp_path, capsys):
    rc = main(["eval", str(tmp_path / "missing"), "--env", "unicycle", "--out", str(tmp_path)])
    assert rc == 2 and "no saved policy" in capsys.readouterr().err
    rc = main(["eval", str(tmp_path), "--env", "unicycle", "--filters", "foo", "--out", "x"])
    assert rc == 2 and "unknown filter" in capsys.readouterr().err


def test_eval_takes_the_env_from_the_run_and_names_a_mismatch(tmp_path, capsys):
    out = tmp_path / "run"
    args = "train --env unicycle --filter none --episodes 1 --max-episode-steps 20".split()
    rc = main([*args, "--out", str(out), *QUIET, *TINY])
    assert rc == 0
    capsys.readouterr()
    ev = ["--filters", "none", "--episodes", "1", "--out", str(tmp_path / "eval")]
    assert main(["eval", str(out), *ev]) == 0  # no --env: the run's config.json has it
    assert (tmp_path / "eval" / "trajectories_none.json").exists()
    for policy in (out, out / "model.zip", out / "checkpoint" / "model.zip"):
        assert main(["eval", str(policy), "--env", "quadrotor2d", *ev]) == 2
        err = capsys.readouterr().err
        assert "--env quadrotor2d does not match the policy" in err, err
        assert str(out / "config.json") in err and "trained on --env unicycle" in err
    alone = tmp_path / "alone"  # a model.zip outside its run folder: no config.json
    alone.mkdir()
    (alone / "model.zip").write_bytes((out / "model.zip").read_bytes())
    assert main(["eval", str(alone / "model.zip"), *ev]) == 2
    assert "--env is needed" in capsys.readouterr().err
    assert main(["eval", str(alone / "model.zip"), "--env", "quadrotor2d", *ev]) == 2
    err = capsys.readouterr().err
    assert "the policy takes observations of shape" in err and "--env quadrotor2d gives" in err
    assert "Traceback" not in err


def test_cli_help_runs_in_a_fresh_process():
    res = _run("train", "--help")
    assert res.returncode == 0 and "--filter" in res.stdout and "resumes" in res.stdout


def test_reproduce_quick_end_to_end(tmp_path):
    out = tmp_path / "rep"
    args = "--workers 2 --no-progress --intervention-penalty 0.5".split()
    rc = main(["reproduce", "--quick", "--out", str(out), *args])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    for system, methods in (
        ("unicycle", {"DOB-CBF", "GP-CBF"}),
        ("quadrotor2d", {"DOB-CBF", "DOB-CBF (robust)", "GP-CBF", "GP-CBF (w/ pre-training)"}),
    ):
        r = res[system]
        smoke = "SMOKE RUN (--quick, not a result): "
        assert r["protocol"] == smoke + "2 seeds x 4 episodes (blocks of 2)"
        assert set(r["methods"]) == methods
        for m in r["methods"].values():
            assert len(m["violations"]["mean_pct"]) == 2
            assert m["violations"]["episodes"] == 8
            assert m["time"]["overall_mean"] > 0
            assert [x["intervention_penalty"] for x in m["sac"]] == [0.5]  # every run had it
            act = m["filter_activity"]
            assert all(len(act[k]) == 2 for k in ("interventions_pct", "infeasible_pct"))
            assert all(0.0 <= v <= 100.0 for v in act["infeasible_pct"] + act["rl_at_corner_pct"])
        for fig in r["figures"].values():
            assert (out / fig).stat().st_size > 1000
        table = (
            out / {"unicycle": "table_unicycle.md", "quadrotor2d": "table_quadrotor.md"}[system]
        ).read_text()
        assert "DOB-CBF" in table and "Paper" in table
    assert (out / "quadrotor2d" / "pretrain" / "seed0" / "model.zip").exists()
    folders = ("dob-cbf", "dob-cbf-robust")
    paths = [out / "quadrotor2d" / d / "seed0" / "config.json" for d in folders]
    configs = [json.loads(p.read_text())["filter_params"].get("config") for p in paths]
    assert configs == ["paper", "robust"]
    report = (out / "report.md").read_text()
    assert "2 seeds x 4 episodes" in report and "fig_quadrotor2d_training.png" in report
    assert "Filter activity per block of 2 episodes" in report
    assert (
        "DOB-CBF (robust), SAC: 32x32 networks, train_freq 1, gradient_steps 1, "
        "intervention penalty 0.5" in report
    )
    # a second call finds every run finished and only rebuilds the outputs
    rc = main(["reproduce", "--quick", "--out", str(out), "--no-progress", "--analyse-only"])
    assert rc == 0


def _committed_run(root, method="dob-cbf", seed=0):
    """A committed unicycle run (fast settings, draft arena: config.json and episodes.csv only)
    copied into a reproduce layout under ``root``."""
    import shutil
    from pathlib import Path

    src = Path(__file__).parents[2] / "results" / "episodes" / "unicycle" / method / f"seed{seed}"
    dst = root / "unicycle" / method / f"seed{seed}"
    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("protocol, flagged", [("fast", False), ("paper", True)])
def test_reproduce_protocol_labels_tables_and_flags_runs_trained_otherwise(
    tmp_path, protocol, flagged
):
    _committed_run(tmp_path)
    args = f"--systems unicycle --methods DOB-CBF --seeds 1 --protocol {protocol}".split()
    rc = main(["reproduce", "--out", str(tmp_path), *args, "--analyse-only", "--no-progress"])
    assert rc == 0
    res = json.loads((tmp_path / "results.json").read_text())["unicycle"]
    assert res["protocol"] == f"1 seed x 200 episodes (blocks of 50), protocol {protocol}"
    table = (tmp_path / "table_unicycle.md").read_text()
    assert f"protocol {protocol}" in table.splitlines()[0]
    assert "DOB-CBF, SAC: 64x64 networks, train_freq 4, gradient_steps 2" in table
    mismatch = res["methods"]["DOB-CBF"].get("sac_mismatch", "")
    assert ("net_arch [64, 64] (asked: [256, 256])" in mismatch) == flagged
    assert ("other SAC settings than asked" in table) == flagged


def test_reproduce_protocol_overrides_are_named_in_the_label(tmp_path):
    _committed_run(tmp_path)
    args = "--systems unicycle --methods DOB-CBF --seeds 1 --protocol fast --train-freq 1".split()
    rc = main(["reproduce", "--out", str(tmp_path), *args, "--analyse-only", "--no-progress"])
    assert rc == 0
    res = json.loads((tmp_path / "results.json").read_text())["unicycle"]
    assert res["protocol"].endswith("protocol fast (changed: train_freq 1)")
    assert "train_freq 4 (asked: 1)" in res["methods"]["DOB-CBF"]["sac_mismatch"]


def test_reproduce_names_env_kwargs_and_flags_runs_trained_without_them(tmp_path):
    _committed_run(tmp_path)  # trained with the env's defaults (env_params {})
    args = "--systems unicycle --methods DOB-CBF --seeds 1 --protocol fast".split()
    args += ["--env-kwargs", "distance:geodesic", "--analyse-only", "--no-progress"]
    assert main(["reproduce", "--out", str(tmp_path), *args]) == 0
    res = json.loads((tmp_path / "results.json").read_text())["unicycle"]
    assert res["protocol"].endswith("protocol fast, env distance=geodesic")
    assert (
        'env_params {} (asked: {"distance": "geodesic"})'
        in (res["methods"]["DOB-CBF"]["sac_mismatch"])
    )


def test_reproduce_help_names_the_protocols_and_the_quick_run_time():
    res = _run("reproduce", "--help")
    text = " ".join(res.stdout.split())
    assert res.returncode == 0
    assert "fast = 64x64 networks, train_freq 4, gradient_steps 2" in text
    assert "about 80 s" in text and "(seconds)" not in text
