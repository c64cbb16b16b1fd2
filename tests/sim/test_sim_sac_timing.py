"""The SAC timing the filter-overhead benchmarks share: a warmed-up model, timed windows."""

import pytest

from dobcbf.sim.rl.sac_timing import time_steps, warm_model
from dobcbf.sim.rl.train import TrainConfig


def _cfg():
    tiny = dict(net_arch=(8, 8), learning_starts=20, batch_size=8, buffer_size=500)
    return TrainConfig(env="unicycle", filter="dob-cbf", tensorboard=False, progress=False, **tiny)


def test_warm_model_is_past_its_warm_up_and_windows_add_steps():
    model = warm_model(_cfg(), warmup_steps=40)
    assert model.num_timesteps == 40 and model._n_updates > 0  # updates ran in the warm-up
    updates = model._n_updates
    seconds = time_steps(model, 30)
    assert seconds > 0 and model.num_timesteps == 70 and model._n_updates > updates


def test_bad_step_counts_are_refused():
    with pytest.raises(ValueError, match="warmup_steps"):
        warm_model(_cfg(), warmup_steps=-1)
    with pytest.raises(ValueError, match="steps"):
        time_steps(warm_model(_cfg(), warmup_steps=0), 0)
