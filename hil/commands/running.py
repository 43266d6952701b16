"""What ``dry-run`` and ``run`` share: recording, signals, the live progress line, the report."""

from __future__ import annotations

import math
import secrets
import signal
import sys
import threading
import time
from collections.abc import Callable

from hil.commands.common import print_report, windows_from_args
from hil.config import Config
from hil.errors import UsageError
from hil.runtime.backends import Backend
from hil.runtime.runner import Runner
from hil.tick_topics import TickLogger, open_run_recording

__all__ = ["execute"]

_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


class _Progress:
    """A live line on a terminal: time, tracking error, lateness, errors."""

    def __init__(self, cfg: Config, stream):
        self.stream = stream
        self.Ts = cfg.sample_time_s
        self.duration = cfg["scenario.duration_s"]

    def __call__(self, k: int, res) -> None:
        tr = res.trace
        e = tr.ref[k] - tr.meas[k]
        late = res.lateness_us[max(0, k - 250): k + 1]
        self.stream.write(
            f"\r  t {k * self.Ts:6.2f}/{self.duration:g} s  err yaw {math.degrees(e[0]):+7.3f}° "
            f"pitch {math.degrees(e[1]):+7.3f}°  "
            f"late {float(late.max()) if late.size else 0:6.0f} µs"
            f"  missed {res.missed_ticks}  stale {res.stale_commands}  ")
        self.stream.flush()

    def done(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _sigterm(signum, frame):
    raise KeyboardInterrupt("SIGTERM")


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
    if cfg["sensors.ideal"]:
        raise UsageError("sensors.ideal: true needs the true plant state, which only hil "
                         "simulate has; a device reports encoder and tacho counts")
    progress = _Progress(cfg, sys.stderr) if sys.stderr.isatty() and not args.json else None
    opening = _OpenInBackground(open_backend)
    rec = path = None
    try:
        if not args.no_record:
            rec, path = open_run_recording(cfg, command, url, args.output)
    except BaseException:
        opening.close()
        raise
    try:
        backend = opening.result()
    except BaseException:
        opening.close()  # after a Ctrl-C here: once the backend is open, close it
        if rec is not None:  # no run took place: leave no empty recording behind
            rec.close()
            path.unlink(missing_ok=True)
        raise
    on_tick = on_event = None
    if rec is not None:
        on_tick = TickLogger(rec, time.time_ns(), round(cfg.sample_time_s * 1e9)).runner_hook(
            time.perf_counter_ns())

        def on_event(level, name, message):
            rec.event(time.time_ns(), _LEVELS.get(level, 2), name, message)

    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        runner = Runner(cfg, backend.transport, progress=progress, on_tick=on_tick,
                        on_event=on_event, session_id=secrets.randbits(32) or 1,
                        clear_faults=getattr(args, "clear_faults", False))
        result = runner.run()
    finally:
        signal.signal(signal.SIGTERM, previous)
        try:
            backend.close(wait=False)  # the child exits while the recording is finalised
            if progress is not None:
                progress.done()
            if rec is not None:
                rec.close()
        finally:
            backend.wait()
    rep = result.report(windows, cfg["plant.input_limit_v"], cfg.name)
    rep["backend"] = backend.url
    rep["device"] = result.device
    if path is not None:
        rep["recording"] = str(path)
    print_report(rep, args.json)
    if path is not None:
        print(f"hil {command}: recorded {result.trace.n} ticks to {path}", file=sys.stderr)
    if result.failure is not None:
        print(f"hil {command}: run failed: {result.failure}", file=sys.stderr)
        return result.failure.exit_code
    return 0
