"""A scenario's layers resolved into a ``Config``: schema defaults < preset (and the preset it
builds on) < scenario file (or a recording's config) < ``--set dotted.key=value`` overrides,
every key checked by its field.

``resolve_config`` is the schema half of loading only: it does not check keys against each
other nor against the model. Commands, replay, tests and benchmarks call
``hil.build.load_config``, which runs ``resolve_config`` and then every other check.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from hil.config.fields import short_repr
from hil.config.files import parse_yaml, read_text, read_yaml, yaml_problem
from hil.config.record import Config
from hil.config.resolve import defaults, merge, validate
from hil.config.schema import SCHEMA
from hil.errors import ConfigError

__all__ = ["DEFAULT_SCENARIO", "configs_dir", "preset_names", "parse_override",
           "resolve_config"]

DEFAULT_SCENARIO = "paper_sim1.yaml"
"""The embedded scenario loaded when no file is given."""


def configs_dir() -> Path:
    """The embedded scenarios and presets (``hil/configs``, a link to ``configs/``)."""
    return Path(str(resources.files("hil.configs")))


def preset_names() -> list[str]:
    """The names of the embedded plant presets (``configs/presets/*.yaml``), sorted."""
    return sorted(p.stem for p in (configs_dir() / "presets").glob("*.yaml"))


def parse_override(text: str) -> tuple[str, Any]:
    """``"a.b=1.5"`` → ``("a.b", 1.5)``; the value is read as YAML (numbers, booleans,
    lists).

    Raises
    ------
    ConfigError
        No ``=``, no key, or a value that is not YAML.
    """
    if "=" not in text:
        raise ConfigError(text, "an override is written KEY=VALUE, e.g. "
                          "scenario.duration_s=10")
    key, _, value = text.partition("=")
    key = key.strip()
    if not key:
        raise ConfigError(text, "an override needs a key before '='")
    try:
        parsed = parse_yaml(value) if value.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(key, f"cannot read the value {short_repr(value)}: "
                          f"{yaml_problem(exc)}") from None
    return key, parsed


def _set_dotted(raw: dict, key: str, value: Any) -> dict:
    """Turn ``a.b.c = v`` into the nested mapping ``{"a": {"b": {"c": v}}}`` (list items by
    index: ``scenario.disturbances.0.fraction``) applied on top of ``raw``."""
    parts = key.split(".")
    node = raw
    for i, part in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(".".join(parts[:i + 1]), f"no list item {part}")
            node = node[int(part)]
            continue
        child = node.get(part)
        if child is None:
            child = [] if nxt.isdigit() else {}
            node[part] = child
        node = child
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ConfigError(key, f"no list item {last}")
        node[int(last)] = value
    else:
        node[last] = value
    return raw


def _preset_path(name: str, near: Path | None) -> Path:
    candidates = []
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        candidates += [p] + ([near / p] if near else [])
    else:
        if near:
            candidates.append(near / "presets" / f"{name}.yaml")
        candidates.append(configs_dir() / "presets" / f"{name}.yaml")
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError("plant.preset", f"no preset {name!r}; known presets: "
                      f"{', '.join(preset_names())} (or give a path to a .yaml file)")


def _apply_preset(raw: dict, name: str, near: Path | None, seen: tuple[str, ...]) -> dict:
    """Merge preset ``name`` (and, first, the preset it names as its base) into ``raw``."""
    path = _preset_path(name, near)
    if str(path) in seen:
        raise ConfigError("plant.preset", f"presets include each other: {' -> '.join(seen)}")
    praw = read_yaml(path, "plant.preset")
    extra = sorted(set(praw) - {"plant"})
    if extra:
        raise ConfigError(str(path), f"a preset sets only 'plant' keys; found {', '.join(extra)}")
    base = (praw.get("plant") or {}).get("preset")
    if base and base != name:
        raw = _apply_preset(raw, base, path.parent.parent, seen + (str(path),))
    return merge(raw, praw, SCHEMA, str(path))


def resolve_config(path: str | Path | None = None, overrides: Iterable[str] = (),
                   data: dict | None = None) -> Config:
    """Resolve a scenario's layers and check every key on its own (the schema half only).

    Not the loader to call: ``hil.build.load_config`` runs this and then the checks between
    keys and against the model.

    Parameters
    ----------
    path : str or Path or None
        A scenario YAML file; ``None`` loads the embedded default (``paper_sim1``).
    overrides : iterable of str
        ``dotted.key=value`` strings, applied last.
    data : dict, optional
        An already resolved config (from a recording) to validate instead of a file.

    Raises
    ------
    ConfigError
        On any problem, naming the key or file.
    """
    overrides = tuple(overrides)
    if data is not None:
        raw_file, where, text = copy.deepcopy(data), "the recorded config", ""
        near, src = None, None
    else:
        file = Path(path) if path is not None else configs_dir() / DEFAULT_SCENARIO
        key = str(path) if path is not None else "default scenario"
        text = read_text(file, key)  # once: a pipe (<(cat C)) can be read only once
        raw_file = read_yaml(file, key, text)
        where, near, src = str(file), file.parent, (str(path) if path is not None else None)
    parsed_over = [parse_override(o) for o in overrides]

    # The preset can itself be overridden; find its name first.
    file_plant = raw_file.get("plant") if isinstance(raw_file.get("plant"), dict) else {}
    preset = file_plant.get("preset", SCHEMA["plant"]["preset"].default)
    for k, v in parsed_over:
        if k == "plant.preset":
            preset = v
    if not isinstance(preset, str):
        raise ConfigError("plant.preset", f"expected a preset name, got {preset!r}")

    raw = defaults(SCHEMA)
    if data is None:
        raw = _apply_preset(raw, preset, near, seen=())
        raw["plant"]["preset"] = preset
    raw = merge(raw, raw_file, SCHEMA, where)
    if data is not None and any(k == "plant.preset" for k, _ in parsed_over):
        # A replay with another preset: its plant values replace the recorded ones (then the
        # other overrides apply), as in a file that names it; an unknown name is refused.
        raw = _apply_preset(raw, preset, None, seen=())
        raw["plant"]["preset"] = preset
    truth_preset_set = any(k == "truth.preset" for k, _ in parsed_over)
    if data is not None and truth_preset_set:
        raw["truth"] = {}  # as for plant.preset: the named preset's values replace the recorded
    for k, v in parsed_over:
        if any(part.isdigit() for part in k.split(".")):  # into a list item, checked later
            raw = _set_dotted(raw, k, v)
        else:
            raw = merge(raw, _set_dotted({}, k, v), SCHEMA, f"--set {k}")
    if data is None or truth_preset_set:
        raw["truth"] = _apply_truth_preset(raw.get("truth") or {}, near)
    return Config(validate(raw, SCHEMA), src, text, overrides)


def _apply_truth_preset(truth: dict, near: Path | None) -> dict:
    """``truth.preset`` resolved: each truth key left unset takes the named preset's value,
    so a resolved config (and a recording's) holds the true plant's numbers themselves."""
    name = truth.get("preset")
    if name is None:
        return truth
    if not isinstance(name, str):
        raise ConfigError("truth.preset", f"expected a preset name, got {short_repr(name)}")
    try:
        plant = _apply_preset(defaults(SCHEMA), name, near, seen=())["plant"]
    except ConfigError as exc:
        if exc.key != "plant.preset":
            raise
        raise ConfigError("truth.preset", exc.message) from None
    return _fill_unset(truth, plant, SCHEMA["truth"])


def _fill_unset(truth: dict, plant: dict, schema: dict) -> dict:
    out = dict(truth)
    for k, node in schema.items():
        if k == "preset" and schema is SCHEMA["truth"]:
            continue
        if isinstance(node, dict):
            out[k] = _fill_unset(truth.get(k) or {}, plant.get(k) or {}, node)
        elif truth.get(k) is None and k in plant:
            out[k] = copy.deepcopy(plant[k])
    return out
