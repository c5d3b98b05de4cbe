"""Where the logs of a batch are audited: in this process, a local process pool, or Ray.

One unit of work, :func:`audit_task` (one log to a :class:`TaskResult`), and three engines
with one interface: :meth:`Engine.run` calls ``on_done`` once per task, as each finishes (in
completion order; the caller restores input order). A failure of one log, even an unexpected
exception, becomes that task's error and the others go on.

- :class:`SerialEngine`: one log after another, with the per-step progress bar.
- :class:`ProcessPoolEngine`: ``--jobs N`` worker processes, forked from a ``forkserver``
  that imported the audit once (no state or threads inherited from the parent, and no
  per-worker import cost).
- :class:`RayEngine`: ``--engine ray [--address ...]``, one Ray task per log (the ``[ray]``
  extra); results are pulled with ``ray.wait`` as they finish.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Protocol

from actfovea_replay.commands.audit_log import audit_one
from actfovea_replay.errors import ActFoveaError, ExitCode, OptionalDependencyError
from actfovea_replay.kinematics.urdf import YOURDFPY_MODULE
from actfovea_replay.report.results import AuditOutcome, AuditProgress

if TYPE_CHECKING:
    from actfovea_replay.ingest.load import LoadOptions

ENGINES: Final = ("local", "ray")
"""``--engine`` values: ``local`` (serial for one job, else a process pool) and ``ray``."""
POOL_START_METHOD: Final = "forkserver"
"""How pool workers start: forked from a clean server process (``fork`` from this process
could inherit held locks of OpenCV's or Arrow's threads; ``spawn`` re-imports per worker)."""
POOL_PRELOAD: Final = ("actfovea_replay.commands.audit_log", YOURDFPY_MODULE)
"""Modules the fork server imports once, before it forks workers: the audit, and the URDF
parser that :mod:`~actfovea_replay.kinematics.urdf` imports only on first use (every worker
parses a URDF; imported here, it is imported once, not once per worker)."""
WORKER_OPENCV_THREADS: Final = 1
"""OpenCV threads in a worker process: one log per core, so OpenCV's own pool would only take
CPU from the next worker (its second thread spins without shortening a 128 px step)."""


def init_worker() -> None:
    """Set up a pool or Ray worker process before its first log."""
    import cv2

    cv2.setNumThreads(WORKER_OPENCV_THREADS)


PARENT_CHECK_S: Final = 1.0
"""How often a pool worker checks that the process that started the pool is still alive."""
ORPHAN_EXIT_CODE: Final = 70
"""Exit status of a worker that found its parent gone (EX_SOFTWARE)."""


def init_pool_worker(parent_pid: int | None = None) -> None:
    """:func:`init_worker` for a ``--jobs`` pool process, which also ignores SIGINT: a Ctrl-C in
    the terminal reaches the whole process group, and only the parent should decide what it
    means (cancel the batch; the finished logs stay written). Ray manages its own workers'
    signals. The worker also watches ``parent_pid`` when given (:func:`watch_parent`)."""
    import signal

    init_worker()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        watch_parent(parent_pid)


def parent_alive(parent_pid: int, first_ppid: int) -> bool:
    """Whether the pool's parent still runs: this process was not re-parented (its fork server
    died) and ``parent_pid`` exists."""
    if os.getppid() != first_ppid:
        return False
    try:
        os.kill(parent_pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - a reused pid of another user
        return False
    return True


def watch_parent(parent_pid: int, interval_s: float = PARENT_CHECK_S) -> threading.Thread:
    """Start a daemon thread that ends this process once ``parent_pid`` is gone.

    A ``kill -9`` of the parent runs none of its clean-up, and a pool worker (or the fork server
    it came from) would otherwise go on auditing for nobody, holding memory and the resource
    tracker, with parent 1. The worker notices within ``interval_s``.
    """
    first_ppid = os.getppid()

    def watch() -> None:
        while parent_alive(parent_pid, first_ppid):
            time.sleep(interval_s)
        os._exit(ORPHAN_EXIT_CODE)

    thread = threading.Thread(target=watch, name="actfovea-parent-watch", daemon=True)
    thread.start()
    return thread


@dataclass(frozen=True, slots=True, kw_only=True)
class AuditTask:
    """One log to audit: its position in the batch, path and output slug."""

    index: int
    path: Path
    slug: str


@dataclass(frozen=True, slots=True, kw_only=True)
class TaskError:
    """A failed task, in a form that crosses process boundaries (exceptions may not pickle)."""

    message: str
    exit_code: ExitCode
    file: str | None = None

    def to_error(self) -> ActFoveaError:
        """The error again, with its exit code."""
        error = ActFoveaError(self.message)
        error.exit_code = self.exit_code
        return error


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TaskResult:
    """What a task returns: the outcome, or the error that stopped it."""

    task: AuditTask
    outcome: AuditOutcome | None = None
    error: TaskError | None = None


def audit_task(
    task: AuditTask, options: LoadOptions, progress: AuditProgress | None = None
) -> TaskResult:
    """Audit one log; never raises for a bad log (an internal error is reported as one)."""

    try:
        return TaskResult(task=task, outcome=audit_one(task.path, options, progress=progress))
    except ActFoveaError as err:
        return TaskResult(
            task=task, error=TaskError(message=err.one_line(), exit_code=err.exit_code)
        )
    except Exception as err:  # one log's bug must not lose the batch
        last = traceback.extract_tb(err.__traceback__)[-1]
        where = f"{Path(last.filename).name}:{last.lineno}"
        message = f"{task.path.name}: internal error ({type(err).__name__} at {where}): {err}"
        return TaskResult(task=task, error=TaskError(message=message, exit_code=ExitCode.ERROR))


def log_bytes(path: Path) -> int:
    """The size of a log on disk: a file's, or the sum of a directory's files (a rosbag2 bag);
    0 when it cannot be read (the audit reports why)."""
    try:
        if path.is_dir():
            return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
        return path.stat().st_size
    except OSError:
        return 0


def largest_first(tasks: Sequence[AuditTask], size: Callable[[Path], int]) -> list[AuditTask]:
    """``tasks`` by decreasing ``size`` of their log, ties in batch order.

    A pool takes the queued tasks in order; with the longest audits (the largest logs, as an
    audit's cost grows with the steps and the frames) started first, the batch does not end on
    one worker auditing a large log while the others idle. Results are reported in batch order
    by the caller, so the order of work changes no output.
    """
    sizes = {task.index: size(task.path) for task in tasks}
    return sorted(tasks, key=lambda task: (-sizes[task.index], task.index))


class Engine(Protocol):
    """Runs tasks and reports each result as it finishes."""

    def run(
        self,
        tasks: Sequence[AuditTask],
        options: LoadOptions,
        on_done: Callable[[TaskResult], None],
    ) -> None:
        """Audit every task; call ``on_done`` once per task, in completion order."""


@dataclass(slots=True)
class SerialEngine:
    """In this process, one log after another (the per-step progress bar is drawn)."""

    progress: AuditProgress | None = None

    def run(
        self,
        tasks: Sequence[AuditTask],
        options: LoadOptions,
        on_done: Callable[[TaskResult], None],
    ) -> None:
        for task in tasks:
            on_done(audit_task(task, options, self.progress))


@dataclass(slots=True)
class ProcessPoolEngine:
    """``jobs`` worker processes; a log bar advances as logs finish."""

    jobs: int
    progress: AuditProgress | None = None

    def run(
        self,
        tasks: Sequence[AuditTask],
        options: LoadOptions,
        on_done: Callable[[TaskResult], None],
    ) -> None:
        if not tasks:
            return
        workers = max(1, min(self.jobs, len(tasks)))
        if self.progress is not None:
            self.progress.begin(f"{len(tasks)} logs, {workers} jobs", len(tasks))
        try:
            context = get_context(POOL_START_METHOD)
            if POOL_START_METHOD == "forkserver":
                context.set_forkserver_preload(list(POOL_PRELOAD))
            with ProcessPoolExecutor(
                max_workers=workers,
                mp_context=context,
                initializer=init_pool_worker,
                initargs=(os.getpid(),),
            ) as pool:
                pending: dict[Future[TaskResult], AuditTask] = {
                    pool.submit(audit_task, task, options): task
                    for task in largest_first(tasks, log_bytes)
                }
                try:
                    while pending:
                        done, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for future in sorted(done, key=lambda f: pending[f].index):
                            task = pending.pop(future)
                            on_done(_result_of(future, task))
                            if self.progress is not None:
                                self.progress.advance()
                except KeyboardInterrupt:
                    # Queued logs are dropped; the ones running finish (their results are not
                    # written): a resumed batch redoes exactly the logs without a report.
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
        finally:
            if self.progress is not None:
                self.progress.end()


def _result_of(future: Future[TaskResult], task: AuditTask) -> TaskResult:
    try:
        return future.result()
    except Exception as err:  # a worker that died (killed, out of memory)
        message = f"{task.path.name}: the worker auditing it failed ({type(err).__name__}: {err})"
        return TaskResult(task=task, error=TaskError(message=message, exit_code=ExitCode.ERROR))


@dataclass(slots=True)
class RayEngine:
    """One Ray task per log on a running cluster (``address``) or a local one (``None``).

    ``num_cpus`` sizes a local cluster started here (``None``: Ray's default, every core);
    a cluster started here is shut down after the batch.
    """

    address: str | None = None
    num_cpus: int | None = None
    progress: AuditProgress | None = None

    def run(
        self,
        tasks: Sequence[AuditTask],
        options: LoadOptions,
        on_done: Callable[[TaskResult], None],
    ) -> None:
        ray = _import_ray()
        started = not ray.is_initialized()
        if started:
            arguments: dict[str, Any] = {
                "address": self.address,
                "include_dashboard": False,
                "log_to_driver": False,
                "configure_logging": False,
            }
            if self.address is None and self.num_cpus is not None:
                arguments["num_cpus"] = self.num_cpus
            ray.init(**arguments)
        if self.progress is not None:
            self.progress.begin(f"{len(tasks)} logs on ray", len(tasks))
        try:
            remote = ray.remote(_ray_audit_task)
            shared = ray.put(options)
            pending = {remote.remote(task, shared): task for task in tasks}
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for reference in done:
                    task = pending.pop(reference)
                    try:
                        result: TaskResult = ray.get(reference)
                    except Exception as err:  # a lost worker or node
                        message = f"{task.path.name}: the Ray task failed ({type(err).__name__})"
                        result = TaskResult(
                            task=task, error=TaskError(message=message, exit_code=ExitCode.ERROR)
                        )
                    on_done(result)
                    if self.progress is not None:
                        self.progress.advance()
        finally:
            if self.progress is not None:
                self.progress.end()
            if started:
                ray.shutdown()


def _ray_audit_task(task: AuditTask, options: LoadOptions) -> TaskResult:
    init_worker()
    return audit_task(task, options)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as err:
        msg = "--engine ray needs the [ray] extra: pip install 'actfovea-replay[ray]'"
        raise OptionalDependencyError(msg) from err
    return ray


def make_engine(
    engine: str,
    *,
    jobs: int,
    address: str | None = None,
    progress: AuditProgress | None = None,
) -> Engine:
    """The engine ``--engine`` / ``--jobs`` / ``--address`` ask for."""
    if engine == "ray":
        return RayEngine(address=address, num_cpus=jobs if address is None and jobs > 1 else None)
    if engine != "local":
        from actfovea_replay.errors import UsageError

        raise UsageError(f"unknown --engine {engine!r}: expected {' or '.join(ENGINES)}")
    if jobs <= 1:
        return SerialEngine(progress=progress)
    return ProcessPoolEngine(jobs=jobs, progress=progress)
