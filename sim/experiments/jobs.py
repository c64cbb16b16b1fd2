"""Run many training jobs in parallel: a local process pool (default) or Ray.

Each job is a :class:`dobcbf.sim.rl.train.TrainConfig`; a job whose folder already holds a finished
run returns at once and one with a checkpoint resumes, so an interrupted ``reproduce`` picks up
where it stopped. Progress: one bar over all episodes of all jobs, read from their CSVs (on a
terminal; when piped, a plain line per finished job and at most one a minute in between).

GP-CBF's hyper-parameter fits raise scikit-learn ``ConvergenceWarning``s that are expected here
(a length scale at its upper bound: a state the disturbance does not depend on; the noise level
at its lower bound: the simulated disturbance is noise-free; few points in short runs): they are
silenced around the training and analysis and counted instead (:func:`quiet_gp_fits`).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

from dobcbf.sim.rl.train import TrainConfig, train

DEFAULT_WORKERS = 2  # the machines this runs on have two cores, shared
# the ConvergenceWarning of a hyper-parameter at a bound of its range (sklearn's wording)
EXPECTED_GP_WARNING = "The optimal value found for dimension"


@contextlib.contextmanager
def quiet_gp_fits():
    """Silence (and count in the yielded dict's ``silenced``) the expected ConvergenceWarnings of
    GP hyper-parameter fits; every other warning is shown as usual when the block ends."""
    from sklearn.exceptions import ConvergenceWarning

    box = {"silenced": 0}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        yield box
        others = []
        for w in caught:
            if issubclass(w.category, ConvergenceWarning) and EXPECTED_GP_WARNING in str(w.message):
                box["silenced"] += 1
            else:
                others.append(w)
    for w in others:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _run_one(cfg: TrainConfig) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    with quiet_gp_fits() as quiet:
        res = train(replace(cfg, progress=False))
    return {
        "out": str(res.out),
        "episodes": res.episodes,
        "steps": res.total_steps,
        "wall_time_s": res.wall_time_s,
        "gp_warnings_silenced": quiet["silenced"],
    }


def report_silenced(results: list[dict], stream=None) -> int:
    """Print one line saying how many expected GP warnings the jobs silenced; returns the count."""
    n = sum(r.get("gp_warnings_silenced", 0) for r in results if r)
    if n:
        print(
            f"{n} expected scikit-learn ConvergenceWarnings of GP-CBF hyper-parameter fits "
            "silenced (a length scale or the noise level at a bound of its range)",
            file=stream or sys.stderr,
        )
    return n


class _Progress:
    """One bar over all jobs' episodes on a terminal; plain lines when piped (a redrawn bar
    would be one endless line in a log)."""

    def __init__(self, cfgs: list[TrainConfig], enabled: bool):
        self.cfgs, self.total = cfgs, sum(c.episodes for c in cfgs)
        self.enabled, self.bar, self.last_line = enabled, None, 0.0
        self.tty = enabled and sys.stderr.isatty()
        if self.tty:
            from tqdm.auto import tqdm

            self.bar = tqdm(
                total=self.total,
                unit="ep",
                desc=f"{len(cfgs)} runs",
                position=0,
                leave=True,
                initial=min(_episodes_done(cfgs), self.total),
            )

    def update(self, jobs_done: int, force: bool = False) -> None:
        if not self.enabled:
            return
        done = min(_episodes_done(self.cfgs), self.total)
        if self.bar is not None:
            self.bar.n = done
            self.bar.refresh()
        elif force or time.monotonic() - self.last_line > 60:
            self.last_line = time.monotonic()
            print(
                f"{jobs_done}/{len(self.cfgs)} runs done, {done}/{self.total} episodes",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _episodes_done(cfgs: list[TrainConfig]) -> int:
    done = 0
    for cfg in cfgs:
        csv = Path(cfg.out) / "episodes.csv"
        if csv.exists():
            with open(csv) as fh:
                done += max(sum(1 for _ in fh) - 1, 0)
    return done


def run_jobs(
    cfgs: list[TrainConfig],
    workers: int = DEFAULT_WORKERS,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> list[dict]:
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
    bar = _Progress(cfgs, progress)
    ctx = mp.get_context("spawn")  # no forked torch/BLAS state in the workers
    results: list[dict | None] = [None] * len(cfgs)
    try:
        with cf.ProcessPoolExecutor(max_workers=min(workers, len(cfgs)), mp_context=ctx) as pool:
            futures = {pool.submit(_run_one, cfg): i for i, cfg in enumerate(cfgs)}
            pending = set(futures)
            while pending:
                finished, pending = cf.wait(pending, timeout=2.0)
                for fut in finished:
                    results[futures[fut]] = fut.result()  # re-raises a job's error here
                bar.update(len(cfgs) - len(pending), force=bool(finished))
    finally:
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
