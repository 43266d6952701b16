"""In-process closed loop: the plant port and the control pipeline, as fast as they go.

The same tick sequence as a device run (``docs/protocol.md``, timing model): at tick ``k`` the
command answering sample ``k - 1`` is in effect; the plant is sampled, the pipeline computes
the command for sample ``k``, the plant advances one tick with the command in effect, and the
new command takes effect at tick ``k + 1``. Commands start at 0 V.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from hil import build
from hil.config import Config
from hil.errors import RunError
from hil.pipeline import ControlPipeline
from hil.report import RunMetrics, RunTrace
from hil.safety import SafetyLimits
from hil.sensors import mv_to_volts
from hil.sim_device import TrmsPlantPort

__all__ = ["simulate", "BLOCK_TICKS"]

BLOCK_TICKS = 1024
"""Rows a streaming simulation (``metrics`` given) holds before it folds them."""


def simulate(cfg: Config, on_tick: Callable | None = None,
             metrics: RunMetrics | None = None) -> RunTrace:
    """Run ``cfg`` in-process; returns the per-tick trace.

    ``on_tick(k, pipeline, counts, mv_in_effect, plant)`` is called after each tick's control
    computation (recording hooks in here). Raises ``RunError`` when a soft limit is crossed,
    the loop diverges or the stuck-sensor monitor (``monitor.*``) fires; the trace up to that
    tick is attached as ``exc.trace``.

    With ``metrics`` (a :class:`~hil.report.RunMetrics`) the rows go there a block at a time
    and the trace returned holds only the last block (``trace.n`` rows): memory stays bounded
    whatever the duration, as in the run loop; ``metrics.ticks`` says how far it got.
    """
    plant = TrmsPlantPort.from_config(cfg)
    pipe = ControlPipeline(cfg)
    limits = SafetyLimits(cfg)
    monitor = build.monitor(cfg)
    mon_st = monitor.initial_state() if monitor is not None else None
    ticks = cfg.ticks
    block = ticks if metrics is None else min(ticks, BLOCK_TICKS)
    tr = RunTrace.allocate(block, cfg["scenario.rate_hz"])
    Ts = cfg.sample_time_s
    mv_eff = (0, 0)
    rows = tr.rows
    ideal = pipe.ideal
    i = 0
    try:
        for k in range(ticks):
            counts = plant.read()
            pipe.tick(k, counts, mv_eff, plant.x if ideal else None)
            reason = limits.guard(pipe)  # before the command reaches the plant: 0 V then
            mv = pipe.mv
            if i == block:  # streaming: hand the full block over
                metrics.add(rows)
                i = 0
            rows[i] = pipe.trace_row(k, plant.x if ideal else pipe.si)
            i += 1
            tr.n = i
            if on_tick is not None:
                on_tick(k, pipe, counts, mv_eff, plant)
            if reason is None and not math.isfinite(sum(plant.x)):
                reason = "the plant state is no longer finite (diverged)"
            if reason is None and monitor is not None and not ideal:
                why = monitor.update(mon_st, k, pipe.si, pipe.u_eff, pipe.x_hat)
                if why is not None:
                    reason = f"sensor fault: {why}"
            if reason is not None:
                raise RunError(f"t = {k * Ts:.3f} s: {reason}; motors commanded to 0 V")
            plant.advance(mv_to_volts(mv_eff[0]), mv_to_volts(mv_eff[1]))
            mv_eff = mv
    except RunError as exc:  # a limit, divergence, a stuck sensor, the recording's disk
        exc.trace = tr
        if metrics is not None:
            metrics.add(rows[:i])
        raise
    if metrics is not None:
        metrics.add(rows[:i])
    return tr
