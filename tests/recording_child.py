"""Child process for the kill -9 tests: records ``/tick`` at 1 kHz real time until killed.

Usage: ``python tests/recording_child.py OUT.mcap``. Prints ``ready``, then every 100 ticks
``TICKS LOG_TIME_NS`` so the parent knows how far it got. Log times are wall-clock ns.
"""

import sys
import time

from hil.recording import LogLevel, Recorder

TOPICS = {"/tick": [("tick", "uint32"), ("t_s", "float64"), ("phase", "float32")]}

with Recorder.open(sys.argv[1], TOPICS, {"test": {"role": "kill -9 child"}}) as rec:
    topic = rec.topic("/tick")
    print("ready", rec.writer_pid, flush=True)
    period = 1_000_000
    start = time.time_ns()
    rec.event(start, LogLevel.INFO, "child", "started")
    for tick in range(10**9):
        deadline = start + tick * period
        remaining = deadline - time.time_ns()
        if remaining > 0:
            time.sleep(remaining * 1e-9)
        now = time.time_ns()
        rec.log(topic, now, (tick, now * 1e-9, tick * 1e-3))
        if tick % 100 == 0:
            print(tick, now, flush=True)
