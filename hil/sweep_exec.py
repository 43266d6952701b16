"""Running a sweep's points: the simulator engines, the chunks, and where the chunks run.

An **engine** runs a list of configs and gives, per point in order, what ``hil simulate
--json`` reports plus ``failed`` (the reason, or ``None``) and ``ticks`` (reached):
``simulate_batch(cfgs, windows)``. ``batch`` is ``hil.batch`` (the points of one
``batch_key`` evaluated together as arrays) where it is installed; ``scalar`` runs
``hil.simulate.simulate`` once per point. Both give the same rows (tests/test_sweep.py).

Points are grouped by the engine's ``batch_key`` and cut into **chunks**; a chunk is one task.
:class:`LocalPool` runs the tasks in worker processes on this machine (or in this process with
one job); :class:`DaskCluster` submits them to a running ``distributed`` scheduler. Either
yields each chunk's results as it finishes, in any order.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from hil.config import Config
from hil.errors import RunError, UsageError

__all__ = ["Engine", "engine", "engine_names", "scalar_simulate_batch", "scalar_batch_key",
           "run_chunk", "make_chunks", "default_chunk", "LocalPool", "DaskCluster",
           "available_cpus"]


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
    max_chunk : int
        The most points a chunk holds by default: a batch simulator gains per point with
        the batch's size, the scalar one does not (small chunks balance the workers).
    """

    name: str
    simulate_batch: Callable[..., list[dict]]
    batch_key: Callable[[Config], tuple]
    max_chunk: int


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
        return Engine("scalar", scalar_simulate_batch, scalar_batch_key, 4)
    if name == "batch":
        try:
            batch = importlib.import_module("hil.batch")
        except ImportError:
            raise UsageError("--engine batch: the batch simulator (hil.batch) is not in this "
                             "installation; use --engine scalar") from None
        return Engine("batch", batch.simulate_batch, batch.batch_key, 256)
    raise UsageError(f"--engine {name}: expected one of {', '.join(engine_names())}")


def run_chunk(engine_name: str, cfgs: Sequence[Config],
              windows: Sequence[tuple[float, float]]) -> list[dict]:
    """One task: ``cfgs`` through engine ``engine_name`` (what a worker process runs)."""
    results = engine(engine_name).simulate_batch(list(cfgs), list(windows))
    if len(results) != len(cfgs):
        raise RunError(f"the {engine_name} simulator gave {len(results)} results for "
                       f"{len(cfgs)} points")
    return results


def default_chunk(points: int, workers: int, max_chunk: int) -> int:
    """Points per chunk: about four chunks per worker (so the last ones balance), at most
    ``max_chunk``, at least one."""
    return max(1, min(max_chunk, math.ceil(points / (4 * max(1, workers)))))


def make_chunks(cfgs: Sequence[Config], indices: Sequence[int], key: Callable[[Config], tuple],
                size: int) -> list[list[int]]:
    """``indices`` (into ``cfgs``) grouped by ``key`` (groups in order of first appearance,
    points in their order) and cut into chunks of at most ``size``."""
    groups: dict[tuple, list[int]] = {}
    for i in indices:
        groups.setdefault(key(cfgs[i]), []).append(i)
    out = []
    for members in groups.values():
        out += [members[j:j + size] for j in range(0, len(members), size)]
    return out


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

    def run(self, engine_name: str, cfgs: Sequence[Config], chunks: Sequence[list[int]],
            windows: Sequence[tuple[float, float]]) -> Iterator[Done]:
        """Yield each chunk's ``(indices, results)`` as it finishes."""
        if self.jobs == 1 or len(chunks) <= 1:
            for c in chunks:
                yield c, run_chunk(engine_name, [cfgs[i] for i in c], windows)
            return
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        self._pool = ProcessPoolExecutor(min(self.jobs, len(chunks)),
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_worker_init)
        try:
            pending = {self._pool.submit(run_chunk, engine_name, [cfgs[i] for i in c],
                                         list(windows)): c for c in chunks}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    c = pending.pop(fut)
                    yield c, _result(fut)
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

    def run(self, engine_name: str, cfgs: Sequence[Config], chunks: Sequence[list[int]],
            windows: Sequence[tuple[float, float]]) -> Iterator[Done]:
        """Submit every chunk and yield each one's ``(indices, results)`` as it finishes."""
        from distributed import as_completed

        index = {}
        for c in chunks:
            fut = self.client.submit(run_chunk, engine_name, [cfgs[i] for i in c],
                                     list(windows), pure=False)
            index[fut.key] = c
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
