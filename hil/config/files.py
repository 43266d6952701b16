"""A config file read safely: its text (a regular file or a shell's pipe, at most 1 MiB,
UTF-8, read once) and its YAML (the safe loader without aliases), every problem one line.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import yaml

from hil.errors import ConfigError

__all__ = ["MAX_CONFIG_BYTES", "parse_yaml", "yaml_problem", "read_text", "read_yaml"]


MAX_CONFIG_BYTES = 1 << 20
"""Largest config or preset file read (a scenario is a few hundred bytes)."""


class _NoAliasLoader(yaml.SafeLoader):
    """The safe loader without anchors and aliases: a config has no use for them, and a few
    hundred bytes of nested aliases ("billion laughs") expand to gigabytes."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"YAML aliases (*{event.anchor}) are not accepted in a config",
                event.start_mark)
        return super().compose_node(parent, index)


def parse_yaml(text: str) -> Any:
    """``text`` read as YAML by the safe loader, refusing anchors and aliases.

    Raises
    ------
    yaml.YAMLError
        Text that is not YAML, or holds an alias (the caller says which key or file).
    """
    return yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 - a SafeLoader subclass


def yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error as one line, what and where (PyYAML's own text spans several lines)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return where + " ".join(str(problem).split())


def read_text(path: Path, key: str) -> str:
    """A config file's text, read once: a regular file (or a pipe the shell opened, as
    ``<(cat C)`` gives), at most :data:`MAX_CONFIG_BYTES`, UTF-8.

    Parameters
    ----------
    path : Path
        The file.
    key : str
        What the messages name (the path as given, ``plant.preset``, ``default scenario``).

    Raises
    ------
    ConfigError
        Missing, unreadable, not a regular file, too large, or not UTF-8.
    """
    try:
        st = os.stat(path)  # before opening: opening a fifo would wait for a writer
    except FileNotFoundError:
        raise ConfigError(key, f"file not found: {path}") from None
    except OSError as exc:
        raise ConfigError(key, f"cannot read {path}: {exc.strerror}") from None
    shell_pipe = stat.S_ISFIFO(st.st_mode) and str(path).startswith(("/dev/fd/", "/proc/"))
    if not stat.S_ISREG(st.st_mode) and not shell_pipe:
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a device" if
                stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a fifo" if
                stat.S_ISFIFO(st.st_mode) else "not a regular file")
        raise ConfigError(key, f"{path} is {kind}; a config is a regular YAML file")
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(key, f"cannot read {path}: {exc.strerror}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(key, f"{path} is larger than {MAX_CONFIG_BYTES // 1024} KiB: not a "
                          "config")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        hint = " (an MCAP recording?)" if raw.startswith(b"\x89MCAP") else ""
        raise ConfigError(key, f"{path} is not UTF-8 text{hint}: byte {exc.start} is "
                          f"0x{raw[exc.start]:02x}") from None


def read_yaml(path: Path, key: str, text: str | None = None) -> dict:
    """The file's top-level mapping (``{}`` for an empty file).

    Parameters
    ----------
    path : Path
        The file; its name is the key of a YAML error's message.
    key : str
        What a reading error names (as in :func:`read_text`).
    text : str, optional
        The file's text when it was already read (a pipe can be read only once).

    Raises
    ------
    ConfigError
        Unreadable, not YAML, or not a mapping at the top.
    """
    if text is None:
        text = read_text(path, key)
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), f"not valid YAML: {yaml_problem(exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(str(path), "expected a mapping of config sections at the top level")
    return data
