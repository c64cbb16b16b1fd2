"""Smoke test of benchmarks/gp_vs_dob.py at tiny sizes (one env, given SAC cost)."""

import importlib.util
import json
import math
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gp_vs_dob.py"


def _load():
    spec = importlib.util.spec_from_file_location("gp_vs_dob", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _positive(v):
    return isinstance(v, float) and math.isfinite(v) and v > 0


def test_main_writes_finite_costs_and_ratios(tmp_path, capsys):
    out = tmp_path / "out.json"
    argv = "--env unicycle --points 20 --steps 50 --warmup 5 --fit-repeats 1".split()
    argv += ["--sac-ms-per-step", "5", "--json", str(out)]
    assert _load().main(argv) == 0
    data = json.loads(out.read_text())
    (res,) = data["results"]
    assert res["env"] == "unicycle" and res["episode_steps"] == 400
    assert res["sac"] == {"ms_per_step": 5.0, "source": "given"}
    dob = res["dob"]["default"]
    for key in ("median_us", "p99_us", "filter_s_per_1000"):
        assert _positive(dob[key]), key
    assert dob["n"] == 50
    (gp,) = res["gp"]
    assert gp["points"] == 20 and gp["channels"] == 2
    for key in ("fit_s", "median_us", "p99_us", "filter_s_per_1000"):
        assert _positive(gp[key]), key
    assert _positive(gp["ratio_to_dob"]["default"])
    assert _positive(gp["train_ratio_to_dob"]["default"])
    expected = gp["median_us"] * 1e-3 + gp["fit_s"] * 1000 / 400
    assert math.isclose(gp["filter_s_per_1000"], expected, rel_tol=1e-12)
    assert math.isclose(
        gp["ratio_to_dob"]["default"], expected / dob["filter_s_per_1000"], rel_tol=1e-12
    )
    assert "gp-cbf N=20" in capsys.readouterr().out
