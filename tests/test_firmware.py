"""The bridge firmware in C (``firmware/``): its generated header, its codec against the golden
vectors, its device core against the Python core's conformance tests, and the host build on a
pty driven by the Python host side."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial
import test_device
import test_fake_device
from device_process import DeviceProcess
from firmware_support import BUILD, CDeviceCore, build_firmware, host_argv
from runtime_support import STALL_SLACK, sets

import trms_link.fake
from trms_link import cgen
from trms_link.codec import (
    SPECS,
    Deframer,
    DeviceStatus,
    Hello,
    Sample,
    Status,
    cobs_encode,
    encode,
)
from trms_link.host import HostSession, LinkState
from trms_link.integrator_plant import IntegratorPlant

ROOT = Path(__file__).resolve().parents[1]
VECTORS = json.loads((ROOT / "docs" / "protocol_vectors.json").read_text())
TIMEOUT_S = 10.0


# --- the generated header ------------------------------------------------------------------


def test_the_checked_in_header_is_what_the_codec_tables_give(capsys):
    assert cgen.main(["--check"]) == 0, capsys.readouterr().err


def test_a_drifted_header_fails_the_check_and_says_how_to_fix_it(tmp_path, capsys):
    drifted = tmp_path / "trms_proto.h"
    text = cgen.render()
    assert "TRMS_SAMPLE_STATUS_OFF 29u" in text
    drifted.write_text(text.replace("TRMS_SAMPLE_STATUS_OFF 29u", "TRMS_SAMPLE_STATUS_OFF 30u"))
    assert cgen.main(["--check", "-o", str(drifted)]) == 1
    err = capsys.readouterr().err
    assert "differs" in err and "python -m trms_link.cgen" in err and "Traceback" not in err
    assert cgen.main(["--check", "-o", str(tmp_path / "missing.h")]) == 1
    assert "cannot read" in capsys.readouterr().err


def test_the_generator_is_deterministic_and_writes_what_it_checks(tmp_path):
    out = tmp_path / "h.h"
    assert cgen.main(["-o", str(out)]) == 0
    assert out.read_text() == cgen.render() == cgen.render()
    assert cgen.main(["--check", "-o", str(out)]) == 0


# --- the C codec against the golden vectors --------------------------------------------------


def c_codec(lines: list[str]) -> list[str]:
    """Answers of firmware/tests/test_vectors.c, one per command line."""
    build_firmware()
    proc = subprocess.run([str(BUILD / "test_vectors")], input="\n".join(lines) + "\n",
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    answers = proc.stdout.splitlines()
    assert len(answers) == len(lines)
    return answers


def parse_deframed(answer: str) -> tuple[list[tuple[str, dict[str, int]]], dict[str, int]]:
    """``NAME k=v ...;...;counters k=v ...`` into the messages and the counters."""
    *messages, counters = answer.split(";")

    def fields(words: list[str]) -> dict[str, int]:
        return {k: int(v) for k, v in (w.split("=") for w in words)}

    head, *rest = counters.split()
    assert head == "counters"
    return [(m.split()[0], fields(m.split()[1:])) for m in messages], fields(rest)


def test_crc_check_value_and_schema_hash():
    check = VECTORS["crc32_check"]
    crc, schema = c_codec([f"crc {check['ascii'].encode().hex()}", "schema"])
    assert int(crc, 16) == int(check["crc"], 16)
    text_crc, header_hash = (int(x, 16) for x in schema.split())
    assert text_crc == header_hash == int(VECTORS["schema_hash"], 16)


def test_every_cobs_vector_both_ways():
    table = VECTORS["cobs"]
    answers = c_codec([f"cobs-encode {v['decoded']}" for v in table]
                      + [f"cobs-decode {v['encoded']}" for v in table])
    assert answers[:len(table)] == [v["encoded"] for v in table]
    assert answers[len(table):] == [v["decoded"] for v in table]


def test_cobs_agrees_with_the_python_codec_on_random_data():
    import random

    rng = random.Random(13)
    data = [bytes(rng.choice((0, 0, 1, 0xFF, rng.randrange(256)))
                  for _ in range(rng.randrange(600))) for _ in range(300)]
    answers = c_codec([f"cobs-encode {d.hex()}" for d in data])
    assert answers == [cobs_encode(d).hex() for d in data]


def test_every_message_vector_encodes_to_its_wire_bytes_and_decodes_to_its_fields():
    vectors = VECTORS["messages"]
    assert {v["message"] for v in vectors} == {s.name for s in SPECS}  # every type is covered
    encoded = c_codec([f"encode {v['message']} " + " ".join(f"{k}={x}" for k, x in
                                                          v["fields"].items()) for v in vectors])
    assert encoded == [v["wire"] for v in vectors]
    for v, answer in zip(vectors, c_codec([f"deframe all {v['wire']}" for v in vectors])):
        messages, counters = parse_deframed(answer)
        assert messages == [(v["message"], v["fields"])], v["id"]
        assert counters == dict(frames=1, cobs=0, length=0, crc=0, unknown=0, overflow=0)


def test_every_bad_frame_is_refused_and_counted_as_the_vectors_say():
    bad = VECTORS["bad_frames"]
    good = next(v for v in VECTORS["messages"] if v["id"] == "V8")
    # Each bad frame, then an intact one: the receiver resynchronises at the delimiter.
    answers = c_codec([f"deframe all {v['wire']}{good['wire']}" for v in bad])
    for v, answer in zip(bad, answers):
        messages, counters = parse_deframed(answer)
        assert messages == [("COMMAND", good["fields"])], v["id"]
        expected = dict(frames=1, cobs=0, length=0, crc=0, unknown=0, overflow=0)
        expected[v["error"]] = 1
        assert counters == expected, v["id"]


def test_a_frame_of_a_newer_minor_version_decodes_its_known_prefix():
    (ext,) = VECTORS["extended"]
    (answer,) = c_codec([f"deframe all {ext['wire']}"])
    assert parse_deframed(answer)[0] == [(ext["message"], ext["fields"])]


def test_a_device_deframer_counts_device_to_host_types_as_unknown():
    wire = next(v for v in VECTORS["messages"] if v["id"] == "V5")["wire"]
    device, host = c_codec([f"deframe device {wire}", f"deframe host {wire}"])
    assert parse_deframed(device) == ([], dict(frames=0, cobs=0, length=0, crc=0, unknown=1,
                                               overflow=0))
    assert parse_deframed(host)[0][0][0] == "SAMPLE"


def test_the_c_deframer_counts_as_the_python_one_on_random_streams():
    import random

    rng = random.Random(7)
    frames = [bytes.fromhex(v["wire"]) for v in VECTORS["messages"] + VECTORS["bad_frames"]]
    streams = []
    for _ in range(200):
        s = b"".join(rng.choice(frames) if rng.random() < 0.6 else
                     rng.randbytes(rng.randrange(1, 90)) for _ in range(rng.randrange(1, 12)))
        streams.append(bytes(b ^ (1 << rng.randrange(8)) if rng.random() < 0.01 else b
                             for b in s))
    for stream, answer in zip(streams, c_codec([f"deframe all {s.hex()}" for s in streams])):
        py = Deframer()
        delivered = py.feed(stream)
        messages, counters = parse_deframed(answer)
        assert [name for name, _ in messages] == [
            next(s.name for s in SPECS if s.cls is type(m)) for m in delivered]
        c = py.counters
        assert counters == dict(frames=c.frames, cobs=c.cobs, length=c.length, crc=c.crc,
                                unknown=c.unknown, overflow=c.overflow)


# --- the Python core's conformance tests, against the C core ---------------------------------
# Every test of test_device.py (the device core on an injected clock) and test_fake_device.py
# (the same core behind the fault switches: reboots, out-of-range sensors...) runs here a
# second time with the C core in place of trms_link.device.DeviceCore, unchanged, except
# these, which test no device:

PYTHON_ONLY = {
    "test_emulated_encoders_round_to_the_nearest_count_half_to_even":
        "the Python sensor model, no device",
    "test_the_core_must_be_booted_first":
        "a Python exception; C has none: test_the_c_core_does_nothing_before_its_boot",
    "test_parse_faults_reads_cli_switches": "the fake device's command line, no device",
    "test_parse_faults_refuses_bad_switches_in_one_line":
        "the fake device's command line, no device",
}
_CONFORMANCE_MODULES = (test_device, test_fake_device)


def _conformance_tests():
    for module in _CONFORMANCE_MODULES:
        for name, test in sorted(vars(module).items()):
            if name.startswith("test_") and callable(test) and name not in PYTHON_ONLY:
                yield f"test_c_core__{name[5:]}", test


globals().update(_conformance_tests())  # collected here, parametrisations and all


@pytest.fixture(autouse=True)
def _the_c_core_in_the_python_tests(request, monkeypatch):
    """For the tests borrowed from the Python core's files: the C core in its place, and
    proof afterwards that the test built one."""
    if request.function.__module__ not in {m.__name__ for m in _CONFORMANCE_MODULES}:
        yield
        return
    monkeypatch.setattr(test_device, "DeviceCore", CDeviceCore)
    monkeypatch.setattr(trms_link.fake, "DeviceCore", CDeviceCore)
    before = CDeviceCore.instances
    yield
    assert CDeviceCore.instances > before, "the borrowed test built no C device core"


def test_the_python_only_list_names_existing_tests():
    names = {n for m in _CONFORMANCE_MODULES for n in vars(m) if n.startswith("test_")}
    assert set(PYTHON_ONLY) <= names
    assert len(dict(_conformance_tests())) == len(names) - len(PYTHON_ONLY) > 50


def test_the_c_core_does_nothing_before_its_boot():
    core = CDeviceCore(IntegratorPlant())
    assert core.poll(5000) == b"" and core.next_deadline_us() is None
    assert core.receive(encode(Hello(1, 1, 0, 0x55, 0)), 6000) == b""
    assert core.boot(7000).startswith(b"\0")


# --- the firmware's own rule for a late tick handler (protocol.md §7.2) ----------------------


def test_a_late_tick_handler_runs_one_tick_for_the_latest_boundary_and_skips_the_rest():
    rig = test_device.Rig(plant=IntegratorPlant())
    rig.device = CDeviceCore(rig.plant, late_skip=True)
    rig.announcement = rig.device.boot(0)
    rig.ready(watchdog=5000)
    rig.arm()
    (s1,) = test_device.samples(rig.at(1000))
    rig.command(s1.seq, 700, 700, at=1100)
    (late,) = test_device.samples(rig.at(4500))  # boundaries 2000, 3000, 4000 have passed
    assert (late.seq, late.t_us, late.u_tail_mv) == (4, 4000, 700)  # on the grid, the latest
    assert rig.device.skipped_ticks == 2 and rig.device.tick == 5
    assert [(s.seq, s.t_us) for s in test_device.samples(rig.at(5000))] == [(5, 5000)]
    # The watchdog is checked at the tick that runs, at its boundary's time.
    got = rig.at(9300)  # boundaries 6000 .. 9000; fed last at 1100: expired at 9000
    assert [type(m) for m in got] == [DeviceStatus, Sample]
    status, s = got
    assert status.ticks == 9 == s.seq and s.t_us == 9000 and s.status & Status.WATCHDOG
    assert (s.u_tail_mv, s.u_main_mv) == (0, 0) and rig.device.skipped_ticks == 5


def test_a_c_config_the_report_cannot_describe_is_refused_naming_it():
    for plant, match in ((IntegratorPlant(encoder_counts_per_rev=0), "encoder"),
                         (IntegratorPlant(tacho_rad_s_per_count=0.0), "tacho"),
                         (IntegratorPlant(voltage_limit_v=0.0), "voltage")):
        with pytest.raises(ValueError, match=match):
            CDeviceCore(plant)
    with pytest.raises(ValueError, match="tick periods"):
        CDeviceCore(IntegratorPlant(), min_tick_period_us=0)


# --- the host build over its pty ------------------------------------------------------------


class HostBridge(DeviceProcess):
    """``trms-bridge-host`` in a child process, and the pty path it printed first."""

    def __init__(self, *args: str):
        super().__init__(host_argv("emulate", *args), f"trms-bridge-host {' '.join(args)}")


@pytest.fixture
def bridge():
    started: list[HostBridge] = []

    def start(*args: str) -> HostBridge:
        started.append(HostBridge(*args))
        return started[-1]

    yield start
    for b in started:
        b.stop(signal.SIGKILL)


def exchange(port: serial.SerialBase, host: HostSession, done) -> list:
    got: list = []
    deadline = time.monotonic() + TIMEOUT_S
    while not done():
        assert time.monotonic() < deadline, f"stuck in {host.state}: {host.reason}"
        got += host.feed(port.read(port.in_waiting or 1))
    return got


def python_lockstep_run(law, n: int) -> list[tuple]:
    """The Python device core's armed samples for the same commands (reference)."""
    rig = test_device.Rig(lockstep=True, min_tick_period_us=1000, max_tick_period_us=1000)
    rig.armed()
    last = rig.device.tick - 1  # the last sample's seq
    out = []
    for k in range(n):
        (s,) = rig.command(last, *law(k), at=k)
        out.append(s)
        last = s.seq
    return [(s.u_tail_mv, s.u_main_mv, s.enc_yaw, s.enc_pitch, s.tacho_tail, s.tacho_main,
             s.status) for s in out]


def test_the_host_build_serves_a_session_like_the_python_device(bridge):
    dev = bridge("--lockstep", "--plant", "integrator")
    assert dev.where.startswith("/dev/")

    def law(k: int) -> tuple[int, int]:
        return 20 * (k % 100) - 900, 3000 - 40 * k  # past the 2.5 V limit at the end

    n = 150
    with serial.Serial(dev.where, timeout=1) as port:
        host = HostSession(0xC0DE)
        port.write(host.hello())
        exchange(port, host, lambda: host.state is not LinkState.HELLO_SENT)
        assert host.state is LinkState.OPEN and host.identity.min_tick_period_us == 1000
        port.write(host.configure(watchdog_us=2_000_000))
        exchange(port, host, lambda: host.state is LinkState.READY)
        assert host.config.voltage_limit_mv == 2500 and host.config.mode == 1
        port.write(host.arm())
        exchange(port, host, lambda: host.state is LinkState.ARMED)
        got = []
        for k in range(n):
            last = host.last_sample
            port.write(host.command(last.seq, *law(k)))
            cmd_seq = host.last_seq
            exchange(port, host, lambda last=last: host.last_sample is not last)
            s = host.last_sample
            assert s.seq == (last.seq + 1) & 0xFFFF and s.cmd_seq == cmd_seq
            assert s.t_us - last.t_us == 1000
            got.append(s)
        port.write(host.disarm())
        exchange(port, host, lambda: host.state is LinkState.READY)
        assert host.samples_lost == 0 and host.counters.errors == 0
    assert [(s.u_tail_mv, s.u_main_mv, s.enc_yaw, s.enc_pitch, s.tacho_tail, s.tacho_main,
             s.status) for s in got] == python_lockstep_run(law, n)
    assert any(s.status & Status.CLAMPED for s in got)
    code, err = dev.stop(signal.SIGTERM)
    assert code == 0 and "stopped at 0 V" in err


def hil_json(*argv: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "hil.cli", *argv, "--json"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_hil_run_against_the_c_lockstep_device_is_the_dry_run_to_the_bit(bridge):
    """The C core and the C plant in lockstep give the run that the Python emulator gives:
    the same samples, so the same controller outputs and the same errors, exactly."""
    dev = bridge("--lockstep")  # the built-in preset: paper_sim1's
    short = [*sets("scenario.duration_s=5"), "--no-record"]
    run = hil_json("run", "configs/paper_sim1.yaml", "--port", dev.where, "--yes", *short,
                   *sets(*STALL_SLACK))  # a stall of either process is no subject here
    dry = hil_json("dry-run", "configs/paper_sim1.yaml", "--fast", *short)
    assert run["ticks"] == dry["ticks"] == 5000 and run["link"]["samples_lost"] == 0
    assert run["device"]["device_uid"] != dry["device"]["device_uid"]  # two devices
    for key in ("overall", "saturation_fraction", "control_effort"):
        assert run[key] == dry[key], key


def test_hil_probe_bump_passes_against_the_c_device_serving_an_exported_plant(bridge,
                                                                          tmp_path):
    """A preset's plant goes to the host build as a params file generated from the config
    (hil export-plant), here paper_exp1's, which starts at rest as the probe needs."""
    params = tmp_path / "exp1.params"
    export = subprocess.run([sys.executable, "-m", "hil.cli", "export-plant",
                             "configs/paper_exp1.yaml", "-o", str(params)], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert export.returncode == 0, export.stderr
    dev = bridge("--lockstep", "--params", str(params))
    probe = hil_json("probe", "configs/paper_exp1.yaml", "--port", dev.where, "--bump", "--yes",
                     *sets(*STALL_SLACK))
    assert probe["bump"]["passed"], probe["bump"]


@pytest.mark.parametrize("argv, message", [
    (["--bogus"], "unknown argument --bogus"),
    (["--plant", "elbow"], "--plant elbow: expected trms or integrator"),
    (["--plant"], "--plant needs a value"),
    (["--plant", "integrator", "--params", "p.txt"], "takes no --params"),
    (["--rt-priority", "high"], "--rt-priority high: expected an integer within 0..99"),
    (["--cpu-latency-us", "-2"], "--cpu-latency-us -2: expected -1 (no request) or an integer"),
])
def test_host_build_usage_mistakes_are_one_line_and_exit_2(argv, message):
    proc = subprocess.run(host_argv("emulate", *argv), capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    assert proc.returncode == 2 and proc.stdout == ""
    assert message in proc.stderr and proc.stderr.count("\n") == 1
