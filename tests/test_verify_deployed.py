"""``dobcbf verify`` in the loop as deployed: the compiled core's batched sweeps decide as the
numpy reference's, end to end (starts, decisions, counts), and the CLI chooses between them."""

import json
import math

import pytest

from dobcbf.cli import main
from dobcbf.verify_deployed import adversarial_search, run_deployed_sweep, run_deployed_unicycle

E = [1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2]
SWEEPS = {
    "known-latency": ("flip", {"latency": 0.01, "latency_min": 0.01}),
    "latency-window": ("outward", {"latency": 0.01}),
    "state-error": ("random", {"state_error": E}),
    "out-of-class": ("random", {"disturbance": "loss45"}),
}
TIMING = ("sweep_seconds", "backend")  # the only keys allowed to differ


def _same_summary(c: dict, py: dict) -> None:
    assert c["backend"] == "c" and py["backend"] == "python"
    assert set(c) == set(py)
    for key in set(c) - set(TIMING):
        if isinstance(py[key], float):
            assert math.isclose(c[key], py[key], rel_tol=1e-9, abs_tol=1e-12), key
        else:
            assert c[key] == py[key], key


@pytest.mark.parametrize("name", sorted(SWEEPS))
def test_quadrotor_sweeps_agree_between_backends(name):
    policy, loop = SWEEPS[name]
    got = {
        b: run_deployed_sweep(policy, 16, 60, seed=2, progress=False, backend=b, **loop)
        for b in ("c", "python")
    }
    _same_summary(got["c"], got["python"])
    assert got["c"]["intervention_rate"] > 0.1  # the filter acted: decisions were compared


def test_unicycle_sweep_agrees_between_backends():
    got = {
        b: run_deployed_unicycle(
            "outward", 16, 40, seed=2, latency=0.2, latency_min=0.1, progress=False, backend=b
        )
        for b in ("c", "python")
    }
    _same_summary(got["c"], got["python"])
    assert got["c"]["intervention_rate"] > 0.1


def test_adversarial_search_agrees_between_backends():
    got = {
        b: adversarial_search(16, generations=2, steps=20, latency=0.01, progress=False, backend=b)
        for b in ("c", "python")
    }
    _same_summary(got["c"], got["python"])


def test_an_unknown_backend_is_refused_by_name(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown backend 'fortran'; choose one of c, python"):
        run_deployed_sweep("flip", 2, 2, latency=0.01, progress=False, backend="fortran")
    with pytest.raises(SystemExit):
        main(["verify", "--latency", "0.01", "--backend", "fortran", "--out", str(tmp_path)])
    assert "invalid choice: 'fortran'" in capsys.readouterr().err


def test_cli_backend_reaches_the_summary(tmp_path):
    args = ["verify", "--samples", "4", "--steps", "10", "--policy", "flip", "--latency", "0.01"]
    for backend in ("python", "c"):
        out = tmp_path / backend
        assert main([*args, "--backend", backend, "--out", str(out)]) == 0
        (summary,) = out.glob("summary-quadrotor2d-deployed-*.json")
        (res,) = json.loads(summary.read_text())["results"]
        assert res["backend"] == backend and res["rollouts"] == 4 and res["violations"] == 0
