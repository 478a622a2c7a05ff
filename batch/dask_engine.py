"""``--dask``: the same per-input tasks (``tasks.run_task``) on a Dask cluster, through
``dask.distributed`` (an optional dependency: ``pip install constrained_unwrap[dask]``).

``tcp://HOST:PORT`` connects to a running scheduler; ``local:N`` starts a ``LocalCluster`` of
N worker processes (one thread each) for this run. Workers must import
``constrained_unwrap`` and see the inputs and the output folder at the same paths.
"""
from __future__ import annotations

from collections.abc import Callable

CONNECT_TIMEOUT_S = 5


class DaskUnavailable(RuntimeError):
    """dask.distributed is not installed, or the scheduler cannot be reached."""


def run_dask(task_list, out_dir: str, address: str, emit: Callable[[int, dict], None],
             timeout: float | None = None) -> None:
    """Submit every task, ``emit(i, entry)`` in input order. A task whose worker died
    (Dask's KilledWorker), that raised or that passes ``timeout`` seconds fails that input.
    Raises DaskUnavailable before anything runs when there is no cluster to run on."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise DaskUnavailable(f"--dask needs dask.distributed ({exc}): pip install "
                              f"'constrained_unwrap[dask]'") from None
    from . import pool
    from .tasks import failed_entry
    # A crashing input must fail once, not take down worker after worker on its retries.
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster, client = _connect(address, Client, LocalCluster)
        try:
            futures = [client.submit(pool.TASK_FUNCTION, task, out_dir, pure=False,
                                     key=f"constrained-unwrap-{i}-{task.output}")
                       for i, task in enumerate(task_list)]
            for i, (task, fut) in enumerate(zip(task_list, futures)):
                try:
                    entry = fut.result(timeout=timeout)
                except TimeoutError:
                    fut.cancel()
                    entry = failed_entry(task, f"timed out after {timeout:g} s (Dask)")
                except Exception as exc:  # KilledWorker, or the task raised on the worker
                    entry = failed_entry(task, f"Dask task failed: {type(exc).__name__}: "
                                               f"{exc}")
                emit(i, entry)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def _connect(address: str, Client, LocalCluster):
    """(cluster or None, client) for ``local:N`` or a scheduler address."""
    if address.startswith("local:"):
        cluster = LocalCluster(n_workers=int(address[len("local:"):]), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        return cluster, Client(cluster)
    try:
        return None, Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise DaskUnavailable(f"cannot reach the Dask scheduler at {address} within "
                              f"{CONNECT_TIMEOUT_S} s: {exc}") from None
