"""The host session helper against the device core and against hand-made replies."""

from __future__ import annotations

import pytest

from trms_link.codec import (
    SCHEMA_HASH,
    ErrorCode,
    Identify,
    MsgType,
    Nack,
    Sample,
    Status,
    encode,
    encode_sample,
)
from trms_link.device import DeviceCore
from trms_link.host import HostSession, LinkState
from trms_link.integrator_plant import IntegratorPlant

S = 0xC0FFEE


class Link:
    """A host session wired to a device core, on an injected clock (µs)."""

    def __init__(self, **device_options):
        self.device = DeviceCore(IntegratorPlant(), **device_options)
        self.host = HostSession(S, first_seq=0xFFF0)  # wraps during the tests
        self.now = 0
        self.host.feed(self.device.boot(0))

    def send(self, data: bytes, at: int | None = None) -> list:
        if at is not None:
            self.now = at
        return self.host.feed(self.device.receive(data, self.now))

    def at(self, t_us: int) -> list:
        self.now = t_us
        return self.host.feed(self.device.poll(t_us))


def identify(result=ErrorCode.OK, major=1, minor=0, schema=SCHEMA_HASH, session=S) -> bytes:
    return encode(Identify(0, result, major, minor, schema, 0, 0, 0, 1, 0, 1000, 1000, session))


def test_a_whole_session_walks_through_the_states():
    link = Link()
    host = link.host
    assert host.state is LinkState.CLOSED
    data = host.hello()
    assert data.startswith(b"\0") and host.state is LinkState.HELLO_SENT
    link.send(data)
    assert host.state is LinkState.OPEN and host.identity.session == S
    link.send(host.configure())
    assert host.state is LinkState.READY and host.config.tick_period_us == 1000
    link.send(host.arm())
    assert host.state is LinkState.ARMED
    for t in range(1000, 6000, 1000):
        got = link.at(t)
        (sample,) = got
        link.send(host.command(sample.seq, 100, 200), at=t + 100)
    assert host.last_sample.u_tail_mv == 100 and host.samples_lost == 0
    link.send(host.disarm())
    assert host.state is LinkState.READY
    link.send(host.ping(42))
    link.send(host.get_status())
    assert host.last_pong.nonce == 42 and host.last_status.session == S


@pytest.mark.parametrize("reply, reason", [
    (identify(ErrorCode.VERSION_MISMATCH, major=2, session=0), "VERSION_MISMATCH"),
    (identify(ErrorCode.SCHEMA_MISMATCH, session=0), "SCHEMA_MISMATCH"),
    (identify(major=2), "protocol 2.0"),                  # a device that says OK anyway
    (identify(schema=SCHEMA_HASH ^ 1), "schema hash"),    # same version, other table
])
def test_the_host_refuses_an_incompatible_device(reply, reason):
    host = HostSession(S)
    host.hello()
    host.feed(reply)
    assert host.state is LinkState.REFUSED and reason in host.reason


def test_other_minor_version_is_fine_and_a_stale_boot_announcement_is_ignored():
    host = HostSession(S)
    host.hello()
    host.feed(identify(session=0))  # sent at boot, before our HELLO arrived
    assert host.state is LinkState.HELLO_SENT
    host.feed(identify(minor=3, schema=0x1234))
    assert host.state is LinkState.OPEN


def test_a_boot_announcement_during_a_session_means_the_device_reset():
    link = Link()
    link.send(link.host.hello())
    link.send(link.host.configure())
    link.host.feed(link.device.boot(5000))
    assert link.host.state is LinkState.LOST and "reset" in link.host.reason


def test_samples_before_the_session_streams_are_not_its_reference():
    host = HostSession(S)
    assert host.feed(encode_sample(7, 5000, 0, 0, 0, 0, 0, 0, 0, 0)) == []
    host.state = LinkState.READY  # as after CONFIG_REPORT: this session's stream begins
    got = host.feed(encode_sample(0, 100, 0, 0, 0, 0, 0, 0, 0, 0))
    assert [s.seq for s in got] == [0] and host.samples_out_of_order == 0


def test_the_device_clock_going_back_means_it_reset():
    host = HostSession(S)
    host.state = LinkState.READY
    host.feed(encode_sample(1, 5000, 0, 0, 0, 0, 0, 0, 0, 0) +
              encode_sample(2, 10, 0, 0, 0, 0, 0, 0, 0, 0))
    assert host.state is LinkState.LOST and "clock went back" in host.reason


def test_an_echoing_port_is_recognised():
    host = HostSession(S)
    host.feed(host.hello())
    assert host.state is LinkState.LOST and "echo" in host.reason


def test_sample_gaps_are_counted_and_stale_samples_dropped():
    host = HostSession(S)
    host.state = LinkState.READY
    order = [(0xFFFE, 0), (0xFFFF, 1000), (2, 4000), (1, 3000), (2, 4000), (3, 5000)]
    frames = [encode_sample(seq, t, 0, 0, 0, 0, 0, 0, 0, 0) for seq, t in order]
    got = host.feed(b"".join(frames))
    assert [s.seq for s in got] == [0xFFFE, 0xFFFF, 2, 3]
    assert host.samples_lost == 2 and host.samples_out_of_order == 2
    assert host.state is LinkState.READY  # a late sample is not a clock going back


def test_a_fault_in_a_sample_or_a_nack_marks_the_session_faulted():
    link = Link(lockstep=True)
    host = link.host
    link.send(host.hello())
    link.send(host.configure(watchdog_us=5000))
    link.send(host.arm())
    link.at(5000)  # silence: the watchdog fires
    assert host.state is LinkState.FAULTED
    assert host.last_sample.status & Status.WATCHDOG
    link.send(host.arm())  # without clear_faults
    assert host.state is LinkState.FAULTED and host.last_nack.code == ErrorCode.FAULT_LATCHED
    link.send(host.arm(clear_faults=True))
    assert host.state is LinkState.ARMED


def test_refused_requests_fall_back_with_a_reason():
    link = Link()
    host = link.host
    link.send(host.hello())
    link.send(host.arm())
    assert host.state is LinkState.READY and "NOT_CONFIGURED" in host.reason
    link.send(host.configure(tick_period_us=7))
    assert host.state is LinkState.OPEN and "BAD_VALUE" in host.reason
    host.feed(encode(Nack(9, MsgType.COMMAND, 3, ErrorCode.BAD_SESSION)))
    assert host.state is LinkState.LOST


def test_commands_are_numbered_after_the_arm_across_the_wrap():
    link = Link(lockstep=True)
    host = link.host
    link.send(host.hello() + host.configure() + host.arm())  # pipelined: one write
    assert host.state is LinkState.ARMED
    seqs = []
    for _ in range(30):  # the counter started at 0xFFF0: it wraps here
        (sample,) = link.send(host.command(host.last_sample.seq, 5, 5))
        assert type(sample) is Sample
        seqs.append(sample.cmd_seq)
    assert 0 in seqs and host.last_nack is None


def test_session_id_must_be_a_non_zero_u32():
    with pytest.raises(ValueError):
        HostSession(0)


def test_a_fault_bit_from_before_the_arm_is_not_a_new_fault():
    """Samples sent before the device processed an ARM that clears a latched fault still
    carry the FAULT bit; read while the host waits for the ARM's answer they must not fault
    the session (they did once arming came 50 ms after configure). One from after the ARM
    (ARMED bit set) with FAULT does."""
    host = HostSession(S)
    host.feed(identify())
    host.state = LinkState.ARMING
    prior = Sample(7, 7000, 0, 0, 0, 0, 0, 0, 0, int(Status.FAULT | Status.WATCHDOG))
    host.feed(encode(prior))
    assert host.state is LinkState.ARMING
    armed = Sample(8, 8000, 0, 0, 0, 0, 0, 0, 0, int(Status.FAULT | Status.ARMED))
    host.feed(encode(armed))
    assert host.state is LinkState.FAULTED


def test_a_boot_announcement_before_the_hello_answer_is_ignored_and_after_it_is_a_reset():
    """§8.1: while the host waits for the answer to its HELLO, an IDENTIFY with session 0 (or
    another session) is a boot announcement or an old answer: ignored, the answer follows.
    Once the session is open, a boot announcement means the device reset."""
    link = Link()
    host = link.host
    announcement = link.device.boot(0)
    host.feed(announcement)  # before any HELLO: nothing to do
    assert host.state is LinkState.CLOSED and host.identity is None
    hello = host.hello()
    host.feed(link.device.boot(100))  # the device rebooted while the HELLO was on its way
    host.feed(identify(session=S + 1))  # the answer to another host's HELLO
    assert host.state is LinkState.HELLO_SENT and host.identity is None
    link.send(hello, at=200)
    assert host.state is LinkState.OPEN and host.identity.session == S
    host.feed(announcement)
    assert host.state is LinkState.LOST and "reset" in host.reason


def test_a_refused_identify_while_waiting_refuses_whatever_its_session():
    host = HostSession(S)
    host.hello()
    host.feed(identify(ErrorCode.BAD_VALUE, session=0))
    assert host.state is LinkState.REFUSED and "BAD_VALUE" in host.reason


def test_ticks_a_hardware_device_skipped_are_a_seq_gap_on_the_grid():
    """§7.2: a device whose tick handler was held off skips the missed ticks: the seq jumps,
    t_us stays on the period grid. The host counts them as lost samples, like lost frames,
    and keeps the session."""
    host = HostSession(S)
    host.state = LinkState.ARMED
    armed = int(Status.ARMED | Status.CONFIGURED)
    got = host.feed(encode_sample(10, 10_000, 0, 0, 0, 0, 0, 0, 0, armed) +
                    encode_sample(11, 11_000, 0, 0, 0, 0, 0, 0, 0, armed) +
                    encode_sample(14, 14_000, 0, 0, 0, 0, 0, 0, 0, armed))
    assert [s.seq for s in got] == [10, 11, 14]
    assert host.samples_lost == 2 and host.state is LinkState.ARMED
