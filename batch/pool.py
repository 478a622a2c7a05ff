"""Running batch tasks: in this process, or in a pool of spawned worker processes, each input
isolated (a worker that dies, times out or runs out of memory fails that input only and is
replaced by a fresh one).

Each worker is a new interpreter (spawn, never fork: Blender's module holds global state that
must not be shared), so it has a Blender module of its own, imported on its first .blend.
Results come back in input order.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from multiprocessing.connection import wait

from . import tasks as tasks_module

# The function a worker runs on one task: ``tasks.run_task``. A module attribute (looked up
# when a task is sent, passed by reference) so that a test can put a crashing one in its place.
TASK_FUNCTION = tasks_module.run_task
# BLAS threads per worker: the workers already use the cores, and one thread everywhere keeps
# the floating point identical whatever the number of workers (as Dask's workers do).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def run_in_process(task_list, out_dir: str, emit: Callable[[int, dict], None]) -> None:
    """Every task here, one after another (``--jobs 0``, and Blender's own Python): no
    isolation, a crash ends the run."""
    for i, task in enumerate(task_list):
        emit(i, TASK_FUNCTION(task, out_dir))


def worker_sys_path() -> list[str]:
    """This process's module path without the script folders an imported bpy added: passed
    on to a spawned worker they come first and their ``bpy`` (Blender's scripts, without
    the compiled module) would shadow the real one."""
    bpy = sys.modules.get("bpy")
    if bpy is None:
        return list(sys.path)
    roots = [os.path.join(os.path.realpath(bpy.utils.resource_path(kind)), "")
             for kind in ("LOCAL", "USER", "SYSTEM") if bpy.utils.resource_path(kind)]
    return [p for p in sys.path
            if not any(os.path.join(os.path.realpath(p), "").startswith(r) for r in roots)]


def _worker(conn, max_memory_mb: int | None, path: list[str]) -> None:
    """A worker's loop: receive (function, task, out_dir), send back its entry; None stops."""
    sys.path[:] = path
    if max_memory_mb:
        import resource
        limit = max_memory_mb * 2 ** 20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    # Ctrl-C goes to the whole process group: the parent stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        msg = conn.recv()
        if msg is None:
            return
        fn, task, out_dir = msg
        t0 = time.perf_counter()
        try:
            result = fn(task, out_dir)
        except MemoryError:
            result = tasks_module.failed_entry(
                task, f"out of memory (limit --max-memory {max_memory_mb} MB)"
                if max_memory_mb else "out of memory", time.perf_counter() - t0)
        except Exception as exc:  # a bug on one input must not end the others
            result = tasks_module.failed_entry(
                task, f"internal error: {type(exc).__name__}: {exc}", time.perf_counter() - t0)
        conn.send(result)


class _Slot:
    """One worker process, its pipe and the task it is running."""

    def __init__(self, ctx, max_memory_mb):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, max_memory_mb, worker_sys_path()),
                                daemon=True)
        self.proc.start()
        child.close()
        self.index = None
        self.started = 0.0

    def send(self, index: int, task, out_dir: str) -> None:
        self.index, self.started = index, time.monotonic()
        self.conn.send((TASK_FUNCTION, task, out_dir))

    def stop(self, kill: bool = False) -> None:
        try:
            if kill:
                self.proc.kill()
            else:
                self.conn.send(None)
        except (OSError, ValueError):
            pass
        self.proc.join(timeout=5 if not kill else None)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def death_message(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        name = signal.Signals(-exitcode).name
        why = (" (kill -9, or the system's out-of-memory killer)" if -exitcode == signal.SIGKILL
               else "")
        return f"worker process died: killed by {name}{why}"
    return f"worker process died with exit code {exitcode}"


def run_pool(task_list, out_dir: str, jobs: int, emit: Callable[[int, dict], None],
             timeout: float | None = None, max_memory_mb: int | None = None) -> None:
    """Run the tasks on ``jobs`` spawned workers; ``emit(i, entry)`` for each, in input
    order. A worker that dies or passes ``timeout`` seconds on one input fails that input
    (``tasks.failed_entry``) and is replaced."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    ctx = multiprocessing.get_context("spawn")
    pending = list(range(len(task_list)))[::-1]
    done: dict[int, dict] = {}
    next_emit = 0
    slots = [_Slot(ctx, max_memory_mb) for _ in range(min(jobs, len(task_list)))]
    try:
        while next_emit < len(task_list):
            for slot in slots:
                if slot.index is None and pending:
                    i = pending.pop()
                    slot.send(i, task_list[i], out_dir)
            busy = [s for s in slots if s.index is not None]
            waits = [s.conn for s in busy] + [s.proc.sentinel for s in busy]
            limit = None
            if timeout is not None:
                limit = max(0.0, min(s.started + timeout for s in busy) - time.monotonic())
            ready = set(wait(waits, timeout=limit))
            for k, slot in enumerate(slots):
                if slot.index is None:
                    continue
                entry = _collect(slot, ready, timeout, task_list, out_dir)
                if entry is None:
                    continue
                done[slot.index] = entry
                if not slot.proc.is_alive() or entry.get("_restart"):
                    entry.pop("_restart", None)
                    slot.stop(kill=True)
                    slots[k] = _Slot(ctx, max_memory_mb)
                else:
                    slot.index = None
            while next_emit in done:
                emit(next_emit, done.pop(next_emit))
                next_emit += 1
    finally:
        # Ctrl-C or an error here: stop the workers, drop what the busy ones had staged
        for slot in slots:
            busy = slot.index is not None
            slot.stop(kill=busy)
            if busy:
                tasks_module.clean_staging(out_dir, task_list[slot.index])


def _collect(slot: _Slot, ready: set, timeout, task_list, out_dir) -> dict | None:
    """The entry of the slot's task if it finished, died or ran out of time, else None."""
    task = task_list[slot.index]
    elapsed = time.monotonic() - slot.started
    if slot.conn in ready:
        try:
            return slot.conn.recv()
        except (EOFError, OSError):
            pass  # the worker died while sending: handled as a death below
    if slot.proc.sentinel in ready or not slot.proc.is_alive():
        slot.proc.join()
        tasks_module.clean_staging(out_dir, task)
        return tasks_module.failed_entry(task, death_message(slot.proc.exitcode), elapsed)
    if timeout is not None and elapsed >= timeout:
        slot.proc.kill()
        slot.proc.join()
        tasks_module.clean_staging(out_dir, task)
        entry = tasks_module.failed_entry(task, f"timed out after {timeout:g} s", elapsed)
        entry["_restart"] = True
        return entry
    return None
