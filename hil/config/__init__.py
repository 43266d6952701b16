"""Configs, the schema layer: YAML files, plant presets, ``--set`` overrides, every key checked.

To load a scenario call ``hil.build.load_config`` (not anything here): it resolves the file
with :func:`resolve_config`, then refuses what the schema alone cannot see — gains that are
not Hurwitz (paper §3.4), a rotor map that is not monotone with slope bounded away from zero
(Assumption 2) — and then the combinations :func:`check_cross_fields` refuses. This package
imports nothing of the model or the controller; ``from hil.config import Config`` is for the
type.

A scenario file names a plant preset (``plant.preset``, a file in ``configs/presets/``) and
sets scenario, controller, estimator, sensor and limit values. Resolution order, later wins:
schema defaults < preset < scenario file < ``--set dotted.key=value`` overrides. Every key is
checked against the schema: an unknown key, a value of the wrong type or out of range raises
``ConfigError`` naming the key (and the file) and what was expected. The resolved config is a
plain nested dict (``Config.data``), which is what a recording stores and what replay rebuilds
from.

The modules: ``fields`` the leaf types, ``schema`` the table of keys (``docs/config.md`` is
generated from it; a test checks the two agree) and the checks between keys, ``resolve``
defaults, merging and per-key validation, ``files`` reading a config file safely, ``load``
presets, overrides and the layers, ``record`` the ``Config`` record.
"""

from hil.config.load import (
    DEFAULT_SCENARIO,
    configs_dir,
    parse_override,
    preset_names,
    resolve_config,
)
from hil.config.record import Config
from hil.config.schema import SCHEMA, check_cross_fields, iter_schema, schema_markdown

__all__ = ["Config", "resolve_config", "check_cross_fields", "parse_override", "SCHEMA",
           "DEFAULT_SCENARIO", "configs_dir", "preset_names", "iter_schema", "schema_markdown"]
