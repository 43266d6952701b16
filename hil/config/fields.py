"""The schema's leaf types: a default, a line of documentation, and a check of one value.

Each field checks a value on its own and returns it normalised (``1`` → ``1.0`` for a number)
or raises ``ValueError`` saying what was expected; the resolver (``hil.config.resolve``) turns
that into a ``ConfigError`` naming the key. ``Tagged`` and ``ListOf`` are the two inner nodes
that are not plain mappings.
"""

from __future__ import annotations

import math
import reprlib
from typing import Any

__all__ = ["Field", "Number", "Bool", "Sign", "Choice", "Text", "Vector", "Points", "Coeffs",
           "ListOf", "Tagged", "short_repr"]


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters: a message never echoes a huge value.

    Parameters
    ----------
    value : Any
        What the config held.
    limit : int
        Most characters kept (an ellipsis marks a cut).
    """
    text = reprlib.repr(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[:limit] + "…"


class Field:
    """A leaf of the schema: default value, documentation, and a ``check`` returning the
    normalised value or raising ``ValueError`` with what was expected.

    Parameters
    ----------
    default : Any
        The value when no layer sets the key; ``None``: required (a preset sets it).
    doc : str
        One line for ``docs/config.md``, with the unit.
    """

    def __init__(self, default: Any, doc: str):
        self.default = default
        self.doc = doc

    def check(self, value: Any) -> Any:  # pragma: no cover - overridden
        """The value normalised; ``ValueError`` saying what was expected if it is not one."""
        return value

    def kind(self) -> str:
        """What the field takes, as ``docs/config.md`` shows it."""
        return type(self).__name__.lower()


class Number(Field):
    """A finite number (or integer) with optional bounds ``lo`` (open with ``lo_open``) and
    ``hi``; a string such as ``"1e12"`` (YAML 1.1 reads it so) is read as a number."""

    def __init__(self, default: Any, doc: str, *, lo: float | None = None,
                 hi: float | None = None, lo_open: bool = False, integer: bool = False):
        super().__init__(default, doc)
        self.lo, self.hi, self.lo_open, self.integer = lo, hi, lo_open, integer

    def check(self, value: Any) -> int | float:
        if value is None:
            raise ValueError(f"missing: expected {'an integer' if self.integer else 'a number'}"
                             " (set it in the preset or the scenario)")
        if isinstance(value, str):  # YAML 1.1 reads 1e12 (no dot) as a string
            try:
                value = float(value.strip().replace("_", ""))
            except ValueError:
                raise ValueError(f"expected {'an integer' if self.integer else 'a number'}, "
                                 f"got {short_repr(value)}") from None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"expected {'an integer' if self.integer else 'a number'}, "
                             f"got {short_repr(value)}")
        if self.integer and not float(value).is_integer():
            raise ValueError(f"expected an integer, got {short_repr(value)}")
        if not math.isfinite(value):
            raise ValueError(f"expected a finite number, got {short_repr(value)}")
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            raise ValueError(f"expected a number {'>' if self.lo_open else '>='} {self.lo}, "
                             f"got {short_repr(value)}")
        if self.hi is not None and value > self.hi:
            raise ValueError(f"expected a number <= {self.hi}, got {short_repr(value)}")
        return int(value) if self.integer else float(value)

    def kind(self) -> str:
        rng = ""
        if self.lo is not None:
            rng = f" {'>' if self.lo_open else '>='} {self.lo}"
        if self.hi is not None:
            rng += f" <= {self.hi}"
        return ("integer" if self.integer else "number") + rng


class Bool(Field):
    """``true`` or ``false`` (not 0 or 1)."""

    def check(self, value: Any) -> bool:
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {short_repr(value)}")
        return value


class Sign(Field):
    """+1 or -1: the direction a rig's channel counts or drives, against the model's."""

    def check(self, value: Any) -> int:
        if isinstance(value, bool) or value not in (1, -1):
            raise ValueError(f"expected 1 or -1, got {short_repr(value)}")
        return int(value)

    def kind(self) -> str:
        return "1 or -1"


class Choice(Field):
    """One of a fixed set of ``options``."""

    def __init__(self, default: Any, doc: str, options: tuple[Any, ...]):
        super().__init__(default, doc)
        self.options = tuple(options)

    def check(self, value: Any) -> Any:
        if value not in self.options:
            raise ValueError(f"expected one of {', '.join(map(str, self.options))}; "
                             f"got {short_repr(value)}")
        return value

    def kind(self) -> str:
        return "one of " + ", ".join(map(str, self.options))


class Text(Field):
    """A string of at most ``max_len`` characters without NUL; with ``name``, printable only
    (it goes into file names and report headers)."""

    def __init__(self, default: Any, doc: str, *, max_len: int = 4096, name: bool = False):
        super().__init__(default, doc)
        self.max_len, self.name = max_len, name

    def check(self, value: Any) -> str:
        if not isinstance(value, str):
            raise ValueError(f"expected a string, got {short_repr(value)}")
        if len(value) > self.max_len:
            raise ValueError(f"expected at most {self.max_len} characters, got "
                             f"{len(value)}: {short_repr(value, 40)}")
        if "\0" in value or (self.name and not value.isprintable()):
            raise ValueError(f"expected printable text without control characters, got "
                             f"{short_repr(value, 40)}")
        return value


class Vector(Field):
    """A list of ``n`` numbers (per axis: yaw, pitch / tail, main); one number stands for
    ``n`` equal ones."""

    def __init__(self, default: Any, doc: str, *, n: int = 2, positive: bool = False,
                 lo: float | None = None):
        super().__init__(list(default) if default is not None else None, doc)
        self.n, self.positive, self.lo = n, positive, lo

    def check(self, value: Any) -> list[float]:
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = [value] * self.n
        if not isinstance(value, list | tuple) or len(value) != self.n:
            raise ValueError(f"expected a list of {self.n} numbers, got {short_repr(value)}")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"expected a list of {self.n} numbers, got "
                                 f"{short_repr(value)}")
            if self.positive and not v > 0:
                raise ValueError(f"expected {self.n} positive numbers, got {short_repr(value)}")
            if self.lo is not None and v < self.lo:
                raise ValueError(f"expected {self.n} numbers >= {self.lo}, got "
                                 f"{short_repr(value)}")
            out.append(float(v))
        return out

    def kind(self) -> str:
        return f"list of {self.n} {'positive ' if self.positive else ''}numbers"


class Points(Field):
    """``[[t_s, yaw_deg, pitch_deg], ...]`` with increasing times."""

    def check(self, value: Any) -> list[list[float]]:
        if not isinstance(value, list) or not value:
            raise ValueError("expected a non-empty list of [t_s, yaw_deg, pitch_deg], "
                             f"got {short_repr(value)}")
        out, last = [], -math.inf
        for p in value:
            if (not isinstance(p, list | tuple) or len(p) != 3
                    or any(isinstance(v, bool) or not isinstance(v, int | float) for v in p)):
                raise ValueError("expected [t_s, yaw_deg, pitch_deg] entries, got "
                                 f"{short_repr(p)}")
            if p[0] <= last:
                raise ValueError(f"times must increase, got {p[0]} after {last}")
            last = p[0]
            out.append([float(v) for v in p])
        return out

    def kind(self) -> str:
        return "list of [t_s, yaw_deg, pitch_deg]"


class Coeffs(Field):
    """A list of numbers of any length (polynomial coefficients)."""

    def check(self, value: Any) -> list[float]:
        if not isinstance(value, list) or any(
                isinstance(v, bool) or not isinstance(v, int | float) for v in value):
            raise ValueError(f"expected a list of numbers, got {short_repr(value)}")
        return [float(v) for v in value]

    def kind(self) -> str:
        return "list of numbers"


class ListOf:
    """A list of tagged records (``kind`` selects the sub-schema).

    Parameters
    ----------
    doc : str
        One line for ``docs/config.md``.
    kinds : dict
        Each kind's sub-schema (a mapping of fields).
    """

    def __init__(self, doc: str, kinds: dict[str, dict]):
        self.doc = doc
        self.kinds = kinds
        self.default: list = []


class Tagged:
    """A dict whose ``kind`` key selects one of several sub-schemas.

    Parameters
    ----------
    doc : str
        One line for ``docs/config.md``.
    kinds : dict
        Each kind's sub-schema (a mapping of fields).
    default_kind : str
        The kind when no layer sets one.
    """

    def __init__(self, doc: str, kinds: dict[str, dict], default_kind: str):
        self.doc = doc
        self.kinds = kinds
        self.default_kind = default_kind
