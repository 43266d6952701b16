"""The resolved config record: the nested dict of every key, where it came from, and the few
values derived from it (sample time, tick count, name)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Config"]


@dataclass
class Config:
    """A resolved, validated config.

    ``data`` is the nested dict of every key; ``source`` the scenario file (``None`` for the
    embedded default); ``text`` the scenario file's text (recorded as an attachment);
    ``overrides`` the ``--set`` strings applied last.
    """

    data: dict
    source: str | None
    text: str
    overrides: tuple[str, ...] = ()

    def __getitem__(self, dotted: str) -> Any:
        node: Any = self.data
        for part in dotted.split("."):
            node = node[int(part)] if isinstance(node, list) else node[part]
        return node

    @property
    def sample_time_s(self) -> float:
        """The control tick (s): ``1 / scenario.rate_hz``."""
        return 1.0 / self["scenario.rate_hz"]

    @property
    def ticks(self) -> int:
        """Ticks of the run: ``scenario.duration_s`` times ``scenario.rate_hz``, rounded."""
        return int(round(self["scenario.duration_s"] * self["scenario.rate_hz"]))

    @property
    def name(self) -> str:
        """``scenario.name``, else the scenario file's stem, else ``default``."""
        return self["scenario.name"] or (Path(self.source).stem if self.source else "default")
