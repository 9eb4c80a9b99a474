"""Independent flights side by side: each job in its own spawned process with one torch thread."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from tqdm import tqdm


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def map_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int = 1, desc: str = "",
             progress: bool = True) -> list[Any]:
    """[fn(job) for job in jobs], in `workers` processes when > 1 (spawned, not forked: torch's thread
    pools do not survive a fork); the results in the jobs' order. `fn` must be importable (a module-level
    function or a functools.partial of one) and its jobs picklable."""
    n = max(1, min(int(workers), len(jobs)))
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress)
    out: list[Any] = [None] * len(jobs)
    try:
        if n == 1:
            for i, job in enumerate(jobs):
                out[i] = fn(job)
                bar.update()
            return out
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(n, mp_context=mp.get_context("spawn"), initializer=_one_thread) as pool:
            futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
            for f in as_completed(futures):
                out[futures[f]] = f.result()
                bar.update()
        return out
    finally:
        bar.close()
