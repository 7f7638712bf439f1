"""Workers of a generation job: local processes, this process or Ray actors, results in task order.

Workers compute tasks in any order, each with its own :class:`~dexcraft_pb.pretrain.attempt.AttemptContext` and
one torch thread; the streams here yield their results strictly in submission order
(:mod:`~dexcraft_pb.ordered_workers`), so the parent writes the same outcomes whatever the worker count.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial

from dexcraft_pb.ordered_workers import ordered_local, ordered_ray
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
    return ordered_ray(partial(_task_runner, job), tasks, workers, address)
