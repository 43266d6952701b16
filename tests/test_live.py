"""The live view (issue 17): a run served to Foxglove clients from the recording's writer.

A client speaking the Foxglove protocol (benchmarks/foxglove_client.py) subscribes, decodes
what it gets with the advertised schema (mcap-ros2-support's decoder, independent of ours)
and finds the recording's messages, tick for tick; clients that stall or vanish cost the run
nothing; ``hil view`` serves a recording with its time range.
"""

from __future__ import annotations

import json
import selectors
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from hil.errors import UsageError  # noqa: E402
from hil.recording import open_recording  # noqa: E402
from hil.recording.live import parse_address  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from foxglove_client import FoxgloveClient  # noqa: E402

SAMPLE, CONTROL = "/trms/sample", "/trms/control"


class LiveProcess:
    """A ``hil`` command with ``--live 127.0.0.1:0``, and the URL it serves at."""

    def __init__(self, args: list[str], timeout_s: float = 30.0):
        self.proc = subprocess.Popen([sys.executable, "-m", "hil", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
        self.stderr = b""
        self.url = self._wait_url(timeout_s)

    def _wait_url(self, timeout_s: float) -> str:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stderr, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        try:
            while time.monotonic() < deadline:
                if not sel.select(deadline - time.monotonic()):
                    continue
                chunk = self.proc.stderr.read1(4096)
                if not chunk:
                    break
                self.stderr += chunk
                for line in self.stderr.decode().splitlines():
                    if " on ws://" in line:
                        return line.split(" on ", 1)[1].split()[0]
        finally:
            sel.close()
        raise AssertionError(f"no live URL in time; stderr: {self.stderr.decode()}")

    def finish(self, timeout_s: float = 60.0) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout_s)
        return self.proc.returncode, out.decode(), (self.stderr + err).decode()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate()


@pytest.fixture
def live_run():
    started: list[LiveProcess] = []

    def start(*args: str) -> LiveProcess:
        started.append(LiveProcess(list(args)))
        return started[-1]

    yield start
    for p in started:
        p.stop()


@pytest.fixture
def clients():
    opened: list[FoxgloveClient] = []

    def connect(url: str, **kwargs) -> FoxgloveClient:
        opened.append(FoxgloveClient(url, **kwargs))
        return opened[-1]

    yield connect
    for c in opened:
        try:
            c.abort()
        except OSError:
            pass


def _decoder(channel: dict):
    """A decoder of the channel's messages built from what the server advertised only."""
    decoder = pytest.importorskip("mcap_ros2.decoder")
    from mcap.records import Schema

    assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
    schema = Schema(id=1, name=channel["schemaName"], encoding="ros2msg",
                    data=channel["schema"].encode())
    return decoder.DecoderFactory().decoder_for("cdr", schema)


def _raw(recording, topic: str) -> list[tuple[int, bytes]]:
    return [(lt, bytes(d)) for lt, d in recording.raw_messages(topic)]


def test_a_client_receives_the_recording_tick_for_tick(live_run, clients, tmp_path):
    out = tmp_path / "live.mcap"
    run = live_run("simulate", "--live", "127.0.0.1:0", "--set", "scenario.duration_s=3",
                   "-o", str(out), "--json")
    client = clients(run.url)
    assert set(client.channels) == {SAMPLE, CONTROL, "/events"}
    client.subscribe([SAMPLE, CONTROL])
    got: dict[str, list] = {SAMPLE: [], CONTROL: []}
    for m in client.messages(timeout_s=10):
        got[m.topic].append(m)
    code, stdout, stderr = run.finish()
    assert code == 0, stderr
    report = json.loads(stdout)
    assert 2.9 < report["wall_s"] < 4.5  # paced: real time, not as fast as it goes

    with open_recording(out) as rec:
        for topic in (SAMPLE, CONTROL):
            info = rec.topics[topic]
            channel = client.channels[topic]
            assert (channel["schemaName"], channel["schema"]) == (info.schema_name,
                                                                   info.schema_text)
            recorded = _raw(rec, topic)
            received = got[topic]
            assert len(received) > len(recorded) * 0.6  # subscribed within the first second
            first = len(recorded) - len(received)  # contiguous up to the run's last tick
            assert [(m.log_time_ns, m.data) for m in received] == recorded[first:]
        decode = _decoder(client.channels[SAMPLE])
        ticks = rec.columns(SAMPLE)["tick"]
        yaw = rec.columns(SAMPLE)["yaw_rad"]
        for m in got[SAMPLE][:: 97]:
            decoded = decode(m.data)
            assert yaw[decoded.tick] == decoded.yaw_rad and ticks[decoded.tick] == decoded.tick


def test_stalled_and_vanishing_clients_cost_the_run_nothing(live_run, clients, tmp_path):
    """A client that stops reading loses messages (the server drops for it); another keeps
    receiving to the last tick; one that disconnects mid-run is forgotten; the run records
    every tick, drops nothing and exits 0."""
    out = tmp_path / "fast.mcap"
    ticks = 30_000
    run = live_run("simulate", "--live", "127.0.0.1:0", "--fast", "--set",
                   f"scenario.duration_s={ticks // 1000}", "-o", str(out), "--json")
    stalled = clients(run.url, rcvbuf=4096, max_queue=1)
    stalled.subscribe([SAMPLE, CONTROL])
    vanishing = clients(run.url)
    vanishing.subscribe([SAMPLE])
    reader = clients(run.url)
    reader.subscribe([SAMPLE])
    for n, _ in enumerate(vanishing.messages(timeout_s=10)):
        if n == 100:
            vanishing.abort()
            break
    last = max((m for m in reader.messages(timeout_s=10)), key=lambda m: m.log_time_ns)
    code, stdout, stderr = run.finish()
    assert code == 0, stderr
    with open_recording(out) as rec:
        assert rec.metadata["hil.recording.end"]["dropped_messages"] == "0"
        assert len(rec.columns(SAMPLE)["tick"]) == ticks
        assert rec.columns(SAMPLE)["tick"][-1] == ticks - 1
    decode = _decoder(reader.channels[SAMPLE])
    assert decode(last.data).tick == ticks - 1
    # What the stalled client's socket still holds: far fewer than the 60 000 messages sent.
    assert sum(1 for _ in stalled.messages(timeout_s=2)) < 2 * ticks // 2


def test_the_decimation_parameter_caps_the_rate(live_run, clients, tmp_path):
    run = live_run("simulate", "--live", "127.0.0.1:0", "--set", "scenario.duration_s=2",
                   "-o", str(tmp_path / "d.mcap"))
    client = clients(run.url)
    client.set_parameter("live.rate_hz", 50.0)
    client.get_parameters(["live.rate_hz"])
    deadline = time.monotonic() + 5
    while client.parameters.get("live.rate_hz") != 50.0 and time.monotonic() < deadline:
        client.pump(0.05)
    assert client.parameters.get("live.rate_hz") == 50.0
    client.subscribe([SAMPLE])
    times = [m.log_time_ns for m in client.messages(timeout_s=10)]
    code, _, stderr = run.finish()
    assert code == 0, stderr
    gaps = {b - a for a, b in zip(times, times[1:])}
    assert len(times) > 20 and gaps == {20_000_000}  # every 20th tick of 1 kHz


def test_a_port_in_use_is_a_usage_error_and_leaves_no_file(live_run, tmp_path):
    first = live_run("simulate", "--live", "127.0.0.1:0", "--set", "scenario.duration_s=3",
                     "-o", str(tmp_path / "a.mcap"))
    port = first.url.rsplit(":", 1)[1]
    second = subprocess.run([sys.executable, "-m", "hil", "simulate", "--live", port,
                             "-o", str(tmp_path / "b.mcap")], capture_output=True, text=True,
                            timeout=60, cwd=ROOT)
    assert second.returncode == 2, second.stderr
    assert "cannot serve the live view on 127.0.0.1:" in second.stderr
    assert "Traceback" not in second.stderr
    assert not (tmp_path / "b.mcap").exists()
    first.stop()


@pytest.mark.parametrize("text,expected", [
    ("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)),
    ("[::1]:8765", ("::1", 8765)), ("localhost:0", ("localhost", 0)),
])
def test_live_addresses(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["", "abc", "host:", "70000", "h:-1"])
def test_bad_live_addresses(text):
    with pytest.raises(UsageError):
        parse_address(text)


def test_view_serves_a_recording_with_its_time_range(live_run, clients, tmp_path):
    out = tmp_path / "rec.mcap"
    subprocess.run([sys.executable, "-m", "hil", "simulate", "--set", "scenario.duration_s=1",
                    "-o", str(out)], check=True, capture_output=True, timeout=60, cwd=ROOT)
    view = live_run("view", str(out), "--port", "0")
    client = clients(view.url)
    with open_recording(out) as rec:
        recorded = _raw(rec, SAMPLE)
        assert client.channels[SAMPLE]["schema"] == rec.topics[SAMPLE].schema_text
    assert "playbackControl" in client.server_info["capabilities"]
    def ns(t):
        return t["sec"] * 1_000_000_000 + t["nsec"]

    assert ns(client.server_info["dataStartTime"]) == recorded[0][0]
    assert ns(client.server_info["dataEndTime"]) == recorded[-1][0]
    client.subscribe([SAMPLE])
    client.playback("play", speed=4.0, seek_time=recorded[0][0])
    received = []
    for m in client.messages(timeout_s=3):
        received.append((m.log_time_ns, m.data))
        if m.log_time_ns == recorded[-1][0]:
            break
    assert received == recorded[len(recorded) - len(received):]
    assert len(received) > len(recorded) // 2
    view.stop()


def test_the_layout_plots_fields_the_ticks_record():
    """docs/foxglove_layout.json: every plotted path is a recorded field, every panel is in
    the arrangement, and docs/live.md describes each panel by its title."""
    from hil.tick_topics import TOPICS

    layout = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    fields = {f"{topic}.{name}" for topic, spec in TOPICS.items() for name, _ in spec}
    panels = layout["configById"]
    for config in panels.values():
        for path in config.get("paths", []):
            assert path["value"] in fields, path["value"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    page = (ROOT / "docs" / "live.md").read_text()
    for config in panels.values():
        assert config["foxglovePanelTitle"] in page
