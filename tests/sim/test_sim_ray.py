"""The Ray backend of ``reproduce`` on a local Ray instance (runs only where the optional
``ray`` extra is installed: ``pip install 'dobcbf[ray]'``)."""

import pytest

from dobcbf.sim.experiments.jobs import run_jobs
from dobcbf.sim.rl.episode_log import read_episodes
from dobcbf.sim.rl.train import TrainConfig


@pytest.mark.slow
def test_ray_backend_runs_jobs_on_a_local_instance(tmp_path):
    ray = pytest.importorskip("ray")
    cfgs = [
        TrainConfig(
            env="unicycle",
            filter="dob-cbf",
            episodes=2,
            seed=s,
            out=str(tmp_path / f"seed{s}"),
            net_arch=(8,),
            learning_starts=10,
            batch_size=8,
            tensorboard=False,
            env_params={"max_episode_steps": 20},
        )
        for s in range(2)
    ]
    results = run_jobs(cfgs, backend="ray", progress=False)
    assert [r["episodes"] for r in results] == [2, 2]
    for cfg in cfgs:
        assert len(read_episodes(f"{cfg.out}/episodes.csv")) == 2
    assert not ray.is_initialized()  # the instance it started is shut down again


def test_unknown_backend_is_rejected(tmp_path):
    cfg = TrainConfig(env="unicycle", out=str(tmp_path))
    with pytest.raises(ValueError, match="unknown backend"):
        run_jobs([cfg], backend="slurm")
