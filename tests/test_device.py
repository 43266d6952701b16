"""The device core against docs/protocol.md, on an injected clock (no sleeps)."""

from __future__ import annotations

import math
import random

import pytest

from trms_link.codec import (
    ARM_CLEAR_FAULTS,
    SCHEMA_HASH,
    TO_HOST,
    Ack,
    Arm,
    Command,
    ConfigReport,
    Configure,
    Deframer,
    DeviceState,
    DeviceStatus,
    Disarm,
    ErrorCode,
    Fault,
    GetStatus,
    Hello,
    Identify,
    Mode,
    MsgType,
    Nack,
    Ping,
    Pong,
    ResetCause,
    Sample,
    Status,
    encode,
    encode_frame,
)
from trms_link.device import DeviceCore
from trms_link.integrator_plant import IntegratorPlant

S = 0x5E55_1011


class Rig:
    """A device core on an injected clock (µs), and a receiver for what it sends."""

    def __init__(self, lockstep: bool = False, plant=None, boot_us: int = 0, **options):
        self.plant = plant if plant is not None else IntegratorPlant()
        self.device = DeviceCore(self.plant, lockstep=lockstep, **options)
        self.rx = Deframer(TO_HOST)
        self.now = boot_us
        self.seq = 100
        self.announcement = self.device.boot(boot_us)

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFFFF
        return self.seq

    def send(self, msg, at: int | None = None) -> list:
        if at is not None:
            self.now = at
        return self.rx.feed(self.device.receive(encode(msg), self.now))

    def at(self, t_us: int) -> list:
        self.now = t_us
        return self.rx.feed(self.device.poll(t_us))

    def hello(self, session: int = S, major: int = 1, minor: int = 0,
              schema: int = SCHEMA_HASH) -> list:
        return self.send(Hello(self.next_seq(), major, minor, session, schema))

    def configure(self, period: int = 1000, watchdog: int = 0, limit: int = 0,
                  session: int = S) -> list:
        return self.send(Configure(self.next_seq(), session, period, watchdog, limit))

    def arm(self, flags: int = 0, session: int = S) -> list:
        return self.send(Arm(self.next_seq(), session, flags))

    def command(self, ref: int, tail: int, main: int, seq: int | None = None,
                session: int = S, at: int | None = None) -> list:
        return self.send(Command(self.next_seq() if seq is None else seq, session, ref,
                                 tail, main), at)

    def ready(self, **configure) -> list:
        assert only(self.hello(), Identify).result == ErrorCode.OK
        return self.configure(**configure)

    def armed(self, **configure) -> None:
        self.ready(**configure)
        assert isinstance(only(self.arm(), Ack), Ack)


def only(msgs: list, cls: type):
    (msg,) = [m for m in msgs if type(m) is cls]
    return msg


def samples(msgs: list) -> list[Sample]:
    return [m for m in msgs if type(m) is Sample]


def bits(status: int) -> Status:
    return Status(status)


# --- boot and handshake ------------------------------------------------------------------


def test_boots_disarmed_at_zero_volts_and_announces_itself():
    rig = Rig(boot_us=7_000_000)
    assert rig.announcement.startswith(b"\0")
    (ident,) = rig.rx.feed(rig.announcement)
    assert type(ident) is Identify
    assert (ident.result, ident.session, ident.state, ident.reset_cause) == (
        ErrorCode.OK, 0, DeviceState.IDLE, ResetCause.POWER_ON)
    assert rig.device.outputs_mv == (0, 0) and rig.device.state is DeviceState.IDLE
    assert rig.device.next_deadline_us() is None
    assert rig.at(9_000_000) == []  # nothing streams before a session is configured


def test_hello_opens_a_session():
    rig = Rig()
    ident = only(rig.hello(), Identify)
    assert (ident.result, ident.session, ident.state) == (ErrorCode.OK, S, DeviceState.OPEN)
    assert (ident.proto_major, ident.proto_minor, ident.schema_hash) == (1, 0, SCHEMA_HASH)


@pytest.mark.parametrize("major, minor, schema, session, code", [
    (2, 0, SCHEMA_HASH, 0x77, ErrorCode.VERSION_MISMATCH),
    (0, 9, SCHEMA_HASH, 0x77, ErrorCode.VERSION_MISMATCH),
    (1, 0, SCHEMA_HASH ^ 1, 0x77, ErrorCode.SCHEMA_MISMATCH),
    (1, 0, SCHEMA_HASH, 0, ErrorCode.BAD_VALUE),
])
def test_incompatible_hello_is_refused_and_changes_nothing(major, minor, schema, session, code):
    rig = Rig()
    rig.ready()
    ident = only(rig.hello(session, major, minor, schema), Identify)
    assert (ident.result, ident.session) == (code, 0)
    assert (ident.proto_major, ident.schema_hash) == (1, SCHEMA_HASH)  # the device's own
    assert rig.device.session == S and rig.device.state is DeviceState.READY
    assert samples(rig.at(1000))  # the open session still streams


def test_another_minor_version_is_accepted_whatever_its_schema_hash():
    rig = Rig()
    assert only(rig.hello(minor=7, schema=0xDEADBEEF), Identify).result == ErrorCode.OK


# --- configure -----------------------------------------------------------------------------


def test_configure_applies_defaults_reports_scales_and_starts_streaming():
    rig = Rig()
    rig.hello()
    got = rig.configure(period=0)
    report, first = got
    assert type(report) is ConfigReport and type(first) is Sample
    assert report == ConfigReport(report.seq, S, 1000, 20_000, 2500, Mode.FREE_RUN, 1,
                                  4096, 4096, 100_000_000, 100_000_000)
    assert (first.seq, first.t_us, first.u_tail_mv, first.u_main_mv) == (0, 0, 0, 0)
    assert bits(first.status) == Status.CONFIGURED
    assert [(s.seq, s.t_us) for s in samples(rig.at(3000))] == [
        (1, 1000), (2, 2000), (3, 3000)]


@pytest.mark.parametrize("period, watchdog, session, code", [
    (50, 0, S, ErrorCode.BAD_VALUE),            # below min_tick_period_us
    (2_000_000, 0, S, ErrorCode.BAD_VALUE),     # above max_tick_period_us
    (1000, 1999, S, ErrorCode.BAD_VALUE),       # watchdog shorter than 2 ticks
    (1000, 20_000_000, S, ErrorCode.BAD_VALUE),  # watchdog longer than 10 s
    (1000, 0, S + 1, ErrorCode.BAD_SESSION),
])
def test_configure_out_of_range_is_refused(period, watchdog, session, code):
    rig = Rig()
    rig.hello()
    nack = only(rig.configure(period, watchdog, session=session), Nack)
    assert (nack.ref_type, nack.ref_seq, nack.code) == (MsgType.CONFIGURE, rig.seq, code)
    assert rig.device.state is DeviceState.OPEN and rig.at(5000) == []


def test_configure_before_any_session_is_a_bad_session():
    rig = Rig()
    assert only(rig.configure(session=0), Nack).code == ErrorCode.BAD_SESSION


def test_voltage_limit_above_the_device_maximum_is_lowered():
    rig = Rig()
    rig.hello()
    assert only(rig.configure(limit=9000), ConfigReport).voltage_limit_mv == 2500


def test_configure_while_armed_is_refused():
    rig = Rig()
    rig.armed()
    assert only(rig.configure(), Nack).code == ErrorCode.BAD_STATE


def test_configure_again_restarts_the_tick_clock():
    rig = Rig()
    rig.ready()
    rig.at(2000)
    got = rig.send(Configure(rig.next_seq(), S, 2000, 0, 0), at=2500)
    assert only(got, ConfigReport).tick_period_us == 2000
    assert [(s.seq, s.t_us) for s in samples(got)] == [(3, 2500)]
    assert [(s.seq, s.t_us) for s in samples(rig.at(6500))] == [(4, 4500), (5, 6500)]


# --- arm, commands, timing -------------------------------------------------------------------


def test_arm_needs_a_configured_session():
    rig = Rig()
    rig.hello()
    assert only(rig.arm(), Nack).code == ErrorCode.NOT_CONFIGURED
    assert only(rig.arm(session=S + 1), Nack).code == ErrorCode.BAD_SESSION


def test_commands_are_refused_unless_armed_in_the_session():
    rig = Rig()
    rig.ready()
    assert only(rig.command(0, 100, 100), Nack).code == ErrorCode.BAD_STATE
    rig.arm()
    assert only(rig.command(0, 100, 100, session=S + 1), Nack).code == ErrorCode.BAD_SESSION


def test_a_command_takes_effect_one_tick_later():
    rig = Rig()
    rig.ready()
    rig.arm()
    s1 = only(rig.at(1000), Sample)
    assert bits(s1.status) & Status.ARMED and s1.u_tail_mv == 0
    assert rig.command(s1.seq, 1000, -800, at=1200) == []  # accepted: no reply
    cmd_seq = rig.seq
    s2 = only(rig.at(2000), Sample)
    assert (s2.cmd_seq, s2.u_tail_mv, s2.u_main_mv) == (cmd_seq, 1000, -800)
    assert not bits(s2.status) & Status.STALE
    s3 = only(rig.at(3000), Sample)  # the plant had 1 V on the tail during tick 2
    assert (s3.tacho_tail, s3.tacho_main) == (1000, -800)


def test_without_a_new_command_the_last_one_holds_and_the_tick_is_stale():
    rig = Rig()
    rig.armed()
    rig.command(0, 500, 600, at=300)
    seq = rig.seq
    s1 = only(rig.at(1000), Sample)
    s2 = only(rig.at(2000), Sample)
    assert not bits(s1.status) & Status.STALE
    assert bits(s2.status) & Status.STALE and (s2.cmd_seq, s2.u_tail_mv) == (seq, 500)
    # A command that arrives exactly at a boundary was not received before it: one tick later.
    got = rig.command(s2.seq, 700, 700, at=3000)
    assert only(got, Sample).u_tail_mv == 500
    assert only(rig.at(4000), Sample).u_tail_mv == 700


def test_commands_beyond_the_limit_are_clamped_and_flagged():
    rig = Rig()
    rig.armed(limit=1500)
    rig.command(0, 2000, -3000, at=100)
    s = only(rig.at(1000), Sample)
    assert (s.u_tail_mv, s.u_main_mv) == (1500, -1500) and bits(s.status) & Status.CLAMPED
    rig.command(s.seq, 1500, -1500, at=1100)
    assert not bits(only(rig.at(2000), Sample).status) & Status.CLAMPED


def test_command_seq_wraps_around():
    rig = Rig()
    rig.ready()
    rig.seq = 0xFFFD
    rig.arm()  # seq 0xFFFE
    for _ in range(3):  # 0xFFFF, 0x0000, 0x0001
        assert rig.command(0, 10, 10) == []
    assert rig.command(0, 10, 10, seq=0xFFFF)[0].code == ErrorCode.STALE_SEQ


def test_disarm_is_honoured_without_a_session_and_zeroes_the_outputs():
    rig = Rig()
    rig.armed()
    rig.command(0, 900, 900, at=100)
    assert only(rig.at(1000), Sample).u_tail_mv == 900
    ack = only(rig.send(Disarm(rig.next_seq()), at=1100), Ack)
    assert (ack.ref_type, ack.ref_seq) == (MsgType.DISARM, rig.seq)
    s = only(rig.at(2000), Sample)
    assert (s.u_tail_mv, s.u_main_mv) == (0, 0) and not bits(s.status) & Status.ARMED
    assert rig.device.state is DeviceState.READY
    assert only(rig.command(s.seq, 1, 1), Nack).code == ErrorCode.BAD_STATE


def test_a_new_hello_disarms_and_stops_streaming():
    rig = Rig()
    rig.armed()
    rig.command(0, 900, 900, at=100)
    assert only(rig.hello(session=S + 5), Identify).session == S + 5
    assert rig.device.outputs_mv == (0, 0) and rig.device.state is DeviceState.OPEN
    assert rig.at(10_000) == []
    assert only(rig.command(0, 1, 1), Nack).code == ErrorCode.BAD_SESSION


# --- watchdog --------------------------------------------------------------------------------


def watchdog_rig(lockstep: bool = False) -> Rig:
    rig = Rig(lockstep=lockstep)
    rig.armed(watchdog=5000)
    rig.command(0, 800, 800, at=1200 if not lockstep else 0)
    return rig


def test_watchdog_zeroes_the_outputs_within_one_tick_latches_and_keeps_streaming():
    rig = watchdog_rig()
    got = rig.at(6000)  # last feed at 1200: 6000 - 1200 < 5000
    assert all(bits(s.status) & Status.ARMED for s in samples(got))
    got = rig.at(7000)  # 7000 - 1200 >= 5000: this tick is already at 0 V
    status, s = got
    assert type(status) is DeviceStatus and status.faults == Fault.WATCHDOG
    assert status.state == DeviceState.READY
    assert (s.u_tail_mv, s.u_main_mv) == (0, 0)
    assert bits(s.status) & (Status.FAULT | Status.WATCHDOG | Status.ARMED) == (
        Status.FAULT | Status.WATCHDOG)
    later = samples(rig.at(10_000))
    assert len(later) == 3 and all(bits(x.status) & Status.FAULT for x in later)
    assert rig.device.faults == Fault.WATCHDOG and rig.device.outputs_mv == (0, 0)


def test_watchdog_expires_at_the_first_tick_a_full_timeout_after_the_last_feed():
    rig = Rig()
    rig.ready(watchdog=5000)
    rig.at(1000)
    rig.arm()  # received at 1000, after tick 1: the last feed
    assert all(bits(s.status) & Status.ARMED for s in samples(rig.at(5000)))
    status, s = rig.at(6000)  # 6000 - 1000 = 5000: expired, this tick at 0 V
    assert type(status) is DeviceStatus and bits(s.status) & Status.WATCHDOG


def test_latched_watchdog_refuses_commands_until_arm_with_clear_faults():
    rig = watchdog_rig()
    rig.at(7000)
    assert only(rig.command(6, 100, 100), Nack).code == ErrorCode.FAULT_LATCHED
    assert only(rig.arm(), Nack).code == ErrorCode.FAULT_LATCHED
    assert bits(only(rig.at(8000), Sample).status) & Status.FAULT  # still latched
    assert type(only(rig.arm(flags=ARM_CLEAR_FAULTS), Ack)) is Ack
    assert rig.device.faults == 0
    assert rig.command(8, 300, 300, at=8100) == []
    s = only(rig.at(9000), Sample)
    assert bits(s.status) & (Status.ARMED | Status.FAULT) == Status.ARMED
    assert s.u_tail_mv == 300


def test_only_newer_commands_of_the_session_feed_the_watchdog():
    rig = watchdog_rig()
    fed_seq = rig.seq
    for t in range(1300, 6200, 250):  # everything but a valid command, every 250 µs
        kind = (t // 250) % 4
        if kind == 0:
            reply = rig.command(0, 1, 1, seq=fed_seq, at=t)  # a duplicate
            assert only(reply, Nack).code == ErrorCode.STALE_SEQ
        elif kind == 1:
            reply = rig.command(0, 1, 1, seq=(fed_seq - 3) & 0xFFFF, at=t)  # a late one
            assert only(reply, Nack).code == ErrorCode.STALE_SEQ
        elif kind == 2:
            assert only(rig.command(0, 1, 1, session=S ^ 0xFF, at=t), Nack).code == \
                ErrorCode.BAD_SESSION
        else:
            assert type(only(rig.send(Ping(rig.next_seq(), t), at=t), Pong)) is Pong
    # The same expiry as with silence: the first tick at least 5 ms after the last feed.
    assert rig.device.faults == 0
    assert type(rig.at(7000)[0]) is DeviceStatus and rig.device.faults == Fault.WATCHDOG


def test_lockstep_watchdog_fires_on_wall_clock_silence():
    rig = watchdog_rig(lockstep=True)  # last feed at wall time 0
    assert rig.device.next_deadline_us() == 5000
    assert rig.at(4999) == []
    status, s = rig.at(5000)
    assert type(status) is DeviceStatus and status.faults == Fault.WATCHDOG
    assert bits(s.status) & Status.FAULT and (s.u_tail_mv, s.u_main_mv) == (0, 0)
    assert len(samples(rig.at(7000))) == 2  # not armed: streams on the clock, fault shown


# --- lockstep --------------------------------------------------------------------------------


def test_lockstep_ticks_only_when_the_answering_command_arrives():
    rig = Rig(lockstep=True)
    rig.armed()
    assert rig.at(15_000) == []  # armed: waits for the host, whatever the clock says
    (s1,) = rig.command(0, 400, 400, at=15_000)
    assert (s1.seq, s1.t_us, s1.u_tail_mv) == (1, 1000, 400)  # simulated time
    assert rig.command(0, 500, 500, at=15_010) == []  # answers an older sample: no tick
    (s2,) = rig.command(1, 600, 600, at=15_020)
    assert (s2.seq, s2.t_us, s2.u_tail_mv) == (2, 2000, 600)
    assert bits(s2.status) & Status.LOCKSTEP and not bits(s2.status) & Status.STALE


def test_lockstep_streams_on_the_clock_while_disarmed():
    rig = Rig(lockstep=True)
    rig.ready()
    assert [s.seq for s in samples(rig.at(5000))] == [1, 2, 3, 4, 5]


def test_lockstep_run_is_deterministic_whatever_the_host_timing():
    def run(delays: random.Random | None) -> list:
        rig = Rig(lockstep=True)
        rig.armed()
        out, last, pitch, t = [], 0, 0, 0
        for _ in range(300):
            t += delays.randint(0, 15_000) if delays else 0  # within the 20 ms watchdog
            (s,) = rig.command(last, 100, 2000 - 3 * pitch, at=t)  # a P law on the pitch
            out.append(s)
            last, pitch = s.seq, s.enc_pitch
        return out

    assert run(None) == run(random.Random(3))


# --- readings, status, clock ----------------------------------------------------------------


class WildPlant(IntegratorPlant):
    def read(self) -> tuple[int, int, int, int]:
        return 2**31 + 5, -(2**31) - 5, 40_000, -40_000


def test_readings_that_do_not_fit_saturate_and_are_flagged():
    rig = Rig(plant=WildPlant())
    rig.hello()
    s = only(rig.configure(), Sample)
    assert (s.enc_yaw, s.enc_pitch, s.tacho_tail, s.tacho_main) == (
        2**31 - 1, -(2**31 - 1), 32767, -32767)
    assert bits(s.status) & Status.SENSOR_RANGE
    assert not bits(only(Rig().ready(), Sample).status) & Status.SENSOR_RANGE


def test_status_counts_bad_and_wrong_direction_frames_without_answering_them():
    rig = Rig()
    rig.ready()
    junk = b"\x05\x01\x00" + encode_frame(0x05, 1, b"\x00") + encode(Sample(*range(10)))
    assert rig.rx.feed(rig.device.receive(junk, 0)) == []
    st = only(rig.send(GetStatus(rig.next_seq())), DeviceStatus)
    assert (st.err_cobs, st.err_length, st.err_unknown, st.err_crc) == (1, 1, 1, 0)
    assert (st.state, st.session, st.faults) == (DeviceState.READY, S, 0)
    assert st.rx_frames == 3  # HELLO, CONFIGURE, GET_STATUS


def test_ping_answers_with_device_time_without_a_session():
    rig = Rig(boot_us=1_000_000)
    pong = only(rig.send(Ping(rig.next_seq(), 0xABCDEF), at=1_250_000), Pong)
    assert (pong.nonce, pong.t_us) == (0xABCDEF, 250_000)


def test_device_time_never_goes_back():
    rig = Rig()
    rig.at(5000)
    assert only(rig.send(Ping(rig.next_seq(), 1), at=3000), Pong).t_us == 5000


def test_the_core_must_be_booted_first():
    device = DeviceCore(IntegratorPlant())
    with pytest.raises(RuntimeError, match="boot"):
        device.poll(0)


@pytest.mark.parametrize("change, match", [
    ({"tacho_rad_s_per_count": 5.0}, "tacho"),
    ({"encoder_counts_per_rev": 0}, "encoder"),
    ({"voltage_limit_v": 0.0}, "voltage"),
])
def test_a_plant_the_config_report_cannot_describe_is_refused(change, match):
    plant = IntegratorPlant(**change)
    with pytest.raises(ValueError, match=match):
        DeviceCore(plant)


def test_tick_period_bounds_must_make_sense():
    with pytest.raises(ValueError, match="tick periods"):
        DeviceCore(IntegratorPlant(), min_tick_period_us=2000, max_tick_period_us=1000)


@pytest.mark.parametrize("late_us", [600, 2500])
def test_an_emulator_scheduled_late_slips_its_clock_instead_of_bursting(late_us):
    """A rig's timer is never late; an emulator process can be. Without slipping, a device
    polled late sends every overdue tick at once; slipping, it ticks once, now, the next
    tick a whole period later, and counts the slip."""
    burst, slipping = Rig(), Rig(slip_when_late=True)
    for rig in (burst, slipping):
        rig.ready()
        rig.arm()
        assert len(samples(rig.at(1000))) == 1
    due = 2000
    late = samples(burst.at(due + late_us))
    assert len(late) == 1 + late_us // 1000  # every overdue tick, back to back
    late = samples(slipping.at(due + late_us))
    assert len(late) == 1 and late[0].t_us == due + late_us
    assert slipping.device.slips == 1 and slipping.device.slipped_us == late_us
    assert samples(slipping.at(due + late_us + 999)) == []
    (nxt,) = samples(slipping.at(due + late_us + 1000))
    assert nxt.seq == (late[0].seq + 1) & 0xFFFF and nxt.t_us == due + late_us + 1000
    # A little late (under half a period) is not a slip: the tick keeps its time.
    (on,) = samples(slipping.at(due + late_us + 2000 + 400))
    assert on.t_us == due + late_us + 2000 and slipping.device.slips == 1


# --- the loose ends of protocol.md, pinned -------------------------------------------------


class FixedPlant(IntegratorPlant):
    """Reads the same raw counts whatever happens (a rig standing still)."""

    def read(self) -> tuple[int, int, int, int]:
        return -5, 427, -3, 7


def test_the_device_reports_raw_counts_and_never_rezeroes_them():
    """§5: the device applies no sign and no offset, and only a boot restarts the counts;
    HELLO, CONFIGURE, ARM and DISARM leave them alone."""
    rig = Rig(plant=FixedPlant())
    s = only(rig.ready(), Sample)
    assert (s.enc_yaw, s.enc_pitch, s.tacho_tail, s.tacho_main) == (-5, 427, -3, 7)
    rig = Rig(plant=IntegratorPlant(gain_rad_s2_per_v=100.0))
    rig.armed()
    for t in range(1000, 40_000, 1000):  # drive the integrator away from 0
        rig.command(only(rig.at(t), Sample).seq, 2500, -2500, at=t + 100)
    moved = rig.plant.read()
    assert moved[0] > 0 > moved[1]
    rig.send(Disarm(rig.next_seq()), at=40_100)
    rig.at(41_000)  # at 0 V the integrator coasts on: compare with its reading of the moment
    rig.hello(session=S + 1)
    s = only(rig.send(Configure(rig.next_seq(), S + 1, 1000, 0, 0), at=41_100), Sample)
    assert (s.enc_yaw, s.enc_pitch) == rig.plant.read()[:2] and s.enc_yaw > moved[0]
    rig.send(Arm(rig.next_seq(), S + 1, 0), at=41_200)
    s = only(rig.at(42_100), Sample)
    assert bits(s.status) & Status.ARMED
    assert (s.enc_yaw, s.enc_pitch) == rig.plant.read()[:2] and s.enc_yaw > moved[0]


def test_emulated_encoders_round_to_the_nearest_count_half_to_even():
    """§5: the emulator's count is round(angle × counts_per_rev / 2π), halves to even: within
    ½ count of the angle, where a real encoder is within 1."""
    from hil import build
    from hil.build import load_config

    cfg = load_config(None, ["sensors.tacho_noise_rad_s=0"])  # the emulator's sensors
    assert cfg["sensors.encoder_counts_per_rev"] == 4096
    model = build.sensor_model(cfg)
    per_rad = 4096 / (2 * math.pi)
    halves = [0.5, 1.5, 2.5, -0.5, -1.5, -2.5, 100.5, 101.5]
    expected = [0, 2, 2, 0, -2, -2, 100, 102]
    for half, want in zip(halves, expected, strict=True):
        angle = half / per_rad
        assert angle * per_rad == half  # exactly a half: the rounding rule decides
        assert model.read((angle, angle, 0.0, 0.0, 0.0, 0.0))[:2] == (want, want)
    rng = random.Random(1)
    for _ in range(1000):
        angle = rng.uniform(-7.0, 7.0)
        assert abs(model.read((angle, 0.0, 0.0, 0.0, 0.0, 0.0))[0] - angle * per_rad) <= 0.5


def test_cmd_seq_is_zero_until_the_first_arm_and_holds_the_last_accepted_while_disarmed():
    """§5 SAMPLE.cmd_seq: 0 before the session's first ARM; the ARM's seq, then each accepted
    COMMAND's; unchanged by DISARM and by a watchdog fault; 0 again after a HELLO."""
    rig = Rig()
    rig.ready(watchdog=5000)
    assert {s.cmd_seq for s in samples(rig.at(2000))} == {0}
    rig.arm()
    arm_seq = rig.seq
    assert only(rig.at(3000), Sample).cmd_seq == arm_seq
    rig.command(2, 100, 100, at=3100)
    cmd_seq = rig.seq
    assert only(rig.at(4000), Sample).cmd_seq == cmd_seq
    rig.send(Disarm(rig.next_seq()), at=4100)
    s = only(rig.at(5000), Sample)
    assert (s.cmd_seq, s.u_tail_mv) == (cmd_seq, 0) and not bits(s.status) & Status.ARMED
    assert only(rig.command(s.seq, 1, 1, at=5100), Nack).code == ErrorCode.BAD_STATE
    assert only(rig.at(6000), Sample).cmd_seq == cmd_seq  # a refused command changes nothing
    rig.arm()
    rearm_seq = rig.seq
    rig.command(5, 200, 200, at=6100)
    last = rig.seq
    got = rig.at(12_000)  # no command since 6100: the watchdog fires at 12000
    assert type(got[-2]) is DeviceStatus
    assert [s.cmd_seq for s in samples(got)] == [last] * 6 and rearm_seq != last
    assert only(rig.at(13_000), Sample).cmd_seq == last
    rig.hello()
    assert only(rig.configure(), Sample).cmd_seq == 0


def test_the_arm_is_not_a_fresh_command_for_the_stale_bit():
    """§6.3: STALE means no COMMAND accepted since the previous tick, and the ARM is not a
    COMMAND. A COMMAND sent right after the ARM makes the first armed tick fresh."""
    rig = Rig()
    rig.ready()
    rig.arm()
    first = only(rig.at(1000), Sample)
    assert bits(first.status) & (Status.ARMED | Status.STALE) == Status.ARMED | Status.STALE
    assert only(rig.send(GetStatus(rig.next_seq())), DeviceStatus).stale_ticks == 1
    rig = Rig()
    rig.ready()
    rig.arm()
    assert rig.command(0, 300, 300) == []  # answers the last unarmed sample: accepted
    first = only(rig.at(1000), Sample)
    assert not bits(first.status) & Status.STALE and first.u_tail_mv == 300
    assert only(rig.send(GetStatus(rig.next_seq())), DeviceStatus).stale_ticks == 0


def test_of_two_commands_in_one_tick_the_later_replaces_the_earlier():
    """§8.3: both are accepted (no NACK), the later one takes effect and shows in cmd_seq; a
    command older than the pending one is refused even though it is newer than the one in
    effect."""
    rig = Rig()
    rig.armed()
    rig.command(0, 50, 50, at=100)
    in_effect = rig.seq
    s1 = only(rig.at(1000), Sample)
    assert s1.cmd_seq == in_effect
    rig.seq += 1  # leave a gap: a command between the two that arrives last
    assert rig.command(s1.seq, 100, 100, at=1100) == []
    first = rig.seq
    assert rig.command(s1.seq, 200, 200, at=1200) == []
    second = rig.seq
    late = (first - 1) & 0xFFFF  # newer than the one in effect, older than the pending one
    assert only(rig.command(s1.seq, 900, 900, seq=late, at=1300), Nack).code == \
        ErrorCode.STALE_SEQ
    s2 = only(rig.at(2000), Sample)
    assert (s2.cmd_seq, s2.u_tail_mv, s2.u_main_mv) == (second, 200, 200)
    assert not bits(s2.status) & Status.STALE


@pytest.mark.parametrize("session, armed, period, code", [
    (S + 1, True, 50, ErrorCode.BAD_SESSION),   # every check fails: the session is first
    (S, True, 50, ErrorCode.BAD_STATE),         # armed, and a bad period: armed is second
    (S, False, 50, ErrorCode.BAD_VALUE),
])
def test_configure_checks_session_then_armed_then_values(session, armed, period, code):
    rig = Rig()
    if armed:
        rig.armed()
    else:
        rig.ready()
    got = rig.configure(period, watchdog=1, session=session)  # the watchdog is bad too
    assert [m.code for m in got] == [code]  # one NACK, the first check that fails
    assert rig.device.state is (DeviceState.ARMED if armed else DeviceState.READY)


def test_a_refused_configure_changes_nothing_and_a_faulted_device_accepts_one():
    rig = Rig()
    rig.ready(period=1000, watchdog=5000)
    assert only(rig.configure(period=2000, watchdog=1000), Nack).code == ErrorCode.BAD_VALUE
    assert [s.t_us for s in samples(rig.at(3000))] == [1000, 2000, 3000]  # still 1 ms
    rig.arm()
    rig.at(9000)  # the watchdog fired at 8000
    assert rig.device.faults == Fault.WATCHDOG
    report = only(rig.configure(period=2000, watchdog=8000), ConfigReport)
    assert report.tick_period_us == 2000 and rig.device.faults == Fault.WATCHDOG


def test_free_run_t_us_starts_at_the_configure_and_the_arm_does_not_move_it():
    """§7.4: tick 0 at the time the CONFIGURE was handled, then one period per tick; the
    ARM changes neither the tick counter nor the grid."""
    rig = Rig(boot_us=1_000_000)
    rig.hello()
    first = only(rig.send(Configure(rig.next_seq(), S, 1000, 0, 0), at=1_002_500), Sample)
    assert (first.seq, first.t_us) == (0, 2500)
    got = rig.send(Arm(rig.next_seq(), S, 0), at=1_004_900)  # the due ticks run first
    got += rig.at(1_005_500)
    assert [(s.seq, s.t_us, bool(bits(s.status) & Status.ARMED)) for s in samples(got)] == [
        (1, 3500, False), (2, 4500, False), (3, 5500, True)]


def test_lockstep_t_us_is_simulated_from_the_configure_on_and_never_goes_back():
    """§7.3, §7.4: t_us grows by exactly one period per tick, on the clock while disarmed and
    on commands while armed, however long the ARM took; a new CONFIGURE restarts no later
    than one period after the last sample."""
    rig = Rig(lockstep=True)
    rig.hello()
    first = only(rig.send(Configure(rig.next_seq(), S, 1000, 0, 0), at=2500), Sample)
    assert (first.seq, first.t_us) == (0, 2500)
    assert [(s.seq, s.t_us) for s in samples(rig.at(5600))] == [
        (1, 3500), (2, 4500), (3, 5500)]
    rig.arm()
    assert rig.at(9000) == []  # armed: waits for the command answering SAMPLE 3
    ts = []
    last = 3
    for _ in range(10):  # ten ticks at wall time 9000: simulated time runs ahead
        (s,) = rig.command(last, 0, 0, at=9000)
        ts.append(s.t_us)
        last = s.seq
    assert ts == list(range(6500, 16_500, 1000))
    rig.send(Disarm(rig.next_seq()), at=9050)
    again = only(rig.send(Configure(rig.next_seq(), S, 1000, 0, 0), at=9100), Sample)
    assert (again.seq, again.t_us) == (14, 16_500)  # not 9100: t_us never goes back
    assert [s.t_us for s in samples(rig.at(11_100))] == [17_500, 18_500]


@pytest.mark.parametrize("lockstep", [False, True])
def test_on_watchdog_expiry_the_status_goes_out_before_the_sample(lockstep):
    """§9: the unsolicited STATUS comes first on the wire, then the expiry tick's SAMPLE
    (0 V, FAULT and WATCHDOG set); STATUS.ticks is that tick's number."""
    rig = watchdog_rig(lockstep=lockstep)
    data = b""
    for t in range(1000, 8000, 1000):
        data += rig.device.poll(t)
        if DeviceStatus in {type(m) for m in Deframer(TO_HOST).feed(data)}:
            break
    frames = [f for f in data.split(b"\0") if f]
    kinds = [type(m) for f in frames for m in Deframer(TO_HOST).feed(f + b"\0")]
    at = kinds.index(DeviceStatus)
    assert kinds[at + 1:] == [Sample]  # the expiry tick's SAMPLE follows, last
    status, sample = Deframer(TO_HOST).feed(frames[at] + b"\0" + frames[at + 1] + b"\0")
    assert status.ticks & 0xFFFF == sample.seq and status.state == DeviceState.READY
    assert bits(status.status) & (Status.ARMED | Status.FAULT | Status.WATCHDOG) == (
        Status.FAULT | Status.WATCHDOG)
    assert (sample.u_tail_mv, sample.u_main_mv) == (0, 0)
    assert bits(sample.status) & Status.WATCHDOG


def test_rx_frames_counts_every_intact_frame_nacked_or_not():
    """§5 STATUS: rx_frames counts the frames that pass the receive checks, whatever the
    device does with them; NACKed ones count in rx_frames and in nacks."""
    rig = Rig()
    rig.ready()  # HELLO, CONFIGURE
    rig.command(0, 1, 1)  # NACK BAD_STATE
    rig.configure(period=5)  # NACK BAD_VALUE
    rig.send(Ping(rig.next_seq(), 1))
    rig.device.receive(b"\0\0\0", 0)  # empty frames: nothing
    st = only(rig.send(GetStatus(rig.next_seq())), DeviceStatus)
    assert (st.rx_frames, st.nacks, st.err_cobs + st.err_length + st.err_crc) == (6, 2, 0)


def test_status_counters_wrap_modulo_2_32():
    """§5 STATUS: every counter is a u32 that wraps, as a firmware's does; the emulator must
    not fail to encode its STATUS after 2^32 frames (49 days at 1 kHz)."""
    rig = Rig()
    rig.ready()
    c = rig.device.counters
    c.frames, c.crc = 2**32 + 5, 2**32 + 1
    st = only(rig.send(GetStatus(rig.next_seq())), DeviceStatus)
    assert (st.rx_frames, st.err_crc) == (6, 1)
