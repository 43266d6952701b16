"""Grey-box identification of the plant preset from recordings (``hil identify``).

Layers, one way: :mod:`~hil.identify.params` (which plant keys, on ``TrmsParams``),
:mod:`~hil.identify.data` (recordings as per-tick arrays), :mod:`~hil.identify.model` (eq. 69
over segments and parameter sets at once, with the plant's own RK4), :mod:`~hil.identify.fit`
(variable projection over scipy's ``least_squares``; what the data cannot determine), and
:mod:`~hil.identify.preset` (the result as a preset file). Needs scipy (the ``identify``
extra) only in :mod:`~hil.identify.fit` and :func:`~hil.identify.model.rotor_lag`.
docs/identify.md.
"""

from hil.identify.data import Experiment, load_experiment
from hil.identify.fit import FitOptions, FitResult, fit, validate
from hil.identify.params import DEFAULT_FIT, HELD, fit_keys

__all__ = ["DEFAULT_FIT", "HELD", "Experiment", "FitOptions", "FitResult", "fit", "fit_keys",
           "load_experiment", "validate"]
