"""trms-hil: real-time hardware-in-the-loop runner for the twin rotor MIMO system (TRMS).

Package map (data flows top to bottom):

- ``hil.plant``, ``hil.sensors``      the TRMS model (paper eq. 69) and what the rig measures
- ``hil.dobc``                         the general DOB command-filtered backstepping library (§3)
- ``hil.trms_control``                 the TRMS controller of §5.3 built on ``hil.dobc``
- ``hil.estimator``                    beam-rate / rotor-state estimation from encoders and tachos
- ``hil.references``, ``hil.disturbances``  scenario inputs
- ``hil.config``                       YAML configs, presets, validation, ``--set`` overrides
- ``hil.simulate``, ``hil.report``     the in-process closed loop and its metrics
- ``hil.cli``                          the ``hil`` command

The core modules (plant, sensors, dobc, trms_control, estimator, references, disturbances) do
no I/O and keep their state in explicit records.
"""

__version__ = "0.1.0"
