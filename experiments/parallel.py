"""Where the experiments' runs execute: a dask.distributed client, local or remote.

    with open_client(scheduler=None, workers=2) as client:     # LocalCluster on loopback
        results, failures = run_tasks(client, fn, tasks)

`scheduler=None` starts a LocalCluster on 127.0.0.1 (worker processes, one thread each,
dashboard off, nothing listening beyond loopback); `scheduler="tcp://host:8786"` joins an
existing cluster, waiting at most `connect_timeout_s` for it to answer (SchedulerUnreachable
otherwise, never a hang). A worker that dies mid-task has its task re-run elsewhere by the
scheduler (dask's `allowed-failures`, default 3); a task that still fails -- its worker died
every time, or it raised -- comes back in `failures` with the reason, and the others finish.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

DEFAULT_CONNECT_TIMEOUT_S = 10.0


class SchedulerUnreachable(RuntimeError):
    """The scheduler address did not answer in time."""


@dataclass
class TaskFailure:
    index: int
    task: Any
    reason: str


def default_workers() -> int:
    """Worker processes of a LocalCluster: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def open_client(
    scheduler: str | None = None,
    workers: int | None = None,
    processes: bool = True,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
) -> Iterator[Any]:
    """A dask.distributed Client (closed, with its LocalCluster, on exit)."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=connect_timeout_s)
        except (OSError, TimeoutError) as e:
            raise SchedulerUnreachable(
                f"dask scheduler {scheduler} did not answer within {connect_timeout_s:g} s "
                f"({type(e).__name__}: {e}); is `dask scheduler` running there and the port "
                "open? (without --scheduler the runs use a local cluster)"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or default_workers()
    # worker processes talk TCP on loopback only (free ports); threads talk in-process
    net = {"host": "127.0.0.1", "scheduler_port": 0} if processes else {}
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=processes,
        dashboard_address=None,
        silence_logs=40,  # logging.ERROR: a killed worker is reported by run_tasks instead
        **net,
    )
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def progress_printer(total: int, every: int) -> Callable[[int, Any], None]:
    """A `run_tasks` progress callback printing "  k/total runs" every `every` and at the end."""
    done = [0]

    def progress(_i: int, _r: Any) -> None:
        done[0] += 1
        if done[0] % every == 0 or done[0] == total:
            print(f"  {done[0]}/{total} runs", flush=True)

    return progress


def run_tasks(
    client: Any,
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    on_result: Callable[[int, Any], None] | None = None,
) -> tuple[list[Any], list[TaskFailure]]:
    """fn(task) for every task on the cluster: (results in task order, None where it failed;
    failures). `on_result(i, result)` is called as each one finishes (progress)."""
    from distributed import as_completed

    futures = client.map(fn, list(tasks), pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    results: list[Any] = [None] * len(futures)
    failures: list[TaskFailure] = []
    for fut in as_completed(futures):
        i = index[fut.key]
        if fut.status == "finished":
            results[i] = fut.result()
            if on_result is not None:
                on_result(i, results[i])
        else:
            exc = fut.exception()
            failures.append(TaskFailure(i, tasks[i], f"{type(exc).__name__}: {exc}"))
        fut.release()
    failures.sort(key=lambda f: f.index)
    return results, failures
