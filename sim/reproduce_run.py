"""Run many training jobs in parallel: a local process pool (default) or Ray.

Each job is a :class:`dobcbf.sim.train.TrainConfig`; a job whose folder already holds a finished
run returns at once and one with a checkpoint resumes, so an interrupted ``reproduce`` picks up
where it stopped. Progress: one bar over all episodes of all jobs, read from their CSVs.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import time
from dataclasses import replace
from pathlib import Path

from dobcbf.sim.train import TrainConfig, train

DEFAULT_WORKERS = 2  # the machines this runs on have two cores, shared


def _run_one(cfg: TrainConfig) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    res = train(replace(cfg, progress=False))
    return {"out": str(res.out), "episodes": res.episodes, "steps": res.total_steps,
            "wall_time_s": res.wall_time_s}  # fmt: skip


def _episodes_done(cfgs: list[TrainConfig]) -> int:
    done = 0
    for cfg in cfgs:
        csv = Path(cfg.out) / "episodes.csv"
        if csv.exists():
            with open(csv) as fh:
                done += max(sum(1 for _ in fh) - 1, 0)
    return done


def run_jobs(cfgs: list[TrainConfig], workers: int = DEFAULT_WORKERS, backend: str = "local",
             address: str | None = None, progress: bool = True) -> list[dict]:  # fmt: skip
    """Train every config; returns one summary dict per job, in order."""
    if not cfgs:
        return []
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    for cfg in cfgs:
        cfg.validate()  # bad settings fail here, before any worker starts
    if backend == "ray":
        return _run_ray(cfgs, address, progress)
    if backend != "local":
        raise ValueError(f"unknown backend {backend!r}; choose 'local' or 'ray'")
    total = sum(c.episodes for c in cfgs)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, unit="ep", desc=f"{len(cfgs)} runs", initial=_episodes_done(cfgs))
    ctx = mp.get_context("spawn")  # no forked torch/BLAS state in the workers
    results: list[dict | None] = [None] * len(cfgs)
    with cf.ProcessPoolExecutor(max_workers=min(workers, len(cfgs)), mp_context=ctx) as pool:
        futures = {pool.submit(_run_one, cfg): i for i, cfg in enumerate(cfgs)}
        pending = set(futures)
        while pending:
            finished, pending = cf.wait(pending, timeout=2.0)
            for fut in finished:
                results[futures[fut]] = fut.result()  # re-raises a job's error here
            if bar is not None:
                bar.n = min(_episodes_done(cfgs), total)
                bar.refresh()
    if bar is not None:
        bar.close()
    return results


def _run_ray(cfgs: list[TrainConfig], address: str | None, progress: bool) -> list[dict]:
    try:
        import ray
    except ImportError as exc:
        raise ValueError(
            "--backend ray needs Ray: pip install 'dobcbf[ray]' (or use --backend local)"
        ) from exc
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(_run_one)
    refs = [remote.remote(cfg) for cfg in cfgs]
    results = []
    try:
        t0 = time.perf_counter()
        for i, ref in enumerate(refs):
            results.append(ray.get(ref))
            if progress:
                print(f"ray: {i + 1}/{len(refs)} runs done ({time.perf_counter() - t0:.0f} s)")
    finally:
        if started:
            ray.shutdown()
    return results
