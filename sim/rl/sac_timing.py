"""Wall time of SAC training steps, for the benchmarks that compare filters inside training.

Both ``benchmarks/sac_overhead.py`` and ``benchmarks/gp_vs_dob.py`` time the same thing: a SAC
model built as :func:`dobcbf.sim.rl.train.train` builds it, without a run folder, already past its
random warm-up so each timed window includes gradient steps.
"""

from __future__ import annotations

import time

from dobcbf.sim.rl.safe_sac import SafeSAC
from dobcbf.sim.rl.train import TrainConfig, _new_model, _vec_env


def warm_model(cfg: TrainConfig, warmup_steps: int) -> SafeSAC:
    """A SAC model on ``cfg``'s env and filter, trained for ``warmup_steps`` env steps (choose
    more than ``cfg.learning_starts`` so the timed windows include updates)."""
    if warmup_steps < 0:
        raise ValueError(f"warmup_steps must be >= 0, got {warmup_steps!r}")
    model = _new_model(cfg.validate(), _vec_env(cfg), out=None)
    if warmup_steps:
        model.learn(total_timesteps=warmup_steps, progress_bar=False)
    return model


def time_steps(model: SafeSAC, steps: int) -> float:
    """Seconds ``model`` takes for ``steps`` more env steps of training."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps!r}")
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
    return time.perf_counter() - t0
