"""trms-hil: real-time hardware-in-the-loop runner for the twin rotor MIMO system (TRMS).

Package map (data flows top to bottom):

- ``hil.plant``, ``hil.sensors``      the TRMS model (paper eq. 69) and what the rig measures
- ``hil.dobc``                         the general DOB command-filtered backstepping library (§3)
- ``hil.trms_control``                 the TRMS controller of §5.3 built on ``hil.dobc``
- ``hil.estimator``                    beam-rate / rotor-state estimation from encoders and tachos
- ``hil.references``, ``hil.disturbances``  scenario inputs
- ``hil.config``                       YAML configs, presets, validation, ``--set`` overrides
- ``hil.build``                        ``load_config`` (schema and model checks) and the
                                       runtime objects built from a config
- ``hil.simulate``, ``hil.report``     the in-process closed loop and its metrics
- ``hil.batch``                        the same closed loop for many points as numpy arrays
- ``hil.sweep``                        sweeps: points, executors (local or Dask), results
- ``hil.recording``                    every tick to MCAP, and reading it back
- ``hil.runtime``                      transports, backends by URL, the real-time run loop
- ``hil.commands``, ``hil.cli``        the ``hil`` command

The wire protocol is the separate package ``trms_link`` (no ``hil`` imports). The core
modules (plant, sensors, dobc, trms_control, estimator, references, disturbances) do no I/O
and keep their state in explicit records. ``docs/architecture.md`` draws the layers;
``tests/test_layers.py`` holds the imports to them.
"""

import os as _os

# NumPy's OpenBLAS starts a thread per core that spins after each call; this project does
# small vector work only, and on a 2-core machine that thread takes CPU from the loop and the
# emulator (about 0.1 s at start-up alone). Must be set before numpy is first imported.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
