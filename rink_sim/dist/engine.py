"""Run many independent tasks: in this process, on a local Dask cluster, or on a remote one.

``batch``, ``sweep`` and ``stress`` hand their runs to :func:`run_tasks` as :class:`Task` objects:
a name (reported if the task fails), a top-level function and its arguments. The arguments carry
everything by value (scene, parameters, seeds), so a worker needs no shared filesystem, only the
same rink_sim installed; a task returns its results by value too.

Engines (:class:`Engine`):

* ``Engine(scheduler="tcp://host:8786")``: an existing ``dask.distributed`` cluster;
* ``Engine(workers=N)`` with N > 1: an in-process ``LocalCluster`` of N single-threaded worker
  processes on 127.0.0.1 (default: one per core), closed afterwards;
* ``Engine(workers=1)``: no Dask at all, the tasks run one after the other in this process.

Whatever the engine and whatever order the tasks finish in, the results come back in the order of
the tasks, so the same tasks give the same results. A task that raises is retried
(``retries``, default 2); a worker lost mid-task (killed, out of memory) makes the scheduler run
the task again on another worker, so no result is lost. A task that still fails is reported by its
name in :attr:`Outcome.failures` while every other task completes. Progress (done/total, ETA) goes
to stderr through :class:`rink_sim.progress.Progress` or a callback.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from rink_sim.errors import ConfigError, RinkSimError
from rink_sim.progress import Progress

DEFAULT_RETRIES = 2


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args)``; ``name`` must be unique within a run."""

    name: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()


@dataclass(frozen=True)
class TaskFailure:
    name: str
    error: str


@dataclass
class Outcome:
    """``results[i]`` is task i's return value (None where it failed); failures by name."""

    results: list[Any]
    failures: list[TaskFailure] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures


@dataclass(frozen=True)
class Engine:
    """Where tasks run: ``scheduler`` (an address) wins over ``workers``; ``workers`` None is one
    per core, 1 is in-process without Dask."""

    scheduler: str | None = None
    workers: int | None = None
    retries: int = DEFAULT_RETRIES

    def __post_init__(self) -> None:
        if self.workers is not None and not (isinstance(self.workers, int)
                                             and 1 <= self.workers <= 1024):
            raise ConfigError(f"--jobs: got {self.workers!r}; allowed an integer in 1..1024")
        if self.scheduler is not None and not self.scheduler.strip():
            raise ConfigError("--scheduler: empty address; allowed e.g. tcp://10.0.0.5:8786")
        if not (isinstance(self.retries, int) and self.retries >= 0):
            raise ConfigError(f"retries: got {self.retries!r}; allowed an integer >= 0")

    @property
    def local_workers(self) -> int:
        return self.workers if self.workers is not None else (os.cpu_count() or 1)

    def describe(self) -> str:
        if self.scheduler:
            return f"Dask cluster at {self.scheduler}"
        n = self.local_workers
        return "this process" if n == 1 else f"local Dask cluster, {n} worker processes"


def run_tasks(tasks: Sequence[Task], engine: Engine | None = None, label: str = "tasks",
              progress: bool | Callable[[int, int], None] = True) -> Outcome:
    """Run ``tasks`` on ``engine`` (default: a local cluster, one worker per core).

    Raises:
        ConfigError: duplicate task names, or Dask missing / the scheduler unreachable.
    """
    eng = engine if engine is not None else Engine()
    names = [t.name for t in tasks]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"task {dup[0]!r} is given twice; every task needs its own name")
    if not tasks:
        return Outcome([])
    report = _reporter(len(tasks), label, progress)
    try:
        if eng.scheduler is None and (eng.local_workers == 1 or len(tasks) == 1):
            return _run_here(tasks, eng.retries, report)
        return _run_dask(tasks, eng, report)
    finally:
        report(-1)


def _reporter(total: int, label: str, progress: bool | Callable[[int, int], None]
              ) -> Callable[[int], None]:
    """``report(done)`` after each task; ``report(-1)`` at the end."""
    if callable(progress):
        cb = progress
        return lambda done: None if done < 0 else cb(done, total)
    bar = Progress(total, label, enabled=bool(progress))

    def report(done: int) -> None:
        if done < 0:
            bar.close()
        else:
            bar.update()

    return report


def _failure_text(exc: BaseException) -> str:
    if isinstance(exc, RinkSimError):
        return str(exc)
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" (at {last[0].filename}:{last[0].lineno})" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _run_here(tasks: Sequence[Task], retries: int, report: Callable[[int], None]) -> Outcome:
    out = Outcome([None] * len(tasks))
    for i, task in enumerate(tasks):
        for attempt in range(retries + 1):
            try:
                out.results[i] = task.fn(*task.args)
                break
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # reported by name; the other tasks go on
                if attempt == retries:
                    out.failures.append(TaskFailure(task.name, _failure_text(e)))
        report(i + 1)
    return out


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Ignore SIGINT while the local cluster starts its worker processes: they inherit the
    ignored signal, so a Ctrl-C at the terminal, which reaches the whole process group,
    interrupts only this process, which then closes the cluster. (A Ctrl-C in the second or two
    the cluster takes to start is ignored; the next one works.)"""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to set
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _shared_args(client: Any, tasks: Sequence[Task]) -> list[tuple[Any, ...]]:
    """The tasks' arguments, with every object that several tasks share (the same scene under
    several defences) sent to the cluster once (``scatter``) instead of inside every task; still
    by value, and copied to every worker, so a lost worker loses no input."""
    count: dict[int, int] = {}
    for t in tasks:
        for a in t.args:
            count[id(a)] = count.get(id(a), 0) + 1
    shared = {}
    for t in tasks:
        for a in t.args:
            if count[id(a)] > 1 and id(a) not in shared and not isinstance(
                    a, int | float | str | bool | type(None)):
                shared[id(a)] = client.scatter(a, hash=False, broadcast=True)
    return [tuple(shared.get(id(a), a) for a in t.args) for t in tasks]


def _run_dask(tasks: Sequence[Task], eng: Engine, report: Callable[[int], None]) -> Outcome:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ConfigError(
            "running tasks on Dask needs dask[distributed], a dependency of rink_sim: "
            "pip install 'dask[distributed]' (or --jobs 1 to run them in this process)") from None
    logging.getLogger("distributed").setLevel(logging.ERROR)
    cluster = None
    try:
        if eng.scheduler is not None:
            try:
                client = Client(eng.scheduler, timeout="20s")
            except (OSError, TimeoutError) as e:
                raise ConfigError(f"--scheduler {eng.scheduler!r}: cannot connect ({e}); "
                                  "allowed the address of a running dask scheduler, "
                                  "e.g. tcp://10.0.0.5:8786") from None
        else:
            with _workers_ignore_ctrl_c():
                cluster = LocalCluster(n_workers=min(eng.local_workers, len(tasks)),
                                       threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None,
                                       # the workers' own log lines are never the user's to read:
                                       # a task's failure comes back through its future and is
                                       # named by run_tasks; without this, a worker whose
                                       # heartbeat outlives the scheduler on Ctrl-C prints a
                                       # traceback under load
                                       silence_logs=logging.CRITICAL)
                client = Client(cluster)
        with client:
            args = _shared_args(client, tasks)
            futures = [client.submit(t.fn, *a, key=f"{t.name}-{i}", pure=False,
                                     retries=eng.retries)
                       for i, (t, a) in enumerate(zip(tasks, args, strict=True))]
            index = {f.key: i for i, f in enumerate(futures)}
            out = Outcome([None] * len(tasks))
            failed: dict[int, str] = {}
            for done, fut in enumerate(as_completed(futures), start=1):
                i = index[fut.key]
                # result() also waits for a task that finished on a worker lost since then (its
                # result is recomputed elsewhere): only a task that keeps failing is a failure
                try:
                    out.results[i] = fut.result()
                except Exception as exc:  # the task's own error, after its retries
                    failed[i] = _failure_text(exc)
                report(done)
            out.failures = [TaskFailure(tasks[i].name, failed[i]) for i in sorted(failed)]
            return out
    finally:
        if cluster is not None:
            cluster.close()
