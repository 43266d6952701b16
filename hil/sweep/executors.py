"""Running a sweep's points: the simulator engines, the chunks, and where the chunks run.

An **engine** runs a list of configs and gives, per point in order, what ``hil simulate
--json`` reports plus ``failed`` (the reason, or ``None``) and ``ticks`` (reached):
``simulate_batch(cfgs, windows)``. ``batch`` is ``hil.batch`` (the points of one
``batch_key`` evaluated together as arrays) where it is installed; ``scalar`` runs
``hil.simulate.simulate`` once per point. Both give the same rows, to the last bit
(tests/test_sweep.py).

Points are grouped by the batch simulator's ``batch_key`` and cut into **chunks**
(:func:`plan`); a chunk is one task.
:class:`LocalPool` runs the tasks in worker processes on this machine (or in this process with
one job); :class:`DaskCluster` submits them to a running ``distributed`` scheduler. Either
yields each chunk's results as it finishes, in any order.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import math
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from hil.config import Config
from hil.errors import RunError, UsageError

__all__ = ["Engine", "engine", "engine_names", "scalar_simulate_batch", "scalar_batch_key",
           "run_chunk", "Task", "plan", "BATCH_MIN", "BATCH_MAX", "SCALAR_MAX", "LocalPool",
           "DaskCluster", "available_cpus"]


def scalar_simulate_batch(cfgs: Sequence[Config],
                          windows: Sequence[tuple[float, float]] = ()) -> list[dict]:
    """Per point, in order: ``hil simulate --json``'s report (``RunMetrics.report``: overall
    and per-window metrics), with ``failed`` (the reason, or ``None``) and ``ticks`` (reached).

    One ``hil.simulate.simulate`` per point, in bounded memory, exactly as ``hil simulate``
    runs it; a run that fails (diverged, a limit, the monitor) is a result with its reason.
    """
    from hil.report import RunMetrics
    from hil.simulate import simulate

    out = []
    for cfg in cfgs:
        metrics = RunMetrics(cfg["scenario.rate_hz"], list(windows), cfg["plant.input_limit_v"])
        failed = None
        try:
            simulate(cfg, metrics=metrics)
        except RunError as exc:
            failed = str(exc)
        except (ArithmeticError, ValueError) as exc:  # the state overflowed before the check
            failed = f"diverged: {type(exc).__name__}: {exc}"
        rep = metrics.report(cfg.name)
        rep["failed"] = failed
        rep["ticks"] = metrics.ticks
        out.append(rep)
    return out


def scalar_batch_key(cfg: Config) -> tuple:
    """One point at a time: any points may share a chunk."""
    return ()


@dataclass(frozen=True)
class Engine:
    """A simulator of many points.

    Parameters
    ----------
    name : str
        ``scalar`` or ``batch``.
    simulate_batch : callable
        ``(cfgs, windows) -> list of dict`` (see the module's docstring).
    batch_key : callable
        ``cfg -> tuple``: points of equal keys may run in one call.
    """

    name: str
    simulate_batch: Callable[..., list[dict]]
    batch_key: Callable[[Config], tuple]


def engine_names() -> list[str]:
    """The engines this installation has (``batch`` where ``hil.batch`` imports)."""
    try:
        importlib.import_module("hil.batch")
    except ImportError:
        return ["scalar"]
    return ["batch", "scalar"]


def engine(name: str | None = None) -> Engine:
    """The engine named ``name``; ``None``: ``batch`` where it is installed, else ``scalar``.

    Raises
    ------
    UsageError
        ``batch`` asked for where ``hil.batch`` is missing, or an unknown name.
    """
    if name is None:
        name = engine_names()[0]
    if name == "scalar":
        return Engine("scalar", scalar_simulate_batch, scalar_batch_key)
    if name == "batch":
        try:
            batch = importlib.import_module("hil.batch")
        except ImportError:
            raise UsageError("--engine batch: the batch simulator (hil.batch) is not in this "
                             "installation; use --engine scalar") from None
        # exact_metrics: each report is hil simulate's to the last bit (the sums folded in
        # its blocks), so a row and its re-run command agree exactly whichever engine ran it.
        return Engine("batch", functools.partial(batch.simulate_batch, exact_metrics=True),
                      batch.batch_key)
    raise UsageError(f"--engine {name}: expected one of {', '.join(engine_names())}")


def run_chunk(engine_name: str, cfgs: Sequence[Config],
              windows: Sequence[tuple[float, float]]) -> list[dict]:
    """One task: ``cfgs`` through engine ``engine_name`` (what a worker process runs)."""
    results = engine(engine_name).simulate_batch(list(cfgs), list(windows))
    if len(results) != len(cfgs):
        raise RunError(f"the {engine_name} simulator gave {len(results)} results for "
                       f"{len(cfgs)} points")
    return results


BATCH_MIN = 10
"""Fewest points a chunk hands the batch simulator when the engine is chosen for the sweep
(``--engine auto``): below, one point at a time is cheaper. Measured on paper_sim1 (60 s, CPU
time, docs/sweeps.md): a batch costs about 16 s a chunk (numpy's cost per call, paid every
tick whatever the batch's size) plus 0.05 s a point; the scalar loop 1.75 s a point; they
cross near 10 points."""

BATCH_MAX = 1000
"""Most points of one batch chunk by default: at 1000 the fixed cost is paid off (0.063 s a
point), and the process holds about 160 MiB (the exact metrics' blocks, 116 MiB of it)."""

SCALAR_MAX = 4
"""Most points of one scalar chunk by default: each costs the same, small chunks balance."""


@dataclass(frozen=True)
class Task:
    """One chunk: the engine that runs it and its points (indices into the configs)."""

    engine: str
    points: list[int]


def plan(cfgs: Sequence[Config], indices: Sequence[int], workers: int,
         choice: str = "auto", chunk: int | None = None) -> list[Task]:
    """The tasks that run ``indices`` (into ``cfgs``) on ``workers`` workers.

    Parameters
    ----------
    cfgs : sequence of Config
        Every point's config.
    indices : sequence of int
        The points to run.
    workers : int
        Workers that will run the tasks (sizes the chunks).
    choice : str
        ``auto``: the batch simulator where installed, for every chunk of at least
        :data:`BATCH_MIN` points, one point at a time for smaller ones (the rows are the
        same); ``batch`` or ``scalar``: that engine for every chunk.
    chunk : int, optional
        Points per chunk; by default the batch's chunks split each group evenly over the
        workers (one round: its cost per chunk is mostly fixed), at most :data:`BATCH_MAX`,
        and the scalar's are about four per worker, at most :data:`SCALAR_MAX`.

    Returns
    -------
    list of Task
        Grouped by the batch simulator's ``batch_key`` (groups in order of first
        appearance, points in their order).
    """
    workers = max(1, workers)
    has_batch = "batch" in engine_names()
    if choice == "batch" and not has_batch:
        engine("batch")  # raises the UsageError that says so
    if choice == "scalar" or not has_batch:
        return _cut("scalar", list(indices), chunk or _scalar_size(len(indices), workers))
    batch = importlib.import_module("hil.batch")
    groups: dict[tuple, list[int]] = {}
    for i in indices:
        groups.setdefault(batch.batch_key(cfgs[i]), []).append(i)
    tasks: list[Task] = []
    for members in groups.values():
        size = chunk or min(BATCH_MAX, math.ceil(len(members) / workers))
        if not batch.supports(cfgs[members[0]]):
            if choice == "batch":
                raise UsageError(f"--engine batch: controller.kind "
                                 f"{cfgs[members[0]]['controller.kind']} has no batch engine "
                                 f"(it runs {', '.join(batch.BATCH_KINDS)}); use --engine auto "
                                 "or scalar")
            tasks += _cut("scalar", members, chunk or _scalar_size(len(members), workers))
        elif choice == "auto" and size < BATCH_MIN:
            tasks += _cut("scalar", members, chunk or _scalar_size(len(members), workers))
        else:
            tasks += _cut("batch", members, size)
    return tasks


def _scalar_size(points: int, workers: int) -> int:
    return max(1, min(SCALAR_MAX, math.ceil(points / (4 * workers))))


def _cut(name: str, members: list[int], size: int) -> list[Task]:
    return [Task(name, members[j:j + size]) for j in range(0, len(members), size)]


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _worker_init() -> None:
    """A pool worker leaves Ctrl-C to the sweep (which stops the pool) and ends with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(Exception):
        from hil.runtime.rt import exit_with_parent

        exit_with_parent(os.getppid(), signal.SIGTERM)


Done = tuple[list[int], list[dict]]
"""A finished chunk: its point indices and their results, in the same order."""


class LocalPool:
    """Chunks on this machine: ``jobs`` worker processes (spawned, one chunk at a time
    each), or this process alone with ``jobs == 1``.

    Parameters
    ----------
    jobs : int
        Worker processes, at least 1.
    """

    def __init__(self, jobs: int):
        if jobs < 1:
            raise UsageError(f"--jobs {jobs}: expected at least 1")
        self.jobs = jobs
        self.workers = jobs
        self._pool = None

    def describe(self) -> str:
        """What runs the chunks, for the progress line."""
        return "this process" if self.jobs == 1 else f"{self.jobs} local worker processes"

    def run(self, cfgs: Sequence[Config], tasks: Sequence[Task],
            windows: Sequence[tuple[float, float]]) -> Iterator[Done]:
        """Yield each task's ``(indices, results)`` as it finishes."""
        if self.jobs == 1 or len(tasks) <= 1:
            for t in tasks:
                yield t.points, run_chunk(t.engine, [cfgs[i] for i in t.points], windows)
            return
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        self._pool = ProcessPoolExecutor(min(self.jobs, len(tasks)),
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_worker_init)
        try:
            pending = {self._pool.submit(run_chunk, t.engine, [cfgs[i] for i in t.points],
                                         list(windows)): t.points for t in tasks}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    points = pending.pop(fut)
                    yield points, _result(fut)
        finally:
            self.close()

    def close(self) -> None:
        """Stop the workers now (an interrupted sweep does not wait for running chunks)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        # The executor has no terminate(): its workers are ended by their process ids.
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            with contextlib.suppress(Exception):
                p.terminate()
        for p in processes:
            with contextlib.suppress(Exception):
                p.join(5)


def _result(fut) -> list[dict]:
    from concurrent.futures.process import BrokenProcessPool

    try:
        return fut.result()
    except BrokenProcessPool:
        raise RunError("a worker process died (out of memory? killed?); the finished points "
                       "are in the results file, rerun to resume") from None


class DaskCluster:
    """Chunks on a running Dask ``distributed`` scheduler's workers.

    Parameters
    ----------
    address : str
        The scheduler, ``tcp://HOST:8786``.
    timeout_s : float
        How long to try to connect (s).

    Raises
    ------
    UsageError
        ``distributed`` missing, or no scheduler at ``address``.
    """

    def __init__(self, address: str, timeout_s: float = 10.0):
        try:
            from distributed import Client
        except ImportError:
            raise UsageError("--dask needs the distributed package: pip install "
                             "'trms-hil[cluster]'") from None
        try:
            self.client = Client(address, timeout=timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(f"--dask {address}: cannot reach a scheduler there ({exc})") \
                from None
        self.address = address
        self._futures: list = []
        self._description: str | None = None

    @property
    def workers(self) -> int:
        """Workers the scheduler has now (at least 1, for the chunk size)."""
        info = self.client.scheduler_info()
        return max(1, len(info.get("workers", {})))

    def describe(self) -> str:
        """What runs the chunks, for the progress line (as it was at the first call: the
        summary asks after the client has closed)."""
        if self._description is None:
            self._description = f"the Dask scheduler at {self.address} ({self.workers} workers)"
        return self._description

    def run(self, cfgs: Sequence[Config], tasks: Sequence[Task],
            windows: Sequence[tuple[float, float]]) -> Iterator[Done]:
        """Submit every task and yield each one's ``(indices, results)`` as it finishes."""
        from distributed import as_completed

        index = {}
        for t in tasks:
            fut = self.client.submit(run_chunk, t.engine, [cfgs[i] for i in t.points],
                                     list(windows), pure=False)
            index[fut.key] = t.points
            self._futures.append(fut)
        try:
            for fut in as_completed(self._futures):
                try:
                    res = fut.result()
                except Exception as exc:  # a worker lost, or the task raised there
                    raise RunError(f"a chunk failed on the cluster: {type(exc).__name__}: "
                                   f"{exc}; the finished points are in the results file, "
                                   "rerun to resume") from None
                yield index[fut.key], res
        finally:
            self.close()

    def close(self) -> None:
        """Cancel what has not run and disconnect (the scheduler and workers keep running)."""
        futures, self._futures = self._futures, []
        with contextlib.suppress(Exception):
            if futures:
                self.client.cancel(futures)
        with contextlib.suppress(Exception):
            self.client.close()
