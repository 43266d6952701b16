"""The baselines a TRMS lab compares the paper's controller with (docs/controller.md):
``pid`` (decoupled PID per axis with gravity feed-forward) and ``lqr`` (LQI on the model
linearised at hover). The backstepping kinds (``dobc``, ``integral-backstepping``,
``backstepping``) are ``hil.trms_control``'s.

Every kind is called the same way by ``hil.pipeline.ControlPipeline`` (and so by ``hil
simulate``, the runner, replay and the batch simulator's scalar check)::

    st = ctl.initial_state()
    u = ctl.step(st, t, x, xd, xd_dot, u_applied)    # = ctl.output(...) then ctl.update(st)

with ``x`` the estimated state ``(yaw, pitch, yaw_rate, pitch_rate, u_tail, u_main)``,
``xd``/``xd_dot`` the reference of ``(yaw, pitch)`` and its derivative, ``u_applied`` the
input in effect (V), and ``u`` the saturated input ``[u_tail, u_main]`` (V). ``output`` then
``update`` gives ``step``'s numbers to the bit. The state is a :class:`ControlRecord`: the
fields the recording's ``/trms/control`` topic reads, which each kind fills with what it
means for it (its docstring says what) and leaves at zero otherwise.

Pure core: no I/O, no config. ``hil.build.controller`` maps the ``controller.<kind>``
section onto the constructors through :func:`build`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["ControlRecord", "Baseline", "DesignError", "build"]


def _rows(n: int) -> list[list[float]]:
    return [[0.0, 0.0] for _ in range(n)]


@dataclass
class ControlRecord:
    """A controller state with the fields the recording reads, shaped as ``hil.dobc``'s
    ``DobcState`` for the TRMS (three steps of two channels):

    ``z``, ``zbar``, ``eps``, ``xi``, ``v``, ``dhat`` three rows of two; ``vf`` two rows of
    two; ``u_requested`` the unsaturated input (V). The recording writes ``z[0..2]``,
    ``zbar[0..2]``, ``eps[0..2]``, ``xi[1]``, ``v[0]``, ``v[1]``, ``vf[0]``, ``vf[1]``,
    ``dhat[1]`` and ``u_requested``. ``pending`` is what :meth:`update` needs of the tick
    ``output`` computed (``None`` when no tick is half done). Subclasses add their own state.
    """

    z: list[list[float]] = field(default_factory=lambda: _rows(3))
    zbar: list[list[float]] = field(default_factory=lambda: _rows(3))
    eps: list[list[float]] = field(default_factory=lambda: _rows(3))
    xi: list[list[float]] = field(default_factory=lambda: _rows(3))
    v: list[list[float]] = field(default_factory=lambda: _rows(3))
    vf: list[list[float]] = field(default_factory=lambda: _rows(2))
    dhat: list[list[float]] = field(default_factory=lambda: _rows(3))
    u_requested: list[float] = field(default_factory=lambda: [0.0, 0.0])
    pending: tuple | None = None


class Baseline:
    """What every baseline shares: :meth:`step` is :meth:`output` then :meth:`update`, so the
    two ways of running a tick cannot part."""

    def output(self, st, t: float, x, xd, xd_dot, u_applied) -> list[float]:
        raise NotImplementedError

    def update(self, st) -> None:
        raise NotImplementedError

    def step(self, st, t: float, x, xd, xd_dot, u_applied) -> list[float]:
        """One control tick: :meth:`output` then :meth:`update`.

        Parameters
        ----------
        st : ControlRecord
            The controller's state; advanced to the next tick.
        t : float
            Time of this sample (s).
        x : sequence of float
            The estimated state ``(yaw, pitch, yaw_rate, pitch_rate, u_tail, u_main)``.
        xd, xd_dot : sequence of float
            The reference of ``(yaw, pitch)`` (rad) and its derivative (rad/s).
        u_applied : sequence of float
            The input in effect (V).

        Returns
        -------
        list of float
            ``[u_tail, u_main]`` (V), saturated at ``±params.input_limit_v``.
        """
        u = self.output(st, t, x, xd, xd_dot, u_applied)
        self.update(st)
        return u


class DesignError(ValueError):
    """A baseline that cannot be designed from its gains or weights.

    Parameters
    ----------
    gain : str
        The gain or weight to blame, as named in the ``controller.<kind>`` section.
    problem : str
        What is wrong, in a sentence.
    """

    def __init__(self, gain: str, problem: str):
        super().__init__(f"{gain}: {problem}")
        self.gain, self.problem = gain, problem


def build(kind: str, params, section: dict, sample_time_s: float):
    """The baseline ``kind`` (``pid`` or ``lqr``) for plant model ``params``
    (``hil.plant.TrmsParams``) with the gains of ``section`` (the resolved
    ``controller.<kind>`` mapping) at tick ``sample_time_s``.

    Raises
    ------
    ConfigError
        Naming ``controller.<kind>.<gain>`` when the design fails (:class:`DesignError`).
    """
    from hil.errors import ConfigError

    try:
        if kind == "pid":
            from hil.baselines.pid import PidController, PidGains

            return PidController(params, PidGains.from_section(section), sample_time_s)
        if kind == "lqr":
            from hil.baselines.lqr import LqrController, LqrWeights

            return LqrController(params, LqrWeights.from_section(section), sample_time_s)
    except DesignError as e:
        raise ConfigError(f"controller.{kind}.{e.gain}", e.problem) from None
    raise ValueError(f"no baseline {kind!r}: expected pid or lqr")
