"""The quadrotor env starts every episode inside the robust filter's certified set."""

import numpy as np
import pytest

from dobcbf.filter import DobCbfFilter
from dobcbf.sim.envs.quadrotor import Quadrotor2DEnv


@pytest.mark.parametrize("noise", [0.02, 0.3])
def test_reset_samples_inside_the_certified_set(noise):
    env = Quadrotor2DEnv(start_noise=noise)
    filt = DobCbfFilter.for_model(env.model)
    starts = [env.reset(seed=s)[0][:6].astype(float) for s in range(200)]
    assert all(filt.certified_set(x) for x in starts)
    assert np.ptp(np.array(starts)[:, 3]) > 0.5 * noise  # still randomised


def test_reset_refuses_a_noise_that_cannot_be_certified():
    env = Quadrotor2DEnv(start_noise=5.0)
    with pytest.raises(ValueError, match="certified set"):
        for s in range(20):
            env.reset(seed=s)
