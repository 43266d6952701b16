"""Live inputs (issue 17, phase B): the keys a client may change while a run runs, how a change
is validated, applied at a tick boundary and replayed.

With ``--allow-live-changes`` (and ``--live``) a Foxglove client may set the keys of
:data:`ALLOWED` (``docs/live.md``). Three places, three processes' worth of work:

* the writer process validates (:class:`ChangeValidator`, pickled into the writer's setup,
  so :mod:`hil.recording` never imports the config): the change as a ``--set`` of it on the
  run's config with every earlier change applied (``hil.build.load_config``: a
  ``ConfigError`` names the key and value), plus the rules of :func:`check_change`; then it
  hands the accepted change to the loop over a small non-blocking pipe;
* the loop (:class:`ChangePoller`, called by ``hil.tick_topics.TickLogger`` after a tick's
  command is out) reads that pipe every :data:`POLL_EVERY_S` without blocking and applies each
  change with :func:`apply_change` from the next tick on: no config parsing there, only the
  objects the change needs (a reference, or the controller's tick function with the new gains
  and its state carried over). It records each as an event ``live_change`` whose message is
  JSON ``{"tick", "key", "value", "client"}``;
* ``hil replay`` reads those events (:func:`recorded_changes`) and applies each before the
  same tick, so ``hil replay --verify`` reproduces a run with changes bit for bit.

No foxglove here: this module is the loop's side (``tests/test_layers.py``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

from hil import build
from hil.config import Config
from hil.errors import ConfigError

__all__ = ["ALLOWED", "EVENT_NAME", "REFUSED_EVENT_NAME", "POLL_EVERY_S", "ChangeValidator",
           "ChangePoller", "Change", "check_change", "apply_change", "recorded_changes"]

REFERENCE_KEYS = ("scenario.reference.yaw_deg", "scenario.reference.pitch_deg")
GAIN_KEYS = ("controller.gamma", "controller.A1", "controller.A2")

ALLOWED: dict[str, str] = {
    "scenario.reference.yaw_deg": "yaw reference [deg] of a constant reference",
    "scenario.reference.pitch_deg": "pitch reference [deg] of a constant reference",
    "controller.gamma": "command-filter cut-off [rad/s] (backstepping kinds): the filters' "
                        "states carry over, only their rate changes",
    "controller.A1": "step-1 gains [1/s, yaw, pitch] (backstepping kinds): v1 moves by "
                     "dA1 z1, the compensator's state carries over",
    "controller.A2": "step-2 gains [1/s, yaw, pitch] (backstepping kinds): as A1",
}
"""The keys a live change may set, and why each is safe to change with the state kept. Left
out on purpose: ``controller.mu`` (the observer keeps ``delta = dhat - c y`` with
``c = (1 - exp(-mu Ts)) / Ts``: a new mu makes ``dhat`` jump by ``(c_new - c_old) y``, a
phantom disturbance), ``controller.Lambda2`` (``Lambda xi`` jumps by ``dLambda xi``, and the
integral ``xi`` holds the whole steady offset), ``controller.A3`` (the rotor step works at
the saturation; not needed to tune the tracking), the baselines' gains (other state), and
every other key (plant, estimator, limits, the run's structure)."""

EVENT_NAME = "live_change"
"""Name of the ``/events`` entry of an applied change (its message is JSON)."""
REFUSED_EVENT_NAME = "live_change_refused"
"""Name of the ``/events`` entry of a refused change (its message says why)."""
POLL_EVERY_S = 0.01
"""How often [s of ticks] the loop looks for a change: one non-blocking read."""
READ_BYTES = 1024
"""Bytes of changes the loop reads at most per poll (a change is about 100): a flood waits
in the pipe (4 KiB), and the writer refuses what does not fit."""


@dataclass(frozen=True)
class Change:
    """An accepted change: from tick ``tick`` on, ``key`` is ``value`` (as ``cfg[key]``)."""

    tick: int
    key: str
    value: Any
    client: str = ""


def check_change(cfg: Config, key: str) -> None:
    """The rules of a live change beyond those of a ``--set``: an allowed key, of a kind that
    can change it. Raises ConfigError naming the key."""
    if key not in ALLOWED:
        raise ConfigError(key, "live changes may set only " + ", ".join(ALLOWED))
    if key in REFERENCE_KEYS:
        kind = cfg["scenario.reference.kind"]
        if kind != "constant":
            raise ConfigError(key, f"this run's reference is of kind {kind}; live changes "
                              "set a constant reference only")
    elif build.backstepping_structure(cfg) is None:
        raise ConfigError(key, f"this run's controller is {cfg['controller.kind']}; live "
                          "gain changes are for the backstepping kinds (dobc, "
                          "integral-backstepping, backstepping)")


def _check_limits(cfg: Config, key: str) -> None:
    """A constant reference outside the soft limits is refused (on a rig the run would end
    at the limit, 0 V): the live change is refused instead."""
    axis = "yaw" if key.endswith("yaw_deg") else "pitch"
    value, (lo, hi) = cfg[key], cfg[f"limits.{axis}_deg"]
    if not lo < value < hi:
        raise ConfigError(key, f"{value:g} deg is outside the soft limits limits.{axis}_deg "
                          f"[{lo:g}, {hi:g}]")


class ChangeValidator:
    """The writer's side: validates changes against the run's config, keeps what it accepted.

    Picklable (the run sends it to the writer process in the setup); the config is rebuilt
    there, on the first use.

    Parameters
    ----------
    resolved_json : str
        The run's resolved config (``config.resolved_json`` of the recording).
    """

    def __init__(self, resolved_json: str):
        self.resolved_json = resolved_json
        self._cfg: Config | None = None
        self._pending: Config | None = None

    def __getstate__(self) -> dict:
        return {"resolved_json": self.resolved_json}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["resolved_json"])

    @property
    def cfg(self) -> Config:
        if self._cfg is None:
            self._cfg = build.load_config(data=json.loads(self.resolved_json))
        return self._cfg

    def parameters(self) -> dict[str, Any]:
        """The allowed keys this run can change, with their current values."""
        out = {}
        for key in ALLOWED:
            try:
                check_change(self.cfg, key)
            except ConfigError:
                continue
            out[key] = self.cfg[key]
        return out

    def validate(self, key: str, value: Any) -> Any:
        """The value ``key`` would take, as a ``--set KEY=VALUE`` on the current config;
        ConfigError (naming key and value) if refused. Commits nothing: :meth:`accept`."""
        cfg = self.cfg
        check_change(cfg, key)
        text = value if isinstance(value, str) else json.dumps(value)
        new = build.load_config(data=cfg.data, overrides=[f"{key}={text}"])
        if key in REFERENCE_KEYS:
            _check_limits(new, key)
        self._pending = new
        return new[key]

    def accept(self) -> None:
        """Make the last validated change the current config (it went to the loop)."""
        if self._pending is not None:
            self._cfg, self._pending = self._pending, None


def apply_change(pipe, key: str, value: Any) -> None:
    """Set ``key`` to ``value`` in ``pipe`` (a ``hil.pipeline.ControlPipeline``) from its next
    tick on: a new reference, or a controller built with the new gain whose state (the
    filters, compensators, integrators, observers) carries over. Between ticks only (no
    half-done tick: ``pipe.ctl_state.pending`` is ``None``). Both the loop and the replay call
    this, so they compute the same bits."""
    cfg = pipe.cfg
    data = dict(cfg.data)
    section, _, rest = key.partition(".")
    data[section] = node = dict(data[section])
    parts = rest.split(".")
    for part in parts[:-1]:
        node[part] = node = dict(node[part])
    node[parts[-1]] = value
    new = Config(data, cfg.source, cfg.text, cfg.overrides)
    if key in REFERENCE_KEYS:
        pipe.reference = build.reference(new)
    elif key in GAIN_KEYS:
        if getattr(pipe.ctl_state, "pending", None) is not None:
            pipe.controller.update(pipe.ctl_state)
        pipe.controller = build.controller(new)
    else:
        raise ConfigError(key, "not a key live changes may set")
    pipe.cfg = new


class ChangePoller:
    """The loop's side: reads accepted changes from the writer's pipe, applies and records them.

    Parameters
    ----------
    fd : int
        Read end of the changes pipe (non-blocking); owned by the recorder.
    recorder : hil.recording.Recorder
        Where each applied change is recorded as an event.
    t0_ns, period_ns : int
        Log time of tick 0 and the tick period (an event carries its tick's log time).
    """

    def __init__(self, fd: int, recorder, t0_ns: int, period_ns: int):
        self.fd = fd
        self.rec = recorder
        self.t0_ns, self.period_ns = t0_ns, period_ns
        self.every = max(1, round(POLL_EVERY_S * 1e9 / period_ns))
        self.next_k = 0
        self._buffer = b""
        self.applied: list[Change] = []

    def poll(self, k: int, pipe) -> None:
        """After tick ``k``'s command is out: apply what has arrived, from tick ``k + 1``."""
        self.next_k = k + self.every
        try:
            data = os.read(self.fd, READ_BYTES)
        except (BlockingIOError, OSError):
            return
        if not data:
            return
        *lines, self._buffer = (self._buffer + data).split(b"\n")
        for line in lines:
            self._apply(k + 1, line, pipe)

    def _apply(self, tick: int, line: bytes, pipe) -> None:
        t = self.t0_ns + tick * self.period_ns
        try:
            msg = json.loads(line)
            key, value, client = msg["key"], msg["value"], str(msg.get("client", ""))
            apply_change(pipe, key, value)
        except Exception as exc:  # validated in the writer: this would be a bug; not applied
            self.rec.event(t, 4, REFUSED_EVENT_NAME, f"not applied at tick {tick}: {exc!r}")
            return
        change = Change(tick, key, value, client)
        self.applied.append(change)
        self.rec.event(t, 2, EVENT_NAME, json.dumps(
            {"tick": tick, "key": key, "value": value, "client": client},
            separators=(",", ":")))


def recorded_changes(rec) -> list[Change]:
    """The applied live changes of a recording (its ``live_change`` events), in tick order."""
    out = []
    for ev in rec.events:
        if ev.name != EVENT_NAME:
            continue
        try:
            msg = json.loads(ev.message)
            out.append(Change(int(msg["tick"]), str(msg["key"]), msg["value"],
                              str(msg.get("client", ""))))
        except (ValueError, KeyError, TypeError):
            raise ConfigError(str(getattr(rec, "path", "recording")),
                              f"a damaged live_change event: {ev.message[:80]!r}") from None
    out.sort(key=lambda c: c.tick)  # stable: changes of one tick stay in their order
    return out


def describe(value: Any) -> str:
    """A value as the messages show it."""
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return "[" + ", ".join(describe(v) for v in value) + "]"
    return str(value)

