"""One test per fake-device fault, showing the behaviour docs/protocol.md § 13 promises."""

from __future__ import annotations

import pytest

from trms_link.codec import (
    TO_HOST,
    Deframer,
    DeviceState,
    ErrorCode,
    Identify,
    Nack,
    ResetCause,
    Sample,
    Status,
)
from trms_link.fake import FakeDevice, Faults, parse_faults
from trms_link.host import HostSession, LinkState
from trms_link.integrator_plant import IntegratorPlant

S = 0xFA4E
TICKS = 2000
TOTAL = TICKS + 11  # samples 0 .. TICKS + 10


class Bench:
    """A fake device and a host session on an injected clock (µs).

    Every byte the device sends also goes to ``raw``, a list of what arrived in arrival order
    (decoded by a plain deframer, so duplicates and reordering stay visible).
    """

    def __init__(self, faults: Faults | None = None, lockstep: bool = False):
        self.fake = FakeDevice(IntegratorPlant(), faults, lockstep=lockstep)
        self.host = HostSession(S)
        self.deframer = Deframer(TO_HOST)
        self.raw: list = []
        self.now = 0
        self._rx(self.fake.boot(0))

    def _rx(self, data: bytes) -> list:
        self.raw += self.deframer.feed(data)
        return self.host.feed(data)

    def send(self, data: bytes) -> list:
        return self._rx(self.fake.receive(data, self.now))

    def run_to(self, t_us: int, answer: tuple[int, int] | None = None) -> list:
        """Poll at every deadline up to ``t_us``, as the serve loop does; answer each sample
        with a command of ``answer`` mV when given."""
        got = []
        while True:
            due = self.fake.next_deadline_us()
            if due is None or due > t_us:
                break
            self.now = max(self.now, due)
            new = self._rx(self.fake.poll(self.now))
            got += new
            if answer is not None:
                for s in [m for m in new if type(m) is Sample]:
                    self.now += 100
                    self.send(self.host.command(s.seq, *answer))
        self.now = t_us
        return got

    def ready(self, arm: bool = False) -> None:
        self.send(self.host.hello())
        self.send(self.host.configure())
        if arm:
            self.send(self.host.arm())

    def samples(self) -> list[Sample]:
        return [m for m in self.raw if type(m) is Sample]


def streamed(**faults) -> Bench:
    """Handshake on a clean link, TICKS ticks of streaming with the faults on, then 10 clean
    ticks so that held frames come out: TOTAL samples sent."""
    bench = Bench()
    bench.ready()
    for name, value in faults.items():
        setattr(bench.fake.faults, name, value)
    bench.run_to(TICKS * 1000)
    for name in ("corrupt", "drop", "duplicate", "delay", "reorder", "garbage"):
        setattr(bench.fake.faults, name, 0.0)
    bench.run_to(TOTAL * 1000 - 1000)
    return bench


def test_corrupt_frames_are_refused_by_the_host_and_only_they_are_lost():
    b = streamed(corrupt=0.1)
    n = b.fake.injected["corrupt"]
    assert n > 100
    assert len(b.samples()) == TOTAL - n
    assert b.host.samples_lost == n
    assert n <= b.deframer.counters.errors <= 2 * n  # a flip to 0x00 splits a frame in two


def test_dropped_frames_show_as_sample_gaps():
    b = streamed(drop=0.1)
    n = b.fake.injected["drop"]
    assert n > 100 and b.host.samples_lost == n and b.deframer.counters.errors == 0


def test_duplicated_frames_arrive_twice_and_the_host_drops_the_copy():
    b = streamed(duplicate=0.1)
    n = b.fake.injected["duplicate"]
    assert n > 100 and len(b.samples()) == TOTAL + n
    assert b.host.samples_out_of_order == n and b.host.samples_lost == 0


def test_delayed_frames_are_overtaken_and_dropped_as_out_of_order():
    b = streamed(delay=0.05, delay_s=0.0025)
    n = b.fake.injected["delay"]
    seqs = [s.seq for s in b.samples()]
    assert n > 50 and sorted(seqs) == list(range(TOTAL))  # all arrive, some late
    late = sum(1 for i, s in enumerate(seqs) if any(later < s for later in seqs[i + 1:i + 4]))
    assert late >= 1 and 0 < b.host.samples_out_of_order <= n


def test_reordered_frames_swap_with_the_next_one():
    b = streamed(reorder=0.05)
    n = b.fake.injected["reorder"]
    seqs = [s.seq for s in b.samples()]
    assert n > 50 and sorted(seqs) == list(range(TOTAL))
    swaps = sum(1 for a, c in zip(seqs, seqs[1:], strict=False) if c < a)
    assert swaps == n == b.host.samples_out_of_order == b.host.samples_lost
    assert b.host.state is LinkState.READY


def test_garbage_bursts_cost_no_frame():
    b = streamed(garbage=0.3, garbage_max=40)
    assert b.fake.injected["garbage"] > 300
    assert len(b.samples()) == TOTAL and b.host.samples_lost == 0
    assert b.deframer.counters.errors > 300


def test_a_silent_device_reads_nothing_sends_nothing_and_stops_ticking():
    b = Bench(Faults(silent_at_s=0.5))
    b.ready(arm=True)
    b.run_to(2_000_000, answer=(100, 100))
    assert max(s.t_us for s in b.samples()) < 500_000
    assert b.fake.next_deadline_us() is None
    tick = b.fake.core.tick
    assert b.send(b.host.hello()) == [] and b.fake.poll(3_000_000) == b""
    assert b.fake.core.tick == tick and b.fake.injected["silent"] == 1


def test_reboot_mid_run_announces_itself_and_loses_the_session():
    b = Bench(Faults(reboot_at_s=0.3))
    b.ready(arm=True)
    b.run_to(299_000, answer=(500, 500))
    assert b.host.state is LinkState.ARMED
    last_t = b.samples()[-1].t_us
    b.raw.clear()
    b.run_to(400_000, answer=(500, 500))
    ident = next(m for m in b.raw if type(m) is Identify)
    assert (ident.session, ident.reset_cause, ident.state) == (0, ResetCause.SOFTWARE,
                                                               DeviceState.IDLE)
    assert b.host.state is LinkState.LOST and "reset" in b.host.reason
    assert b.fake.core.outputs_mv == (0, 0) and b.fake.injected["reboot"] == 1
    assert not [m for m in b.raw[b.raw.index(ident):] if type(m) is Sample]  # no streaming
    nack = [m for m in b.send(b.host.command(0, 1, 1)) if type(m) is Nack][0]
    assert nack.code == ErrorCode.BAD_SESSION
    b.host = HostSession(S + 1)  # a new session: the device clock started again
    b.ready()
    assert b.samples()[-1].t_us < last_t


def test_wrong_protocol_version_is_refused_both_ways():
    b = Bench(Faults(version=2))
    assert next(m for m in b.raw if type(m) is Identify).proto_major == 2
    b.send(b.host.hello())
    ident = [m for m in b.raw if type(m) is Identify][-1]
    assert (ident.result, ident.proto_major) == (ErrorCode.VERSION_MISMATCH, 2)
    assert b.host.state is LinkState.REFUSED and "VERSION_MISMATCH" in b.host.reason


def test_wrong_schema_is_refused():
    b = Bench(Faults(schema=0x12345678))
    b.send(b.host.hello())
    ident = [m for m in b.raw if type(m) is Identify][-1]
    assert (ident.result, ident.schema_hash) == (ErrorCode.SCHEMA_MISMATCH, 0x12345678)
    assert b.host.state is LinkState.REFUSED and "SCHEMA_MISMATCH" in b.host.reason


def test_a_stuck_sensor_repeats_its_value_and_the_device_cannot_tell():
    b = Bench(Faults(stuck="enc_pitch", stuck_at_s=0.3))
    b.ready(arm=True)
    b.run_to(600_000, answer=(2000, 2000))
    before = [s for s in b.samples() if 100_000 < s.t_us < 300_000]
    after = [s for s in b.samples() if s.t_us >= 300_000]
    assert len({s.enc_pitch for s in before}) > 5  # the beam moves...
    assert len({s.enc_pitch for s in after}) == 1  # ...the reading does not
    assert len({s.enc_yaw for s in after}) > 5  # the other sensors are fine
    assert not any(s.status & Status.SENSOR_RANGE for s in after)


def test_an_out_of_range_sensor_is_saturated_and_flagged():
    b = Bench(Faults(out_of_range="tacho_main", out_of_range_at_s=0.05))
    b.ready()
    b.run_to(100_000)
    before = [s for s in b.samples() if s.t_us < 50_000]
    after = [s for s in b.samples() if s.t_us >= 50_000]
    assert not any(s.status & Status.SENSOR_RANGE for s in before)
    assert all(s.status & Status.SENSOR_RANGE and s.tacho_main == -32767 for s in after)
    assert all(s.tacho_tail == 0 for s in after)


def test_an_inverted_sensor_reads_the_negated_value():
    plain, inverted = Bench(), Bench(Faults(invert="enc_yaw,tacho_main"))
    for b in (plain, inverted):
        b.ready(arm=True)
        b.run_to(200_000, answer=(2000, 2000))
    pairs = list(zip(plain.samples(), inverted.samples()))
    assert len(pairs) > 150 and any(p.enc_yaw != 0 for p, _ in pairs)
    assert all(i.enc_yaw == -p.enc_yaw and i.tacho_main == -p.tacho_main for p, i in pairs)
    assert all(i.enc_pitch == p.enc_pitch and i.tacho_tail == p.tacho_tail for p, i in pairs)


def test_an_inverted_output_drives_the_rotor_backwards_but_reports_the_command():
    plain, inverted = Bench(), Bench(Faults(invert="out_tail"))
    for b in (plain, inverted):
        b.ready(arm=True)
        b.run_to(200_000, answer=(2000, 0))
    pairs = list(zip(plain.samples(), inverted.samples()))[50:]
    # The device cannot know: the voltage in effect it reports is the commanded one...
    assert all(i.u_tail_mv == p.u_tail_mv == 2000 for p, i in pairs)
    # ...while the rotor (and the yaw it pushes) goes the other way.
    assert all(i.tacho_tail == -p.tacho_tail and i.enc_yaw == -p.enc_yaw for p, i in pairs)
    assert pairs[-1][0].enc_yaw > 0


def test_the_same_seed_gives_the_same_faults():
    def wire(seed: int) -> bytes:
        b = Bench(Faults(seed=seed))
        b.ready()  # all switches off: no random draw yet
        b.fake.faults.corrupt = b.fake.faults.drop = b.fake.faults.duplicate = 0.2
        return b"".join(b.fake.poll(t) for t in range(1000, 200_000, 1000))

    assert wire(1) == wire(1) != wire(2)


def test_parse_faults_reads_cli_switches():
    f = parse_faults(["corrupt=0.05", "reboot-at-s=3", "schema=0xdeadbeef", "stuck=all"])
    assert (f.corrupt, f.reboot_at_s, f.schema, f.stuck) == (0.05, 3.0, 0xDEADBEEF, "all")


@pytest.mark.parametrize("item, match", [
    ("nonsense=1", "NAME one of"),
    ("corrupt", "NAME=VALUE"),
    ("drop=lots", "not a number"),
    ("garbage_max=1.5", "not an integer"),
    ("drop=1.5", "probability"),
    ("stuck=elbow", "expected one of"),
    ("invert=enc_yaw,elbow", "'elbow' is not a channel"),
])
def test_parse_faults_refuses_bad_switches_in_one_line(item, match):
    with pytest.raises(ValueError, match=match) as info:
        parse_faults([item])
    assert "\n" not in str(info.value)
