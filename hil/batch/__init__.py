"""The batch simulator: many points of one scenario as numpy arrays, tick by tick, with the
arithmetic of ``hil simulate`` (``run.py`` says how and why).

- ``hil.batch.run``      ``simulate_batch`` and ``batch_key``: the loop over ticks
- ``hil.batch.model``    the plant (eq. 69, RK4) and the nominal model over arrays
- ``hil.batch.sensors``  counts and each point's own ``random.Random(seed).gauss`` noise
- ``hil.batch.control``  the estimator and the controller's generated expressions over arrays
- ``hil.batch.monitor``  the stuck-sensor monitor over arrays
- ``hil.batch.metrics``  the report's metrics, folded as the run goes
"""

from hil.batch.run import BATCH_KINDS, batch_key, simulate_batch, supports

__all__ = ["simulate_batch", "batch_key", "supports", "BATCH_KINDS"]
