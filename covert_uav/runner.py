"""Run the benchmark's episodes: in this process, in worker processes, or on a Ray cluster.

A :class:`Job` is one row's plan (:class:`covert_uav.benchmark.RowPlan`), the task's
config and a chunk of its seeds; :func:`execute` runs a list of jobs and returns one
:class:`~covert_uav.evaluation.Evaluation` per job, in job order. Every job rebuilds
its controller and a fresh copy of its predictor from the plan and seeds each episode
with its own env seed, so nothing is shared between jobs and the results are the same
whatever the number of workers and however the seeds are chunked (timings aside).

* ``workers=1`` (and no ``address``): in this process, one progress step per env step.
* ``workers=K > 1``: up to K worker processes (one per :data:`MIN_STEPS_PER_WORKER` env
  steps of the run, so that starting them pays) started with ``spawn`` (safe with torch and
  threads); each loads a predictor once and copies it per job, uses one torch thread,
  and sees this process's controller and predictor registries (so controllers a user
  registered at run time work there too).
* ``address="HOST:PORT"``: the jobs as Ray tasks on that cluster (``ray`` must be
  installed: ``pip install 'covert-uav[rllib]'``); ``address="local"`` starts a local Ray.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from covert_env.validation import check_integer

#: env steps a worker process must have to do for starting it to pay (a smaller run stays here)
MIN_STEPS_PER_WORKER = 2000
#: jobs each worker gets at least (a row's seeds are split to reach it)
JOBS_PER_WORKER = 12


@dataclass(frozen=True)
class Job:
    row: int  # index of the row in the caller's list
    plan: Any  # covert_uav.benchmark.RowPlan
    config: dict[str, Any]  # the flat config (ScenarioConfig.to_dict())
    seeds: tuple[int, ...]
    steps: int

    @property
    def total_steps(self) -> int:
        return len(self.seeds) * self.steps


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def check_workers(workers: Any) -> int:
    return default_workers() if workers is None else check_integer("workers", workers, minimum=1, maximum=4096)


def chunk_seeds(seeds: Sequence[int], rows: int, workers: int) -> list[tuple[int, ...]]:
    """Split one row's seeds into chunks so that ``rows`` rows give every worker at least
    :data:`JOBS_PER_WORKER` jobs (rows differ in cost: small last jobs keep the workers busy to the end)."""
    pieces = max(1, min(len(seeds), math.ceil(JOBS_PER_WORKER * workers / max(1, rows)))) if workers > 1 else 1
    size = math.ceil(len(seeds) / pieces)
    return [tuple(seeds[i:i + size]) for i in range(0, len(seeds), size)]


def _registries() -> tuple[dict[str, str], dict[str, str]]:
    import baselines
    import predictors

    return dict(baselines.REGISTRY), dict(predictors.REGISTRY)


def _init_worker(registries: tuple[dict[str, str], dict[str, str]]) -> None:
    import baselines
    import predictors

    baselines.REGISTRY.update(registries[0])
    predictors.REGISTRY.update(registries[1])
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def run_job(job: Job, progress: Callable[[int], Any] | None = None) -> Any:
    """One job's Evaluation (its episodes numbered from 0)."""
    from covert_env.config import make_config

    from .evaluation import run_episodes

    config = make_config(None, **job.config)
    controller, predictor = job.plan.build(config)
    return run_episodes(controller, config, list(job.seeds), job.steps, predictor=predictor, progress=progress)


def _ray_job(job: Job, registries: tuple[dict[str, str], dict[str, str]]) -> Any:
    _init_worker(registries)
    return run_job(job)


def execute(jobs: Sequence[Job], workers: int | None = 1, address: str | None = None,
            progress: Callable[[int], Any] | None = None, min_steps: int = MIN_STEPS_PER_WORKER) -> list[Any]:
    """Every job's Evaluation, in job order. ``progress``: called with the env steps done.
    At most one worker per ``min_steps`` env steps (a tiny run is not worth starting processes)."""
    workers = check_workers(workers)
    if not jobs:
        return []
    workers = min(workers, len(jobs), max(1, sum(j.total_steps for j in jobs) // max(1, min_steps)))
    if address is not None:
        return _execute_ray(jobs, address, progress)
    if workers == 1:
        return [run_job(job, progress) for job in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list[Any] = [None] * len(jobs)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=context, initializer=_init_worker,
                             initargs=(_registries(),)) as pool:
        futures = {pool.submit(run_job, job): k for k, job in enumerate(jobs)}
        for future in as_completed(futures):
            k = futures[future]
            results[k] = future.result()
            if progress is not None:
                progress(jobs[k].total_steps)
    return results


def _execute_ray(jobs: Sequence[Job], address: str, progress: Callable[[int], Any] | None) -> list[Any]:
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"--address needs Ray: pip install 'covert-uav[rllib]' (or ray) ({err})") from None
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True)
    remote = ray.remote(_ray_job)
    registries = _registries()
    refs = [remote.remote(job, registries) for job in jobs]
    index = {ref: k for k, ref in enumerate(refs)}
    results: list[Any] = [None] * len(jobs)
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            results[index[ref]] = ray.get(ref)
            if progress is not None:
                progress(jobs[index[ref]].total_steps)
    return results
