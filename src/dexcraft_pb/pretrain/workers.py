"""Workers of a generation job: local processes, this process or Ray actors, results in task order.

Workers compute tasks in any order, each with its own :class:`~dexcraft_pb.pretrain.attempt.AttemptContext` and
one torch thread; the streams here yield their results strictly in submission order (:func:`_ordered`), so the
parent writes the same outcomes whatever the worker count.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.pretrain.attempt import AttemptContext
from dexcraft_pb.pretrain.folder import GenerationError
from dexcraft_pb.pretrain.tasks import AttemptResult, JobSpec, run_task
from dexcraft_pb.processes import parent_alive, run_tied_to_parent, tied_payload

TaskIter = Iterator[tuple[int, int]]


def _worker_main(job: JobSpec, tasks: Any, results: Any, parent_pid: int) -> None:
    """A local worker process (started through ``run_tied_to_parent``): one context, tasks in, results out; ends
    on None or when its parent is gone (at once where the kernel sends the death signal, else at the next item
    or idle second)."""
    import torch

    torch.set_num_threads(1)
    results.cancel_join_thread()  # never block exit on unread results (the parent may be gone)
    context = AttemptContext()
    while parent_alive(parent_pid):
        try:
            item = tasks.get(timeout=1.0)
        except queue.Empty:
            continue
        if item is None:
            return
        task, first = item
        results.put((task, run_task(job, context, task, first)))


def local_results(job: JobSpec, tasks: TaskIter, workers: int) -> Iterator[list[AttemptResult]]:
    """Results of ``tasks`` in task order, computed by ``workers`` processes (or here, for 1)."""
    if workers == 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # the same arithmetic as in a worker process: bitwise-equal results
        try:
            context = AttemptContext()
            for task, first in tasks:
                yield run_task(job, context, task, first)
        finally:
            torch.set_num_threads(threads)
        return
    ctx = multiprocessing.get_context("spawn")
    task_queue, result_queue = ctx.Queue(), ctx.Queue()
    payload = tied_payload(_worker_main, job)
    procs = [ctx.Process(target=run_tied_to_parent, args=(os.getpid(), payload, task_queue, result_queue,
                                                          os.getpid()), daemon=True) for _ in range(workers)]
    for proc in procs:
        proc.start()
    try:
        yield from _ordered(tasks, 2 * workers, task_queue.put, lambda: _get_result(result_queue, procs))
    finally:
        # Whatever is still queued or running would be discarded (its outcomes come after the last one
        # written), so the workers are stopped rather than drained; they write nothing but cache files.
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=10.0)


def _get_result(results: Any, procs: list[Any]) -> tuple[int, list[AttemptResult]]:
    while True:
        try:
            return results.get(timeout=1.0)
        except queue.Empty:
            dead = [p for p in procs if not p.is_alive()]
            if dead:
                raise DexcraftError(f"a worker process died (exit code {dead[0].exitcode})") from None


def _ordered(tasks: TaskIter, window: int, submit: Callable[[tuple[int, int]], None],
             receive: Callable[[], tuple[int, list[AttemptResult]]]) -> Iterator[list[AttemptResult]]:
    """Keep ``window`` tasks in flight; yield their results in submission order."""
    pending: deque[int] = deque()
    done: dict[int, list[AttemptResult]] = {}
    exhausted = False
    while True:
        while not exhausted and len(pending) < window:
            try:
                item = next(tasks)
            except StopIteration:
                exhausted = True
                break
            submit(item)
            pending.append(item[0])
        if not pending:
            return
        while pending[0] not in done:
            task, result = receive()
            done[task] = result
        yield done.pop(pending.popleft())


def ray_results(job: JobSpec, tasks: TaskIter, workers: int, address: str) -> Iterator[list[AttemptResult]]:
    """The same ordered stream from Ray actors (one context per actor)."""
    try:
        import ray
    except ImportError:
        raise GenerationError("--ray needs the optional 'cluster' extra (ray is not installed here); "
                              "run without --ray for local worker processes") from None
    if not ray.is_initialized():
        ray.init(address=address)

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

    yield from _ordered(tasks, 2 * workers, submit, receive)
