"""What ``dry-run`` and ``run`` share: recording, signals, the console (warnings and the live
progress line, off the loop), the report."""

from __future__ import annotations

import math
import os
import queue
import secrets
import sys
import threading
import time
from collections.abc import Callable

from hil.commands.common import (
    live_changes_from_args,
    live_from_args,
    print_live,
    print_report,
    stop_signals,
    windows_from_args,
)
from hil.config import Config
from hil.errors import UsageError
from hil.runtime.backends import Backend
from hil.runtime.runner import Runner, clock_ns
from hil.tick_topics import TickLogger, open_run_recording

__all__ = ["execute"]

_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


class _Console(threading.Thread):
    """Everything a run writes to the terminal, from its own thread: the loop never waits on
    a slow terminal. Warnings and errors go to stderr as they happen (queued by the loop);
    on a terminal, a live line shows time, tracking error, lateness and errors four times a
    second from ``Runner.live``."""

    def __init__(self, cfg: Config, stream, live_line: bool, command: str):
        super().__init__(name="console", daemon=True)
        self.stream = stream
        self.Ts = cfg.sample_time_s
        self.duration = cfg["scenario.duration_s"]
        self.live_line = live_line
        self.command = command
        self.messages: queue.SimpleQueue = queue.SimpleQueue()
        self.runner: Runner | None = None
        self._finish = threading.Event()
        self._drawn = False

    def event(self, level: str, name: str, message: str) -> None:
        """``on_event`` of the run: never blocks (a queue put)."""
        if level == "warning":  # a run's failure is printed once, at its end
            self.messages.put(f"hil {self.command}: {level}: {message}")

    def run(self) -> None:
        while not self._finish.wait(0.25):
            self._drain()
            self._draw()
        self._drain()
        if self._drawn:
            self._draw()
            self.stream.write("\n")
            self.stream.flush()

    def _drain(self) -> None:
        while True:
            try:
                line = self.messages.get_nowait()
            except queue.Empty:
                return
            self.stream.write(("\r\033[K" if self._drawn else "") + line + "\n")
            self.stream.flush()

    def _draw(self) -> None:
        runner = self.runner
        if not self.live_line or runner is None or runner.phase != "running":
            return
        live, res = runner.live, runner.result
        k, e_yaw, e_pitch, late = live
        live[3] = 0.0  # the largest lateness since the last line
        self.stream.write(
            f"\r  t {k * self.Ts:6.2f}/{self.duration:g} s  err yaw {math.degrees(e_yaw):+7.3f}° "
            f"pitch {math.degrees(e_pitch):+7.3f}°  late {late:6.0f} µs"
            f"  missed {res.missed_ticks}  stale {res.stale_commands}  ")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        self._finish.set()
        self.join()


class _OpenInBackground:
    """A backend being opened in a thread, while this one opens the recording.

    An emulator child takes about 0.4 s to serve (its interpreter starts and imports), the
    recording's writer process about 0.2 s; side by side, a fast dry run starts that much
    sooner. Waiting for the child is a ``select``, so the two hardly share the GIL.
    ``open_backend`` finishes the opening (for a dry run, ``Opening.open`` of what
    :func:`hil.runtime.backends.begin_backend` began in the main thread).
    """

    def __init__(self, open_backend: Callable[[], Backend]):
        self._open = open_backend
        self._backend: Backend | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="open-backend", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._backend = self._open()
        except BaseException as exc:  # handed to the main thread by result()
            self._error = exc

    def result(self) -> Backend:
        """The open backend; raises what opening it raised."""
        self._thread.join()
        if self._error is not None:
            raise self._error
        assert self._backend is not None
        return self._backend

    def close(self) -> None:
        """Close the backend once it is open (for a run that ends before it starts)."""
        self._thread.join()
        if self._backend is not None:
            self._backend.close()


def execute(cfg: Config, url: str, open_backend: Callable[[], Backend], args,
            command: str) -> int:
    """Run ``cfg`` on the backend ``open_backend()`` opens (named ``url``), record it, print
    the report, return the exit code."""
    windows = windows_from_args(args)
    live = live_from_args(args)
    allow_changes = live_changes_from_args(args)
    if cfg["sensors.ideal"]:
        raise UsageError("sensors.ideal: true needs the true plant state, which only hil "
                         "simulate has; a device reports encoder and tacho counts")
    console = _Console(cfg, sys.stderr, sys.stderr.isatty() and not args.json, command)
    record = not args.no_record
    force = getattr(args, "force", False)
    # A file that exists (replaced with --force) is touched only once the backend is open:
    # a run that cannot start leaves it as it was. A new one opens while the backend does.
    replacing = record and args.output is not None and force and os.path.lexists(args.output)
    opening = _OpenInBackground(open_backend)
    rec = path = claim = None
    try:
        if replacing:
            opening.result()  # raises what opening raised; nothing written yet
        if record:
            rec, claim = open_run_recording(cfg, command, url, args.output, force, live=live,
                                            live_changes=allow_changes)
            path = claim.path
            print_live(rec, command)
    except BaseException:
        opening.close()
        raise
    try:
        backend = opening.result()
    except BaseException:
        opening.close()  # after a Ctrl-C here: once the backend is open, close it
        if rec is not None:  # no run took place: leave no empty recording of ours behind
            rec.close()
            claim.discard()  # only a file this run created; never one that was there
        raise
    on_tick = logger = None
    on_event = console.event
    if rec is not None:
        logger = TickLogger(rec, time.time_ns(), round(cfg.sample_time_s * 1e9))
        on_tick = logger.runner_hook(clock_ns())

        def on_event(level, name, message):
            rec.event(time.time_ns(), _LEVELS.get(level, 2), name, message)
            console.event(level, name, message)

    console.start()
    try:
        with stop_signals():  # restored before the teardown below
            runner = Runner(cfg, backend.transport, windows=windows, on_tick=on_tick,
                            on_event=on_event, session_id=secrets.randbits(32) or 1,
                            clear_faults=getattr(args, "clear_faults", False))
            console.runner = runner
            result = runner.run()
    finally:
        try:
            backend.close(wait=False)  # the child exits while the recording is finalised
            console.close()
            if rec is not None:
                rec.close()
        finally:
            backend.wait()
    if logger is not None and result.failure is None:
        # The last chunk may not have fitted: the run is complete, its recording is not.
        result.failure = logger.storage_error()
        if result.failure is not None:
            result.phase = "fault"
    rep = result.report(cfg.name)
    rep["backend"] = backend.url
    rep["device"] = result.device
    if path is not None:
        rep["recording"] = str(path)
        rep["recorded_ticks"] = (rec.written or {}).get("/trms/sample")
    print_report(rep, args.json)
    if path is not None:
        held = rep["recorded_ticks"]
        print(f"hil {command}: recorded {held if held is not None else 'an unknown number of'}"
              f" ticks to {path}", file=sys.stderr)
    if result.failure is not None:
        print(f"hil {command}: run failed: {result.failure}", file=sys.stderr)
        return result.failure.exit_code
    return 0
