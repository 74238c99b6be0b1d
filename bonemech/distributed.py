"""Run batches of work in-process, on a local Dask cluster or on any Dask cluster, the same way.

The layer studies and batch jobs share (the Monte Carlo study, batch static optimization):

- :func:`parse_scheduler` checks a scheduler argument before anything starts;
- :func:`open_executor` opens it as an :class:`Executor` (a context manager):
  ``None`` / ``"none"`` / ``"serial"`` run in this process, in submission order;
  ``"local"`` (the default) starts a Dask ``LocalCluster`` of worker processes (one per core,
  one thread each) and closes it afterwards; ``"tcp://HOST:PORT"`` connects to a running
  scheduler (``dask scheduler`` + ``dask worker``) and fails within ``timeout`` seconds with a
  :class:`bonemech.errors.SchedulerError` when it cannot; a ``distributed.Client`` is used as
  given and left open;
- :class:`FilePayload` ships a file (a model, a setup) to workers as bytes; on a worker,
  :meth:`FilePayload.path` writes it once into a per-process folder and :func:`worker_cache`
  keeps what is built from it (a compiled model, a task) for every later task in that process;
- :func:`run_batches` submits ``fn(*args)`` per task with a bounded number in flight, hands each
  result to a callback as soon as it finishes (stream it to disk there), stops submitting when
  the callback says so, and on Ctrl-C cancels what is still running and returns (the finished
  results were already handed over);
- :class:`BatchProgress` is a rich progress bar for such runs.

Workers receive plain data only (bytes, arrays, dataclasses of them): functions are sent by
reference, so bonemech must be importable on every worker of a remote cluster.

Example::

    from bonemech.distributed import FilePayload, open_executor, run_batches, worker_cache

    def job(payload, trial):
        model = worker_cache(("model", payload.digest), lambda: read_osim(payload.path()))
        return analyse(model, trial)

    with open_executor("local") as ex:
        model = ex.share(FilePayload.from_path("model.osim"))
        run_batches(ex, job, ((t.name, (model, t)) for t in trials),
                    on_result=lambda key, value: write(key, value))
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import tempfile
import threading
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from bonemech.errors import SchedulerError

__all__ = ["SchedulerSpec", "parse_scheduler", "Executor", "open_executor", "FilePayload", "worker_cache",
           "clear_worker_cache", "run_batches", "RunSummary", "BatchProgress", "default_workers", "FAST_MALLOC_ENV",
           "LOCAL_CLUSTER_CONFIG", "BASE_PRELOAD", "start_local_workers"]

_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+(:\d+)?/?$")
_HOSTPORT = re.compile(r"^[A-Za-z0-9_.\-\[\]:]+:\d+$")
_SERIAL = ("none", "serial", "")
_LOCAL = ("local", "auto")


def default_workers() -> int:
    """Worker processes of the default local cluster: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover (not Linux)
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class SchedulerSpec:
    """A checked scheduler argument: ``kind`` is "serial", "local", "address" or "client"."""

    kind: str
    address: str = ""
    client: Any = None

    def describe(self) -> str:
        return {"serial": "in-process (no Dask)", "local": "a local Dask cluster",
                "address": f"the Dask scheduler at {self.address}", "client": "the given Dask client"}[self.kind]


def parse_scheduler(scheduler=None) -> SchedulerSpec:
    """Check a scheduler argument without connecting (see the module docstring).

    Raises
    ------
    SchedulerError
        For anything that is not None, "none"/"serial", "local"/"auto", a ``scheme://host:port``
        or ``host:port`` address, or a ``distributed.Client``.
    """
    if scheduler is None:
        return SchedulerSpec("serial")
    if isinstance(scheduler, str):
        s = scheduler.strip()
        if s.lower() in _SERIAL:
            return SchedulerSpec("serial")
        if s.lower() in _LOCAL:
            return SchedulerSpec("local")
        if _ADDRESS.match(s):
            return SchedulerSpec("address", s)
        if _HOSTPORT.match(s):
            return SchedulerSpec("address", "tcp://" + s)
        raise SchedulerError(
            f"scheduler {scheduler!r}: expected 'none' (in-process), 'local' (a Dask LocalCluster on this "
            f"machine) or a scheduler address such as tcp://HOST:8786")
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover
        Client = ()
    if Client and isinstance(scheduler, Client):
        return SchedulerSpec("client", client=scheduler)
    raise SchedulerError(f"scheduler: expected a string, None or a distributed.Client, found "
                         f"{type(scheduler).__name__}")


def _need_dask():
    try:
        import distributed  # noqa: F401
    except ImportError:  # pragma: no cover
        raise SchedulerError("Dask is not installed: pip install 'dask[distributed]', or run with "
                             "scheduler 'none'") from None


# ------------------------------------------------------------------------------ payloads
@dataclass(frozen=True)
class FilePayload:
    """A file's bytes, shipped to workers instead of a path or a live object.

    ``name`` is the file's base name, ``digest`` the SHA-256 of ``data`` (a cache key that does
    not depend on where the file lives).
    """

    name: str
    data: bytes = field(repr=False)
    digest: str

    @classmethod
    def from_path(cls, path: str | Path) -> "FilePayload":
        from bonemech.errors import DataError

        p = Path(path)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise DataError(f"{p}: cannot read file: {exc}") from None
        return cls(p.name, data, hashlib.sha256(data).hexdigest())

    def path(self) -> Path:
        """The file on this machine: written once per process into a private temporary folder."""
        key = ("file", self.digest, self.name)
        return worker_cache(key, self._write)

    def _write(self) -> Path:
        folder = Path(tempfile.mkdtemp(prefix=f"bonemech-{self.digest[:12]}-"))
        p = folder / self.name
        p.write_bytes(self.data)
        return p


_CACHE: dict = {}
_CACHE_LOCK = threading.Lock()


def worker_cache(key, factory: Callable[[], Any]):
    """The object cached under ``key`` in this process, built by ``factory()`` the first time.

    Keys must identify the inputs completely (e.g. a payload's digest and the settings), since
    the cache lives as long as the worker process and serves every later task there.
    """
    with _CACHE_LOCK:
        if key in _CACHE:
            return _CACHE[key]
    value = factory()
    with _CACHE_LOCK:
        return _CACHE.setdefault(key, value)


def clear_worker_cache() -> None:
    """Empty this process's cache (tests; long-lived workers switching studies)."""
    with _CACHE_LOCK:
        _CACHE.clear()


# ------------------------------------------------------------------------------ executors
class _Deferred:
    """A serial 'future': the call runs when the completion queue reaches it."""

    __slots__ = ("fn", "args", "kwargs", "done", "value", "error", "cancelled")

    def __init__(self, fn, args, kwargs):
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.done, self.value, self.error, self.cancelled = False, None, None, False

    def run(self):
        if not self.done and not self.cancelled:
            try:
                self.value = self.fn(*self.args, **self.kwargs)
            except Exception as exc:  # handed to result()
                self.error = exc
            self.done = True


class _SerialCompletion:
    def __init__(self, futures):
        self.queue = deque(futures)

    def add(self, fut):
        self.queue.append(fut)

    def __iter__(self):
        return self

    def __next__(self):
        while self.queue:
            fut = self.queue.popleft()
            if fut.cancelled:
                continue
            fut.run()
            return fut
        raise StopIteration


class Executor:
    """Where tasks run (see :func:`open_executor`).

    Attributes
    ----------
    kind : str
        "serial", "local", "address" or "client".
    n_workers : int
        Worker processes (1 for serial; for a remote cluster, the workers connected at opening).
    client : distributed.Client or None
    """

    def __init__(self, kind: str, client=None, n_workers: int = 1, description: str = ""):
        self.kind, self.client, self.n_workers = kind, client, int(max(1, n_workers))
        self.description = description or kind

    # sharing and submitting
    def share(self, obj):
        """A handle to pass as a task argument: the object itself in-process, else a Dask future of
        the object sent once to every worker (``scatter(broadcast=True)``)."""
        if self.client is None:
            return obj
        return self.client.scatter(obj, broadcast=True, hash=False)

    def submit(self, fn, *args, key: str | None = None, **kwargs):
        if self.client is None:
            return _Deferred(fn, args, kwargs)
        return self.client.submit(fn, *args, key=key, pure=False, **kwargs)

    def completion(self, futures=()):
        """An iterator over futures as they finish, that takes more with ``.add(future)``."""
        if self.client is None:
            return _SerialCompletion(futures)
        from distributed import as_completed

        return as_completed(list(futures), loop=self.client.loop, raise_errors=False)

    def result(self, fut):
        """The task's value; re-raises the exception the task raised."""
        if self.client is None:
            if fut.error is not None:
                raise fut.error
            return fut.value
        return fut.result()

    def cancel(self, futures) -> None:
        futures = [f for f in futures if f is not None]
        if not futures:
            return
        if self.client is None:
            for f in futures:
                f.cancelled = True
            return
        try:
            self.client.cancel(futures)
        except Exception:  # the cluster may be going down already
            pass

    def __repr__(self) -> str:
        return f"Executor({self.description}, {self.n_workers} worker(s))"


#: glibc settings of the local cluster's worker processes (see :func:`open_executor`).
FAST_MALLOC_ENV = {"MALLOC_TRIM_THRESHOLD_": str(256 * 2**20), "MALLOC_MMAP_THRESHOLD_": str(32 * 2**20)}

#: Dask settings of the local cluster (client, scheduler, nannies and workers; see :func:`open_executor`).
#: Dask's defaults suit a dashboard-watched cluster of many cores; on a workstation the periodic
#: callbacks take CPU from the tasks: idle, the client process (scheduler and nannies) used 7.5 % of a
#: core and each worker 5 % with the defaults, 1.5 % and 0.6 % with these (2-core machine, 2 workers).
LOCAL_CLUSTER_CONFIG = {
    # the statistical profiler samples the task thread's stack every 10 ms (for the dashboard,
    # which a local cluster here does not start)
    "distributed.worker.profile.enabled": False,
    # event-loop health tick (default 20 ms), the nanny's memory check of its worker (100 ms),
    # the CPU/memory monitor (500 ms) and work stealing (100 ms)
    "distributed.admin.tick.interval": "500ms",
    "distributed.worker.memory.monitor-interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.scheduler.work-stealing-interval": "500ms",
}

#: Modules every local worker process starts with (see :func:`start_local_workers`).
BASE_PRELOAD = ("distributed", "numpy", "pandas", "bonemech.distributed")

_FORKSERVER_LOCK = threading.Lock()
_FORKSERVER: dict = {}  # "preload": the modules the running fork server imported


@contextmanager
def _environ(values: dict[str, str | None]):
    """Set (a value) or unset (``None``) environment variables for the block, then restore them.

    Parameters
    ----------
    values : dict of str to str or None
        Variable name to the value it has inside the block; ``None`` removes the variable there.
    """
    saved = {k: os.environ.get(k) for k in values}
    try:
        for k, v in values.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _worker_environ(fast_malloc: bool) -> dict[str, str]:
    """The environment variables Dask's nanny sets before it starts a worker process, with ours."""
    import dask

    # Dask's defaults (distributed.yaml), which its config holds only once distributed is imported,
    # under what the user's Dask config sets
    env = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    user = dask.config.get("distributed.nanny.pre-spawn-environ", default=None) or {}
    env.update({k: str(v) for k, v in user.items() if v is not None})
    env.setdefault("PYTHONHASHSEED", "6640")  # what the nanny gives its workers (consistent hashing)
    if fast_malloc:
        env.update(FAST_MALLOC_ENV)
    return env


def start_local_workers(preload: Iterable[str] = ()) -> bool:
    """Start (once per process) the fork server the local cluster's worker processes come from.

    Dask's nanny starts each worker with ``spawn``: a fresh interpreter that imports Dask, numpy and
    bonemech again (with no ``.pyc`` files, it compiles bonemech's sources again), then exits through
    a full interpreter shutdown. With a ``forkserver``, one server process imports
    :data:`BASE_PRELOAD` and ``preload`` once, in the background while this process reads the trials
    and starts the scheduler, and every worker is a fork of it, with those modules already
    imported; it exits at once when the cluster closes. The server starts with the environment the
    nanny would give a worker (BLAS threads 1, :data:`FAST_MALLOC_ENV`) and lives as long as this
    process; a later call with other modules does not restart it (the tasks import what is missing).
    Workers therefore start with the environment variables, working directory and ``sys.path`` this
    process had when the server started: give tasks absolute paths.

    Returns False, doing nothing, where there is no fork server (Windows) or when Dask's
    ``distributed.worker.multiprocessing-method`` was changed from its default ``spawn``.
    """
    import multiprocessing

    try:
        import dask
    except ImportError:  # pragma: no cover (open_executor says so)
        return False
    if "forkserver" not in multiprocessing.get_all_start_methods():  # pragma: no cover (Windows)
        return False
    if dask.config.get("distributed.worker.multiprocessing-method", "spawn") not in ("spawn", "forkserver"):
        return False
    from multiprocessing import forkserver

    with _FORKSERVER_LOCK:
        if "preload" not in _FORKSERVER:
            modules = list(dict.fromkeys([*BASE_PRELOAD, *preload]))
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(modules)
            with _environ(_worker_environ(True)):
                forkserver.ensure_running()  # returns at once; the server imports the modules meanwhile
            _FORKSERVER["preload"] = tuple(modules)
    return True


@contextmanager
def open_executor(scheduler="local", *, n_workers: int | None = None, timeout: float = 5.0,
                  memory_limit="auto", fast_malloc: bool = True, preload: Iterable[str] = ()) -> Iterator[Executor]:
    """Open a scheduler (see the module docstring) for the duration of a ``with`` block.

    Parameters
    ----------
    scheduler : None, str or distributed.Client
    n_workers : int, optional
        Worker processes of a local cluster (default :func:`default_workers`).
    timeout : float
        Seconds to wait for a scheduler address to answer.
    memory_limit : str or int
        Per-worker memory limit of a local cluster (Dask's ``memory_limit``).
    fast_malloc : bool
        Dask's nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536`` so that they give
        memory back to the system at once; glibc then serves every array above 128 kB with a
        fresh mmap, and vectorised numpy work on arrays of a few hundred kB spends most of its
        time in page faults (the Monte Carlo batch: 33 ms instead of 12 ms of CPU a sample, 1.6
        million page faults instead of 16 thousand per 500 samples). With ``fast_malloc`` the
        local cluster's workers get :data:`FAST_MALLOC_ENV` instead (freed memory is kept up to
        256 MiB). Workers of a remote cluster take what their ``dask worker`` was started with:
        export these variables there for the same speed. With ``fast_malloc`` the local workers
        are also forked from a server that has imported ``preload`` (see
        :func:`start_local_workers`); without it they are spawned as Dask does by default.
    preload : iterable of str
        Modules the tasks need, imported once for all local workers (:func:`start_local_workers`).

    The local cluster runs with :data:`LOCAL_CLUSTER_CONFIG` (fewer periodic callbacks, no profiler).

    Raises
    ------
    SchedulerError
        Bad argument, Dask missing, or the scheduler cannot be reached within ``timeout``.
    """
    spec = parse_scheduler(scheduler)
    if spec.kind == "serial":
        yield Executor("serial", None, 1, "in-process")
        return
    _need_dask()
    from distributed import Client

    if spec.kind == "client":
        c = spec.client
        yield Executor("client", c, len(c.scheduler_info().get("workers", {})) or 1, "the given Dask client")
        return
    if spec.kind == "address":
        try:
            client = Client(spec.address, timeout=f"{float(timeout)}s", set_as_default=False)
        except Exception as exc:
            raise SchedulerError(
                f"cannot reach the Dask scheduler at {spec.address} within {float(timeout):g} s "
                f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]}); start one with "
                f"'dask scheduler' and 'dask worker {spec.address}', or use --scheduler local or none") from None
        try:
            n = len(client.scheduler_info().get("workers", {}))
            yield Executor("address", client, n or 1, f"the Dask scheduler at {spec.address}")
        finally:
            client.close()
        return
    from distributed import LocalCluster

    n = int(n_workers) if n_workers else default_workers()
    if n < 1:
        raise SchedulerError(f"n_workers must be >= 1, found {n_workers!r}")
    import warnings

    import dask

    # the nanny takes these variables from os.environ before its config (and leaves them there),
    # so they are set in both for the start of the cluster and restored afterwards
    env = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in FAST_MALLOC_ENV.items()} if fast_malloc else {}
    env.update(LOCAL_CLUSTER_CONFIG)
    # workers forked from a server that was started with the fast-malloc environment
    if fast_malloc and start_local_workers(preload):
        env["distributed.worker.multiprocessing-method"] = "forkserver"
    os_env = {k: (v if fast_malloc else None) for k, v in FAST_MALLOC_ENV.items()}
    with _environ(os_env), warnings.catch_warnings(), dask.config.set(env):
        # another cluster on this machine holds the default HTTP port: Dask picks another one
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR, memory_limit=memory_limit)
    client = Client(cluster, set_as_default=False)
    try:
        yield Executor("local", client, n, f"a local Dask cluster of {n} worker process(es)")
    finally:
        try:
            client.close()
        finally:
            cluster.close()


# ------------------------------------------------------------------------------ running
@dataclass
class RunSummary:
    """What :func:`run_batches` did: keys finished (in completion order), failed (key -> error
    message), whether the callback stopped the run and whether it was interrupted (Ctrl-C)."""

    finished: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)
    stopped: bool = False
    interrupted: bool = False


def run_batches(executor: Executor, fn: Callable, tasks: Iterable[tuple[Any, tuple]], *,
                on_result: Callable[[Any, Any], bool | None], on_error: Callable[[Any, BaseException], bool] | None = None,
                window: int | None = None, key_prefix: str = "bonemech",
                on_submit: Callable[[Any], None] | None = None) -> RunSummary:
    """Run ``fn(*args)`` for every ``(key, args)`` of ``tasks``, at most ``window`` at a time.

    ``on_result(key, value)`` is called in this process as each task finishes (in completion
    order); returning False stops the run: nothing more is submitted and the tasks still running
    are cancelled. A task that raises goes to ``on_error(key, exc)`` (return True to go on); without
    ``on_error`` the exception propagates after the running tasks are cancelled. Ctrl-C
    (KeyboardInterrupt) cancels the running tasks and returns with ``interrupted=True``.
    ``window`` defaults to twice the number of workers. Tasks are taken from ``tasks`` lazily, in
    order, so a generator may decide what comes next. ``on_submit(key)``, if given, is called as
    each task is handed to the executor (with ``on_result``/``on_error`` it tells how many are in
    flight, for a progress display).
    """
    summary = RunSummary()
    it = iter(tasks)
    window = int(window) if window else max(2, 2 * executor.n_workers)
    pending: dict = {}
    counter = [0]

    def submit_next(queue) -> bool:
        try:
            key, args = next(it)
        except StopIteration:
            return False
        counter[0] += 1
        fut = executor.submit(fn, *args, key=f"{key_prefix}-{counter[0]}-{os.getpid()}-{id(summary)}")
        pending[fut] = key
        if on_submit is not None:
            on_submit(key)
        if queue is not None:
            queue.add(fut)
        return True

    try:
        while len(pending) < window and submit_next(None):
            pass
        queue = executor.completion(list(pending))
        for fut in queue:
            key = pending.pop(fut, None)
            if key is None:
                continue
            try:
                value = executor.result(fut)
            except Exception as exc:
                summary.failed[key] = f"{type(exc).__name__}: {exc}"
                if on_error is None:
                    executor.cancel(list(pending))
                    pending.clear()
                    raise
                if not on_error(key, exc):
                    summary.stopped = True
            else:
                summary.finished.append(key)
                if on_result(key, value) is False:
                    summary.stopped = True
            if summary.stopped:
                executor.cancel(list(pending))
                pending.clear()
                break
            while len(pending) < window and submit_next(queue):
                pass
            if not pending:
                break
    except KeyboardInterrupt:
        summary.interrupted = True
        executor.cancel(list(pending))
        pending.clear()
    return summary


class BatchProgress:
    """A rich progress bar for :func:`run_batches`: ``update(completed, text)`` after each result.

    Disabled (a no-op) when ``enabled`` is False. Use as a context manager.
    """

    def __init__(self, description: str, total: int, *, enabled: bool = True, unit: str = "samples"):
        self.enabled, self.total, self.description, self.unit = enabled, int(total), description, unit
        self._bar = None

    def __enter__(self):
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn(self.unit), TimeRemainingColumn(), TextColumn("{task.fields[text]}"),
                                 transient=False, refresh_per_second=2)  # rich's 10 Hz: CPU the workers need
            self._bar.start()
            self._task = self._bar.add_task(self.description, total=self.total, text="")
        return self

    def update(self, completed: int, text: str = "") -> None:
        if self._bar is not None:
            self._bar.update(self._task, completed=int(completed), text=text)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.stop()
        return False
