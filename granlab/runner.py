"""The ways of running a study: its runs as tasks, run in this process, in a pool of processes, or on dask.

:func:`run_study` runs the runs of a :class:`granlab.study.Study` that are not complete in
a result store (:mod:`granlab.store`) and returns a :class:`StudyOutcome`.  Each run is a
*task*, plain picklable data (:func:`task_for`) that :func:`execute` turns back into the
resolved scene and runs into the store, so the same function runs it in this process, in
a spawned worker process (``jobs``) or on a dask.distributed worker (``scheduler``).  A
run's lock is taken in the store: a run another process holds is retried after the others,
waiting for it.  Concurrent runs share the cores: numba threads a run = cores / runs at
once (:func:`threads_per_job`).  With ``progress``, a bar counts the runs done (tqdm, on
stderr) and lines about finished runs are written above it.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

from .scene import Scene, scene_from_dict
from .study import Study, StudyError


@dataclass
class StudyOutcome:
    """What :func:`run_study` did: keys run, skipped (already complete), failed (with why)."""

    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0


def cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def threads_per_job(jobs: int) -> int:
    """numba threads for each of ``jobs`` concurrent runs, so that jobs x threads <= cores."""
    return max(1, cores() // max(1, jobs))


def run_tasks(study: Study, store, force: bool = False) -> tuple[list[dict], list[str]]:
    """(tasks to run, keys already complete) for ``study`` in ``store``."""
    tasks, skipped = [], []
    for scene in study.runs:
        key = store.key(scene)
        if not force and store.is_complete(key):
            skipped.append(key)
            continue
        tasks.append(task_for(study, scene, store, key, force))
    return tasks, skipped


def task_for(study: Study, scene: Scene, store, key: str, force: bool) -> dict:
    """A run as plain data (picklable, for worker processes): the resolved scene rebuilds from it."""
    return {
        "key": key,
        "store": str(store.path),
        "config": scene.config,
        "source": scene.source,
        "name": scene.name,
        "swept": scene.swept,
        "study": study.name,
        "label": study.run_label(scene),
        "force": force,
        "threads": None,
        "progress": False,
        "wait": False,
    }


def execute(task: dict) -> dict:
    """Run one task into its store (in this process or a worker): returns its record.

    The run's lock is taken first; a run another process holds comes back as
    ``status = "busy"`` when ``task["wait"]`` is false (the caller retries it later,
    waiting), and one that became complete meanwhile as ``"skipped"``.
    """
    from .store import Store

    threads = task.get("threads")
    if threads:
        _set_numba_threads(threads)
    store = Store(task["store"])
    scene = scene_from_dict(task["config"], source=task["source"], name=task["name"])
    scene.swept = dict(task["swept"])
    return store.run(scene, key=task["key"], study=task["study"], force=task["force"],
                     progress=task["progress"], wait=task["wait"])


def _set_numba_threads(threads: int) -> None:
    import numba

    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))


def _execute_on_dask_worker(task: dict, threads_by_worker: dict) -> dict:
    from distributed import get_worker

    task = dict(task, threads=threads_by_worker.get(get_worker().address, 1))
    return execute(task)


def run_study(study: Study, store, force: bool = False, jobs: int = 1, scheduler: str | None = None,
              progress: bool = False, echo: Callable[[str], None] | None = None) -> StudyOutcome:
    """Run every run of ``study`` that is not complete in ``store`` (all of them with ``force``).

    ``jobs`` > 1 runs them in that many processes (spawned; numba threads per process so
    that jobs x threads <= cores); ``scheduler`` sends them to a dask.distributed
    scheduler at that address, or to a local cluster of ``jobs`` workers when it is
    ``"local"``.  ``progress`` shows a study bar (runs done, time left) and, in this
    process, each run's step bar; ``echo`` gets one line per finished run.
    """
    start = time.perf_counter()
    tasks, skipped = run_tasks(study, store, force)
    outcome = StudyOutcome(skipped=skipped)
    if not tasks:
        return outcome
    bar = _study_bar(study, len(tasks), progress)
    say = _echo(echo, bar)

    def finished(record: dict) -> None:
        status = record["status"]
        if status == "complete":
            outcome.ran.append(record["key"])
            say(f"done     {record['key']}  {record.get('label', record['name'])}  "
                f"({record['n_steps']} steps in {record['wall_seconds']:.1f} s)")
        elif status == "skipped":
            outcome.skipped.append(record["key"])
            say(f"skipped  {record['key']}  {record.get('label', record['name'])}  (completed by another process)")
        else:
            outcome.failed[record["key"]] = record.get("error", status)
            say(f"FAILED   {record['key']}  {record.get('label', record['name'])}: {record.get('error', status)}")
        if bar is not None:
            bar.update(1)

    labels = {t["key"]: t["label"] for t in tasks}
    try:
        if scheduler:
            _run_dask(tasks, scheduler, jobs, finished, labels)
        elif jobs > 1 and len(tasks) > 1:
            _run_processes(tasks, jobs, finished, labels)
        else:
            _run_here(tasks, progress, finished, labels)
    finally:
        if bar is not None:
            bar.close()
    outcome.seconds = time.perf_counter() - start
    return outcome


def _with_label(record: dict, labels: dict) -> dict:
    return {**record, "label": labels.get(record["key"], record.get("name", ""))}


def _run_here(tasks, progress, finished, labels) -> None:
    deferred = []
    for task in tasks:
        record = execute(dict(task, progress=progress))
        if record["status"] == "busy":
            deferred.append(task)
            continue
        finished(_with_label(record, labels))
    for task in deferred:  # held by another process: wait for it, then skip or run
        finished(_with_label(execute(dict(task, progress=progress, wait=True)), labels))


def _run_processes(tasks, jobs, finished, labels) -> None:
    import concurrent.futures
    import multiprocessing

    threads = threads_per_job(jobs)
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context) as pool:
        pending = {pool.submit(execute, dict(t, threads=threads)): t for t in tasks}
        try:
            while pending:
                done, _ = concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)
                for future in done:
                    task = pending.pop(future)
                    record = _result(future, task)
                    if record["status"] == "busy":
                        pending[pool.submit(execute, dict(task, threads=threads, wait=True))] = task
                        continue
                    finished(_with_label(record, labels))
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _result(future, task) -> dict:
    try:
        return future.result()
    except Exception as e:  # noqa: BLE001 - a worker that died or raised: the run failed, the study goes on
        return {"key": task["key"], "name": task["name"], "status": "failed", "error": f"{type(e).__name__}: {e}"}


def _run_dask(tasks, scheduler, jobs, finished, labels) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise StudyError("--scheduler", None, "needs dask.distributed: pip install 'granlab[dask]'") from None
    cluster = None
    if scheduler == "local":
        workers = max(1, min(jobs if jobs > 1 else cores(), len(tasks)))
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as e:
            raise StudyError("--scheduler", None, f"cannot reach the dask scheduler at {scheduler}: {e}") from None
    try:
        threads_by_worker = _dask_threads(client)
        futures = {client.submit(_execute_on_dask_worker, t, threads_by_worker, pure=False): t for t in tasks}
        queue = as_completed(list(futures))
        for future in queue:
            task = futures[future]
            record = _result(future, task)
            if record["status"] == "busy":
                again = client.submit(_execute_on_dask_worker, dict(task, wait=True), threads_by_worker, pure=False)
                futures[again] = task
                queue.add(again)
                continue
            finished(_with_label(record, labels))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _dask_threads(client) -> dict[str, int]:
    """numba threads for each dask worker: its host's cores over the worker threads on that host."""
    workers = client.scheduler_info().get("workers", {})
    cpus = client.run(os.cpu_count)
    by_host: dict[str, int] = {}
    for info in workers.values():
        by_host[info.get("host", "")] = by_host.get(info.get("host", ""), 0) + int(info.get("nthreads", 1))
    return {addr: max(1, int(cpus.get(addr) or 1) // max(1, by_host.get(info.get("host", ""), 1)))
            for addr, info in workers.items()}


def _study_bar(study: Study, total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", file=sys.stderr, desc=f"study {study.name}", dynamic_ncols=True,
                bar_format="{desc}: {n_fmt}/{total_fmt} runs |{bar}| [{elapsed}<{remaining}]")


def _echo(echo, bar):
    if echo is None:
        return lambda line: None
    if bar is None:
        return echo
    from tqdm import tqdm

    def say(line):
        with tqdm.external_write_mode(file=sys.stderr):  # clear the bars, write, redraw
            echo(line)

    return say


__all__ = ["StudyOutcome", "run_study", "run_tasks", "task_for", "execute", "cores", "threads_per_job"]
