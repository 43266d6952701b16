"""The TRMS plant as a device would see it: counts out, volts in, one tick at a time.

``TrmsPlantPort`` implements ``trms_link.device.PlantPort``: the in-process simulation and the
emulator device both drive the plant through it, which is what makes their samples identical
for the same config and seed. The plant it simulates is the config's true plant (``truth.*``
over ``plant.*``); the controller's side keeps the nominal model.
"""

from __future__ import annotations

from hil.config import Config
from hil.disturbances import Schedule
from hil.plant import TrmsParams, make_rhs, rk4_step
from hil.sensors import SensorModel

__all__ = ["TrmsPlantPort"]


class TrmsPlantPort:
    """One TRMS with its sensors, advanced in fixed ticks of ``sample_time_s``.

    Time is the tick count: disturbances switch on at ``tick * sample_time_s``.
    """

    def __init__(self, params: TrmsParams, sensors: SensorModel, schedule: Schedule,
                 x0: tuple[float, ...], sample_time_s: float, substeps: int = 1):
        self.params = params
        self._rhs = make_rhs(params)
        self.sensors = sensors
        self.schedule = schedule
        self.x0 = tuple(x0)
        self.Ts = sample_time_s
        self.substeps = substeps
        self.encoder_counts_per_rev = sensors.rig.counts_per_rev[0]
        self.tacho_rad_s_per_count = sensors.rig.rad_s_per_count[0]
        self._to_rotors = sensors.rig.volts_on_rotors  # the rig's output wiring
        self.voltage_limit_v = params.input_limit_v
        self.reset()

    @classmethod
    def from_config(cls, cfg: Config) -> TrmsPlantPort:
        """The simulated rig of ``cfg``: the true plant (``plant.*`` with ``truth.*`` laid
        over it, ``hil.build.truth_params``) with its own sensors, the scenario's disturbances
        and initial state. Without ``truth.*`` keys it is the model itself."""
        from hil import build

        return cls(build.truth_params(cfg), build.sensor_model(cfg, truth=True),
                   build.schedule(cfg), build.initial_state(cfg), cfg.sample_time_s,
                   cfg["plant.rk4_substeps"])

    def reset(self) -> None:
        """Power-on: initial state, tick 0, the noise sequence from its seed."""
        self.x = self.x0
        self.tick = 0
        self.sensors.reset()
        self._reading: tuple[int, int, int, int] | None = None

    def start(self) -> None:
        """ARM: the scenario starts (the emulated beam is released at its initial state, time
        0, noise from the seed), so a dry run's samples match ``hil simulate``'s."""
        self.reset()

    def read(self) -> tuple[int, int, int, int]:
        """``(enc_yaw, enc_pitch, tacho_tail, tacho_main)`` counts now."""
        reading = self._reading
        if reading is None:
            return self.sensors.read(self.x)
        self._reading = None
        return reading

    def advance(self, u_tail_v: float, u_main_v: float) -> None:
        """Integrate one tick with the input held (V, as the device applies it: the rig's
        output signs turn it into the rotors' voltages), and take the sensor reading at its end.

        Reading here rather than in the next :meth:`read` draws the same noise in the same
        order (a device reads once per tick, between advances), and keeps the sensor model
        off the host's round trip: an emulator advances after its SAMPLE has gone out.
        """
        u_tail_v, u_main_v = self._to_rotors(u_tail_v, u_main_v)
        self.x = rk4_step(self.x, u_tail_v, u_main_v, self.Ts, self._rhs,
                          self.schedule.active(self.tick * self.Ts), self.substeps)
        self.tick += 1
        self._reading = self.sensors.read(self.x)
