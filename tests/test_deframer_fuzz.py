"""The deframer under abuse: chunking, garbage, drops, wrap-around, and 100 000 fuzzed streams."""

from __future__ import annotations

import os
import random
import time

from hypothesis import given
from hypothesis import strategies as st

from trms_link.codec import (
    MAX_ENCODED,
    SPECS,
    Deframer,
    Sample,
    encode,
    encode_frame,
    encode_sample,
)
from trms_link.host import HostSession, LinkState

RANGES = {"u8": (0, 2**8 - 1), "u16": (0, 2**16 - 1), "u32": (0, 2**32 - 1),
          "u64": (0, 2**64 - 1), "i16": (-(2**15), 2**15 - 1), "i32": (-(2**31), 2**31 - 1)}

any_message = st.one_of(*(
    st.builds(lambda seq, *v, cls=spec.cls: cls(seq, *v), st.integers(0, 0xFFFF),
              *(st.integers(*RANGES[t]) for t in spec.field_types))
    for spec in SPECS))


def typed(msgs: list) -> list:
    """Records with their class: equal NamedTuples of two types are equal tuples."""
    return [(type(m), m) for m in msgs]


def split_at(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]


@given(st.lists(any_message, max_size=12), st.lists(st.integers(0, 10_000), max_size=40))
def test_any_chunking_delivers_every_frame_in_order(msgs, cuts):
    stream = b"".join(encode(m) for m in msgs)
    deframer = Deframer()
    assert typed(deframer.feed_all(split_at(stream, cuts))) == typed(msgs)
    assert deframer.counters.errors == 0


@given(st.lists(st.tuples(st.binary(max_size=120), any_message), max_size=8),
       st.lists(st.integers(0, 10_000), max_size=20))
def test_garbage_between_frames_loses_no_frame_that_follows_a_delimiter(pairs, cuts):
    stream = b"".join(junk + b"\0" + encode(m) for junk, m in pairs)
    assert typed(Deframer().feed_all(split_at(stream, cuts))) == typed([m for _, m in pairs])


@given(st.lists(any_message, min_size=1, max_size=10), st.integers(0, 10_000))
def test_a_dropped_byte_costs_at_most_the_frames_it_touches(msgs, where):
    wires = [encode(m) for m in msgs]
    stream = b"".join(wires)
    i = where % len(stream)
    hit = next(k for k in range(len(wires)) if sum(map(len, wires[:k + 1])) > i)
    got = Deframer().feed(stream[:i] + stream[i + 1:])
    # A byte of frame `hit` is gone; if it was its delimiter, the next frame merges with it.
    lost_one = msgs[:hit] + msgs[hit + 1:]
    lost_two = msgs[:hit] + msgs[hit + 2:]
    assert typed(got) == typed(lost_two if i == sum(map(len, wires[:hit + 1])) - 1 else lost_one)


@given(st.integers(0, 0xFFFF), st.integers(1, 300))
def test_sample_seq_wraps_without_a_gap(start, n):
    host = HostSession(1)
    host.state = LinkState.READY  # a configured session: its stream is being received
    stream = b"".join(encode_sample((start + k) & 0xFFFF, 1000 * k, 0, 0, 0, 0, 0, 0, 0, 0)
                      for k in range(n))
    got = host.feed(stream)
    assert [m.seq for m in got] == [(start + k) & 0xFFFF for k in range(n)]
    assert host.samples_lost == 0 and host.samples_out_of_order == 0


def test_overflow_is_counted_once_and_the_next_frame_arrives():
    sample = Sample(5, 1, 2, 3, 4, 5, 6, 7, 8, 9)
    deframer = Deframer()
    junk = bytes(range(1, 256)) * 3
    got = deframer.feed_all([junk[:100], junk[100:], b"\0" + encode(sample)])
    assert typed(got) == typed([sample])
    assert deframer.counters.overflow == 1 and deframer.counters.errors == 1


def test_overflow_after_a_frame_in_the_same_chunk_discards_up_to_the_next_delimiter():
    first, second = Sample(1, *range(9)), Sample(2, *range(9))
    deframer = Deframer()
    junk = bytes(range(1, 71))
    got = deframer.feed(encode(first) + junk) + deframer.feed(junk + b"\0" + encode(second))
    assert typed(got) == typed([first, second])
    assert deframer.counters.overflow == 1 and deframer.counters.errors == 1


# --- the acceptance fuzz: 100 000 random and mutated streams --------------------------------

STREAMS = int(os.environ.get("HIL_FUZZ_STREAMS", "100000"))


def random_message(rng: random.Random):
    spec = rng.choice(SPECS)
    values = [rng.randint(*RANGES[t]) if rng.random() < 0.7 else rng.choice(RANGES[t])
              for t in spec.field_types]
    return spec.cls(rng.randrange(0x10000), *values)


def mutated_stream(rng: random.Random) -> tuple[bytes, list, list]:
    """Frames behind delimiters, then a few random edits.

    Returns the bytes, every message sent, and those whose frame and both delimiters were
    left untouched (which the deframer must deliver, in order).
    """
    msgs = [random_message(rng) for _ in range(rng.randint(1, 6))]
    stream = bytearray(b"\0")
    spans = []
    for m in msgs:
        start = len(stream) - 1  # the delimiter before this frame
        stream += encode(m)
        spans.append((start, len(stream) - 1))
        if rng.random() < 0.1:  # a well-formed frame of a type no receiver knows
            stream += encode_frame(0x7F, rng.randrange(0x10000), rng.randbytes(4))
    edits = {rng.randrange(len(stream) + 1): rng.choice(("flip", "set", "insert", "delete",
                                                          "burst", "zero"))
             for _ in range(rng.randint(0, 4))}  # one edit per position
    touched = set()
    for pos, kind in sorted(edits.items(), reverse=True):  # from the end: positions stay valid
        if kind == "insert" or kind == "burst":
            junk = rng.randbytes(1 if kind == "insert" else rng.randint(2, 90))
            stream[pos:pos] = junk
            touched.add(("before", pos))
            continue
        if pos >= len(stream):
            continue
        if kind == "flip":
            stream[pos] ^= 1 << rng.randrange(8)
        elif kind == "set":
            stream[pos] = rng.randrange(256)
        elif kind == "zero":
            stream[pos] = 0
        else:
            del stream[pos]
        touched.add(("at", pos))
    intact = []
    for m, (a, b) in zip(msgs, spans, strict=True):
        if not any(a <= p <= b if w == "at" else a < p <= b for w, p in touched):
            intact.append(m)
    return bytes(stream), msgs, intact


def random_stream(rng: random.Random) -> bytes:
    data = bytearray(rng.randbytes(rng.randint(0, 300)))
    for _ in range(rng.randint(0, 8)):  # more delimiters than uniform bytes would have
        if data:
            data[rng.randrange(len(data))] = 0
    return bytes(data)


def chunks(rng: random.Random, data: bytes) -> list[bytes]:
    out, i = [], 0
    while i < len(data):
        n = rng.choice((1, 2, 7, 19, 64, 4096))
        out.append(data[i:i + n])
        i += n
    return out


def is_subsequence(small: list, big: list) -> bool:
    it = iter(big)
    return all(any(x == y for y in it) for x in small)


def test_fuzz_100k_streams_never_raise_never_deliver_bad_frames_and_keep_intact_ones():
    rng = random.Random(20240607)
    deframer = Deframer()  # one receiver across all streams, as on a long-lived port
    delivered_from_noise = mutated = intact_total = 0
    t0 = time.perf_counter()
    for n in range(STREAMS):
        if n % 2:
            data = random_stream(rng)
            # A delimiter closes whatever the noise left open, so the streams stay independent.
            got = deframer.feed_all(chunks(rng, data + b"\0"))
            delivered_from_noise += len(got)
            for m in got:  # anything that passes must be a well-formed, re-encodable frame
                assert len(encode(m)) <= MAX_ENCODED + 1
            continue
        data, sent, intact = mutated_stream(rng)
        got = deframer.feed_all(chunks(rng, data + b"\0"))
        mutated += 1
        intact_total += len(intact)
        # Never a frame that failed its check: whatever arrives was really sent...
        assert all(m in typed(sent) for m in typed(got)), (n, data.hex())
        # ...and every frame left intact behind its delimiter arrives, in order.
        assert is_subsequence(typed(intact), typed(got)), (n, data.hex())
    elapsed = time.perf_counter() - t0
    c = deframer.counters
    print(f"\nfuzz: {STREAMS} streams in {elapsed:.1f} s ({mutated} mutated with "
          f"{intact_total} intact frames, all delivered; {c.frames} frames delivered, "
          f"{c.errors} refused: cobs {c.cobs}, length {c.length}, crc {c.crc}, unknown "
          f"{c.unknown}, overflow {c.overflow}; from pure noise: {delivered_from_noise})")
    assert intact_total > STREAMS // 2
    assert min(c.cobs, c.length, c.crc, c.unknown, c.overflow) > 0
