"""Items computed by local worker processes in any order, their results handed back strictly in item order.

A generation job (G2D-Pretrain, MimicGen) runs independent attempts, each a function of its own seed, and writes
their outcomes in attempt order, so the output is the same bits whatever the worker count. :func:`ordered_local`
runs the items here (one worker) or in spawned processes that die with their parent
(:func:`~dexcraft_pb.processes.run_tied_to_parent`); :func:`ordered_ray` runs them on Ray actors through the same
in-order window, :func:`ordered`. Every item is a tuple whose first element is its key (unique, hashable): the
worker calls ``run(*item)`` and the result travels back under that key.

Every worker computes with one torch thread, and so does the single-worker path while it runs: the arithmetic,
and with it every bit of the results, is the same in both.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import pickle
import queue
import traceback
from collections import deque
from collections.abc import Callable, Hashable, Iterator
from contextlib import AbstractContextManager, ExitStack
from dataclasses import dataclass
from typing import Any

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.processes import parent_alive, run_tied_to_parent, tied_payload

# A picklable factory, called once in each worker: its context manager yields the function that runs one item.
Setup = Callable[[], AbstractContextManager[Callable[..., Any]]]


@dataclass(frozen=True)
class _Raised:
    """An exception an item raised in a worker, re-raised by the parent when that item's turn comes."""

    error: BaseException

    @classmethod
    def of(cls, err: Exception) -> _Raised:
        try:
            pickle.loads(pickle.dumps(err))
        except Exception:  # an exception that cannot travel goes as its text (with the worker's traceback)
            return cls(RuntimeError(f"{type(err).__name__}: {err}\n{traceback.format_exc()}"))
        return cls(err)


def _worker_main(setup: Setup, items: Any, results: Any, parent_pid: int) -> None:
    """A worker process (started through ``run_tied_to_parent``): items in, results out; ends on None or when its
    parent is gone (at once where the kernel sends the death signal, else at the next item or idle second)."""
    import torch

    torch.set_num_threads(1)
    results.cancel_join_thread()  # never block exit on unread results (the parent may be gone)
    with setup() as run:
        while parent_alive(parent_pid):
            try:
                item = items.get(timeout=1.0)
            except queue.Empty:
                continue
            if item is None:
                return
            try:
                result = run(*item)
            except Exception as err:  # the parent raises it in item order, as the single-worker path would
                result = _Raised.of(err)
            results.put((item[0], result))


def ordered_local(setup: Setup, items: Iterator[tuple[Any, ...]], workers: int) -> Iterator[Any]:
    """Results of ``items`` in item order, computed by ``workers`` processes (or here, for 1).

    ``items`` is read lazily: at most ``2 * workers`` are in flight, and the next is drawn only after a result
    was taken, so what the caller learnt from earlier results can shape later items. Closing the stream stops
    the workers; what they were computing is discarded.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if workers == 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # the arithmetic of a worker process: bitwise-equal results
        try:
            with setup() as run:
                for item in items:
                    yield run(*item)
        finally:
            torch.set_num_threads(threads)
        return
    ctx = multiprocessing.get_context("spawn")
    item_queue, result_queue = ctx.Queue(), ctx.Queue()
    payload = tied_payload(_worker_main, setup)
    procs = [ctx.Process(target=run_tied_to_parent, args=(os.getpid(), payload, item_queue, result_queue,
                                                          os.getpid()), daemon=True) for _ in range(workers)]
    for proc in procs:
        proc.start()
    try:
        for result in ordered(items, 2 * workers, item_queue.put, lambda: _get_result(result_queue, procs)):
            if isinstance(result, _Raised):
                raise result.error
            yield result
    finally:
        # Whatever is still queued or running would be discarded (its results come after the last one taken),
        # so the workers are stopped rather than drained.
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=10.0)


def ordered_ray(setup: Setup, items: Iterator[tuple[Any, ...]], workers: int, address: str) -> Iterator[Any]:
    """:func:`ordered_local` on ``workers`` Ray actors of the cluster at ``address`` (``dexcraft_pb.cluster``).

    ``setup`` travels to each actor (so whatever it holds must be data, not paths only this machine can read);
    each actor enters it once and runs items with one torch thread, as a local worker does, so the results are
    the same bits as the local path's.
    """
    from dexcraft_pb.cluster import ray_module

    ray = ray_module(address)

    @ray.remote(num_cpus=1)
    class _Actor:
        def __init__(self, actor_setup: Setup) -> None:
            import torch

            torch.set_num_threads(1)
            self.stack = ExitStack()
            self.run = self.stack.enter_context(actor_setup())

        def run_item(self, item: tuple[Any, ...]) -> tuple[Hashable, Any]:
            try:
                return item[0], self.run(*item)
            except Exception as err:  # raised by the driver in item order, as locally
                return item[0], _Raised.of(err)

    actors = [_Actor.remote(setup) for _ in range(workers)]
    futures: dict[Any, Hashable] = {}
    turns = itertools.count()

    def submit(item: tuple[Any, ...]) -> None:
        futures[actors[next(turns) % workers].run_item.remote(item)] = item[0]

    def receive() -> tuple[Hashable, Any]:
        ready, _ = ray.wait(list(futures), num_returns=1)
        futures.pop(ready[0])
        return ray.get(ready[0])

    try:
        for result in ordered(items, 2 * workers, submit, receive):
            if isinstance(result, _Raised):
                raise result.error
            yield result
    finally:
        for actor in actors:  # what they still compute comes after the last result taken: discarded
            ray.kill(actor)


def _get_result(results: Any, procs: list[Any]) -> tuple[Hashable, Any]:
    while True:
        try:
            return results.get(timeout=1.0)
        except queue.Empty:
            dead = [p for p in procs if not p.is_alive()]
            if dead:
                raise DexcraftError(f"a worker process died (exit code {dead[0].exitcode})") from None


def ordered(items: Iterator[tuple[Any, ...]], window: int, submit: Callable[[tuple[Any, ...]], None],
            receive: Callable[[], tuple[Hashable, Any]]) -> Iterator[Any]:
    """Keep ``window`` items in flight (``submit``); yield their results (``receive``: key, result, in any
    order) in submission order."""
    pending: deque[Hashable] = deque()
    done: dict[Hashable, Any] = {}
    exhausted = False
    while True:
        while not exhausted and len(pending) < window:
            try:
                item = next(items)
            except StopIteration:
                exhausted = True
                break
            submit(item)
            pending.append(item[0])
        if not pending:
            return
        while pending[0] not in done:
            key, result = receive()
            done[key] = result
        yield done.pop(pending.popleft())
