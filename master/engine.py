"""Many runs on Dask distributed (the engine under parameter sweeps and coupling-error studies).

`Engine(scheduler=None, workers=None)` starts a `distributed.LocalCluster` of worker
processes (one thread each, `workers` of them, default: the CPUs), or connects to the
scheduler at `scheduler` ("tcp://host:8786"), or, with `workers=0`, runs everything
serially in this process (the same task functions, for comparison and debugging).

Workers need the package installed, not the client's files: `ship(sc)` sends the FMUs of a
scenario once to every worker (`Client.scatter(..., broadcast=True)`, the bytes of each
.fmu), and `materialize` writes them into the worker's local folder where the task opens
them. `map` keeps at most a bounded number of tasks in flight and releases each future as
soon as its result is handed over, so the client's memory does not grow with the number of
runs. Plug-in modules go to the workers with `Client.upload_file` (`upload`).
`distributed` is imported only where a cluster is used: a serial engine does not pay for
its slow import.
"""
from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: Tasks in flight per worker thread: enough to keep every worker busy while the client
#: collects a result, few enough that thousands of runs never sit in the client at once.
IN_FLIGHT_PER_THREAD = 2


@dataclass
class Shipped:
    """A scenario whose FMUs travel as bytes: `scenario` names each FMU by the SHA-256 in `fmus`."""

    scenario: object
    fmus: dict       # sha256 hex -> bytes of the .fmu


def pack(sc) -> Shipped:
    """The scenario `sc` with its FMU files read into memory, each named by its content's hash."""
    fmus, instances = {}, {}
    for name, inst in sc.instances.items():
        blob = Path(inst.fmu).read_bytes()
        digest = hashlib.sha256(blob).hexdigest()
        fmus[digest] = blob
        instances[name] = dataclasses.replace(inst, fmu=Path(digest + ".fmu"))
    return Shipped(dataclasses.replace(sc, instances=instances), fmus)


def _local_folder() -> Path:
    """Where this process keeps shipped FMUs: the Dask worker's own folder, else a temporary one."""
    try:
        from distributed import get_worker

        return Path(get_worker().local_directory) / "bridgelift-fmus"
    except (ImportError, ValueError):  # not inside a Dask worker
        return Path(tempfile.gettempdir()) / f"bridgelift-fmus-{os.getuid()}"


def materialize(shipped: Shipped):
    """The shipped scenario with its FMUs written (once per process and content) into a local folder."""
    folder = _local_folder()
    folder.mkdir(parents=True, exist_ok=True)
    for digest, blob in shipped.fmus.items():
        path = folder / f"{digest}.fmu"
        if not path.is_file():
            # Written aside and renamed, so that a concurrent task never opens half a file.
            partial = folder / f"{digest}.{os.getpid()}.part"
            partial.write_bytes(blob)
            partial.replace(path)
    sc = shipped.scenario
    instances = {name: dataclasses.replace(inst, fmu=folder / inst.fmu.name) for name, inst in sc.instances.items()}
    return dataclasses.replace(sc, instances=instances)


def _children() -> set:
    """The processes this process started with multiprocessing that are alive (any thread's)."""
    import multiprocessing

    while True:
        try:
            return set(multiprocessing.active_children())
        except RuntimeError:  # another thread started one meanwhile ("set changed size")
            continue


#: How often [s] `Engine.map` checks its `stop` while no task is finished.
POLL = 0.02

#: How long [s] a scheduler given by address may take to answer.
CONNECT_TIMEOUT = 30

#: Dask keeps its latest transitions and events in logs of 10000 and 1000 entries by default,
#: a few kB a task: about 20 MB of a client's memory (a local cluster's scheduler runs in the
#: client's process) by the 2000th run. `start` shortens them to these lengths for the whole
#: process (a `dask.config.set` context would be undone under Dask's own threads, which read
#: the configuration as they go), which keeps that under 2 MB.
LOG_LENGTHS = {"distributed.admin.log-length": 100, "distributed.admin.low-level-log-length": 100}


#: How long [s] closing a client whose scheduler is lost may wait for it.
CLOSE_TIMEOUT = 5


class EngineError(RuntimeError):
    """The engine could not start: no scheduler at the address, or a malformed address."""


class SchedulerLost(RuntimeError):
    """The client lost its connection to the scheduler at `address` while tasks ran: Dask
    cancelled the tasks in flight (they did not fail, they did not run to the end)."""

    def __init__(self, address: str, message: str | None = None):
        self.address = address
        super().__init__(message or f"lost the connection to the Dask scheduler at {address}")


class Engine:
    """Runs tasks on Dask (a LocalCluster, or the cluster at `scheduler`) or, with workers=0, serially here."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        if workers is not None and workers < 0:
            raise ValueError(f"workers: expected 0 (serial) or more, got {workers}")
        self.scheduler, self.workers = scheduler, workers
        self.client = self.cluster = None
        self.lost = False

    @property
    def serial(self) -> bool:
        """True when the tasks run in this process, one after the other."""
        return self.scheduler is None and self.workers == 0

    def __enter__(self) -> Engine:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> Engine:
        """Start the local cluster or connect to the scheduler (nothing when serial); returns self."""
        if self.serial:
            return self
        import dask
        from distributed import Client, LocalCluster

        dask.config.set({key: min(length, dask.config.get(key)) for key, length in LOG_LENGTHS.items()})
        if self.scheduler is None:
            # Ctrl-C at a terminal reaches the whole process group: the worker processes start
            # with SIGINT ignored (a disposition a new process inherits), so that this process
            # alone stops the sweep, keeps its rows and shuts them down. It is ignored here
            # only until every worker process exists (not while they start up): a SIGINT to
            # this process meanwhile is lost, so that window is kept to the spawning itself.
            n = self.workers or os.cpu_count() or 1
            self.cluster = LocalCluster(n_workers=0, threads_per_worker=1, processes=True, dashboard_address=None,
                                        silence_logs=logging.ERROR)
            before = _children()
            handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                self.cluster.scale(n)
                deadline = time.monotonic() + CONNECT_TIMEOUT
                while len(_children() - before) < n and time.monotonic() < deadline:
                    time.sleep(0.005)
            finally:
                signal.signal(signal.SIGINT, handler)
            self.client = Client(self.cluster)
            self.client.wait_for_workers(n, timeout=CONNECT_TIMEOUT)
        else:
            try:
                self.client = Client(self.scheduler, timeout=f"{CONNECT_TIMEOUT}s")
            except (OSError, ValueError) as err:  # unreachable, or not an address
                raise EngineError(f"--scheduler {self.scheduler}: no Dask scheduler to connect to: {err}") from None
        return self

    def close(self) -> None:
        """Disconnect, and shut the local cluster down (idempotent; bounded when the scheduler is lost)."""
        if self.client is not None and self.lost:
            # The client is still trying to reconnect (for CONNECT_TIMEOUT): closing it cancels
            # that, which Dask logs with a traceback; SchedulerLost has said what happened.
            loggers = [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
                       if name == "distributed" or name.startswith("distributed.")]
            levels = [logger.level for logger in loggers]
            for logger in loggers:
                logger.setLevel(logging.CRITICAL)
            try:
                self.client.close(timeout=CLOSE_TIMEOUT)
            except Exception:  # noqa: BLE001 - already gone: nothing left to release
                pass
            finally:
                for logger, level in zip(loggers, levels):
                    logger.setLevel(level)
        elif self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None

    def describe(self) -> str:
        """Where the tasks run, for the terminal and the summary files."""
        if self.serial:
            return "serially in this process"
        threads = sum(self.client.nthreads().values())
        where = self.scheduler or "a local cluster"
        return f"on {threads} worker thread{'s' if threads != 1 else ''} of {where}"

    def threads(self) -> int:
        """Worker threads available now (1 when serial)."""
        return 1 if self.serial else max(1, sum(self.client.nthreads().values()))

    def share(self, value):
        """`value` made available to every task: sent once to every worker (a future), or itself when serial."""
        if self.serial:
            return value
        return self.client.scatter(value, broadcast=True, hash=False)

    def upload(self, path: str | Path) -> None:
        """Make the Python module file `path` importable in the tasks (Client.upload_file on Dask)."""
        path = Path(path)
        if self.serial:
            if str(path.parent.resolve()) not in sys.path:
                sys.path.insert(0, str(path.parent.resolve()))
            return
        self.client.upload_file(str(path))

    def map(self, function, shared, jobs, stop=None):
        """Yield (index, result or exception) of `function(shared, job)` for every job (an iterable,
        taken as tasks are submitted), as they finish.

        At most IN_FLIGHT_PER_THREAD tasks per worker thread are submitted at a time; a task
        whose worker died yields the exception instead of a result. A lost scheduler (the
        client no longer connected, or a task cancelled that this map did not cancel) raises
        SchedulerLost: the tasks in flight did not run, they did not fail. Closing the generator
        (Ctrl-C in the caller) cancels the tasks still queued; so does `stop()` becoming true
        (checked between jobs, and every POLL seconds while waiting), which ends the generator.
        """
        stop = stop or (lambda: False)
        if self.serial:
            for index, job in enumerate(jobs):
                if stop():
                    return
                try:
                    yield index, function(shared, job)
                except Exception as err:  # as a dead worker is reported on Dask
                    yield index, err
            return
        from distributed import as_completed

        pending = iter(enumerate(jobs))
        running = {}
        window = IN_FLIGHT_PER_THREAD * self.threads()
        completed = as_completed(loop=self.client.loop)

        def submit():
            for index, job in pending:
                future = self.client.submit(function, shared, job, pure=False)
                running[future.key] = index
                completed.add(future)
                return

        for _ in range(window):
            submit()
        try:
            while not completed.is_empty() and not stop():
                if self.client.status != "running":  # reconnecting: the tasks in flight are gone
                    self._lose()
                if not completed.has_ready():
                    time.sleep(POLL)  # not blocked in next(): a deferred signal is seen
                    continue
                future = next(completed)
                if future.status == "cancelled":  # not by this map: by the loss of the scheduler
                    self._lose()
                index = running.pop(future.key)
                try:
                    outcome = future.result()
                except Exception as err:  # KilledWorker and the like: the run, not the sweep, failed
                    outcome = err
                future.release()
                del future
                submit()
                yield index, outcome
        finally:
            if running and not self.lost:
                self.client.cancel(list(completed.futures))

    def _lose(self):
        """Note that the scheduler is lost and raise SchedulerLost."""
        self.lost = True
        raise SchedulerLost(self.scheduler or self.cluster.scheduler_address)
