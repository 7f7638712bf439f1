"""Workers of a generation job: local processes, this process or Ray actors, results in task order.

Workers compute tasks in any order, each with its own :class:`~dexcraft_pb.pretrain.attempt.AttemptContext` and
one torch thread; the streams here yield their results strictly in submission order
(:mod:`~dexcraft_pb.ordered_workers`), so the parent writes the same outcomes whatever the worker count.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from typing import Any

from dexcraft_pb.cluster import ray_module
from dexcraft_pb.ordered_workers import ordered, ordered_local
from dexcraft_pb.pretrain.attempt import AttemptContext
from dexcraft_pb.pretrain.tasks import AttemptResult, JobSpec, run_task

TaskIter = Iterator[tuple[int, int]]


@contextmanager
def _task_runner(job: JobSpec) -> Iterator[Callable[[int, int], list[AttemptResult]]]:
    """One worker's runner: ``(task, first attempt)`` -> its results, with the worker's own context."""
    yield partial(run_task, job, AttemptContext())


def local_results(job: JobSpec, tasks: TaskIter, workers: int) -> Iterator[list[AttemptResult]]:
    """Results of ``tasks`` in task order, computed by ``workers`` processes (or here, for 1)."""
    return ordered_local(partial(_task_runner, job), tasks, workers)


def ray_results(job: JobSpec, tasks: TaskIter, workers: int, address: str) -> Iterator[list[AttemptResult]]:
    """The same ordered stream from Ray actors (one context per actor)."""
    ray = ray_module(address)

    @ray.remote(num_cpus=1)
    class _Worker:
        def __init__(self, spec: JobSpec) -> None:
            import torch

            torch.set_num_threads(1)
            self.job, self.context = spec, AttemptContext()

        def run(self, task: int, first: int) -> tuple[int, list[AttemptResult]]:
            return task, run_task(self.job, self.context, task, first)

    actors = [_Worker.remote(job) for _ in range(workers)]
    futures: dict[Any, int] = {}
    turn = {"next": 0}

    def submit(item: tuple[int, int]) -> None:
        actor = actors[turn["next"] % len(actors)]
        turn["next"] += 1
        futures[actor.run.remote(*item)] = item[0]

    def receive() -> tuple[int, list[AttemptResult]]:
        ready, _ = ray.wait(list(futures), num_returns=1)
        futures.pop(ready[0])
        return ray.get(ready[0])

    yield from ordered(tasks, 2 * workers, submit, receive)
