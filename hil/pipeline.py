"""The per-tick computation shared by every way of running: sample in → estimate → control
→ command out.

``simulate``, the real-time runner and replay all call ``ControlPipeline.tick`` with the
same inputs (the raw counts of a sample and the voltages in effect), so a recording of one
can be replayed bit for bit by another. No I/O, no allocation beyond small lists.
"""

from __future__ import annotations

from hil import build
from hil.config import Config
from hil.sensors import mv_to_volts, volts_to_mv

__all__ = ["ControlPipeline"]


class ControlPipeline:
    """Estimator + reference + controller for one run.

    After ``tick`` the attributes ``x_hat`` (estimate), ``ref`` (``yaw, pitch, yaw_dot,
    pitch_dot``), ``si`` (the sample in SI units), ``u`` (saturated controller output, V) and
    ``mv`` (the command for the wire, mV: the rig's output signs applied) describe that tick;
    ``u_eff`` is the input in effect from this sample on (V, the model's
    convention); ``ctl_state`` holds the controller's internals (z, zbar, eps, xi, v, vf, dhat).
    """

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.Ts = cfg.sample_time_s
        self.limit_v = cfg["plant.input_limit_v"]
        self.ideal = cfg["sensors.ideal"]
        self.rig = build.rig_map(cfg)
        self.reference = build.reference(cfg)
        self.controller = build.controller(cfg)
        self.estimator = build.estimator(cfg)
        self.ctl_state = self.controller.initial_state()
        self.est_state = self.estimator.initial_state()
        self.x_hat: list[float] = [0.0] * 6
        self.ref = (0.0, 0.0, 0.0, 0.0)
        self.si = (0.0, 0.0, 0.0, 0.0)
        self.u = [0.0, 0.0]
        self.mv = (0, 0)
        self.u_eff = (0.0, 0.0)
        self.last_k = -1

    def tick(self, k: int, counts: tuple[int, int, int, int], mv_in_effect: tuple[int, int],
             true_state: tuple[float, ...] | None = None,
             advance: bool = True) -> tuple[int, int]:
        """Compute the command (mV) answering sample ``k``.

        Parameters
        ----------
        k : int
            Tick index of the sample; the controller's clock is ``k * Ts``.
        counts : (int, int, int, int)
            ``enc_yaw, enc_pitch, tacho_tail, tacho_main`` as the device reported them (the
            rig map, ``hil.rig``, turns them into the model's angles and speeds).
        mv_in_effect : (int, int)
            The command on the outputs from this sample on (mV), as the device reported it.
        true_state : tuple, optional
            With ``sensors.ideal``, the plant's true state replaces the estimate.
        advance : bool
            ``False``: return the command before the controller's state advance, which
            :meth:`prepare` (or the next tick) does; the commands are the same either way.
        """
        t = k * self.Ts
        rig = self.rig
        si = rig.to_si(*counts)
        u_eff = rig.volts_from_wire(mv_in_effect[0], mv_in_effect[1])
        if self.ideal:
            if true_state is None:
                raise ValueError("sensors.ideal needs the true plant state (simulate only)")
            x = list(true_state)
        else:
            steps = k - self.last_k if self.last_k >= 0 else 1
            x = self.estimator.update(self.est_state, si[0], si[1], si[2], si[3], u_eff, steps)
        self.last_k = k
        ref = self.reference.at(t)
        ctl = self.controller
        u = (ctl.step if advance else ctl.output)(self.ctl_state, t, x, ref[:2], ref[2:], u_eff)
        lim = self.limit_v
        self.mv = rig.mv_to_wire(volts_to_mv(u[0], lim), volts_to_mv(u[1], lim))
        self.x_hat, self.ref, self.si, self.u, self.u_eff = x, ref, si, u, u_eff
        return self.mv

    def prepare(self) -> None:
        """Finish this tick and do what the next one can do ahead of its sample: the
        controller's state advance (after ``tick(..., advance=False)``) and the estimator's
        prediction. A loop calls this once its command is out; ``tick`` works without it and
        gives the same result."""
        self.controller.update(self.ctl_state)
        if not self.ideal:
            self.estimator.predict(self.est_state)

    def trace_row(self, k: int, measured) -> tuple[float, ...]:
        """This tick's row of a trace, in :data:`hil.report.TRACE_COLUMNS` order: time (s),
        reference, ``measured`` angles (``measured[0]``, ``[1]``: the sample's, or the true
        state's with ``sensors.ideal``; rad), requested input and command sent (V)."""
        ref, req, mv = self.ref, self.ctl_state.u_requested, self.mv
        return (k * self.Ts, ref[0], ref[1], measured[0], measured[1], req[0], req[1],
                mv_to_volts(mv[0]), mv_to_volts(mv[1]))
