"""Live inputs (issue 17, phase B): with ``--allow-live-changes`` a Foxglove client changes
the reference and gains mid-run; each change is validated like a ``--set`` in the writer
process, applied at a tick boundary, recorded, and ``hil replay --verify`` reproduces the run
bit for bit. Refused changes are recorded and not applied; without the flag all are refused.
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from hil.build import load_config
from hil.errors import ConfigError
from hil.live_changes import ALLOWED, EVENT_NAME, REFUSED_EVENT_NAME, ChangeValidator

ROOT = Path(__file__).resolve().parents[1]
SAMPLE, CONTROL = "/trms/sample", "/trms/control"
AT_REST = ["--set", "scenario.initial.yaw_deg=0", "--set", "scenario.initial.pitch_deg=0",
           "--set", "scenario.disturbances=[]"]
_TICK = struct.Struct("<I")  # /trms/sample's first field, after the 4-byte CDR header


def _live():
    pytest.importorskip("foxglove")
    pytest.importorskip("websockets")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    sys.path.insert(0, str(ROOT / "tests"))
    from foxglove_client import FoxgloveClient  # noqa: PLC0415
    from test_live import LiveProcess  # noqa: PLC0415

    return LiveProcess, FoxgloveClient


@pytest.fixture
def live():
    """Start a ``hil`` command with ``--live`` and connect clients; both ended at teardown."""
    live_process, client_class = _live()
    procs, clients = [], []

    def start(*args: str):
        procs.append(live_process(list(args)))
        return procs[-1]

    def connect(url: str):
        clients.append(client_class(url))
        return clients[-1]

    yield start, connect
    for c in clients:
        try:
            c.abort()
        except OSError:
            pass
    for p in procs:
        p.stop()


def _wait_for_tick(client, tick: int) -> int:
    """Read the client's /trms/sample messages until one of ``tick`` or later; its tick."""
    for m in client.messages(timeout_s=10):
        if m.topic == SAMPLE:
            k = _TICK.unpack_from(m.data, 4)[0]
            if k >= tick:
                return k
    raise AssertionError(f"no tick {tick} seen")


def _replay(path: Path) -> dict:
    out = subprocess.run([sys.executable, "-m", "hil", "replay", str(path), "--verify",
                          "--json"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr + out.stdout
    return json.loads(out.stdout)


def test_a_reference_changed_mid_run_is_recorded_and_replays_bit_for_bit(live, tmp_path):
    start, connect = live
    out = tmp_path / "changes.mcap"
    run = start("simulate", "--live", "127.0.0.1:0", "--allow-live-changes", *AT_REST,
                "--set", "scenario.duration_s=3", "-o", str(out), "--json")
    client = connect(run.url)
    assert "clientPublish" in client.server_info["capabilities"]
    client.subscribe([SAMPLE])
    seen = _wait_for_tick(client, 500)
    client.set_parameter("scenario.reference.yaw_deg", 20.0)  # accepted
    client.set_parameter("scenario.reference.pitch_deg", 1000.0)  # beyond the soft limits
    client.set_parameter("controller.mu", 5.0)  # not an allowed key
    channel = client.advertise("/hil/set")
    for msg in ({"key": "controller.A1", "value": [2.0, 2.0]},  # accepted
                {"key": "controller.gamma", "value": -1},  # a bad value
                {"key": "scenario.reference.pitch_deg", "value": "abc"},
                {"key": "controller.nope", "value": 1}):
        client.publish(channel, json.dumps(msg).encode())
    client.pump(0.2)
    code, stdout, stderr = run.finish()
    assert code == 0, stderr

    from hil.recording import open_recording

    with open_recording(out) as rec:
        events = rec.events
        applied = [json.loads(e.message) for e in events if e.name == EVENT_NAME]
        refused = [e.message for e in events if e.name == REFUSED_EVENT_NAME]
        s, c = rec.columns(SAMPLE), rec.columns(CONTROL)
    assert [(a["key"], a["value"]) for a in applied] == [
        ("scenario.reference.yaw_deg", 20.0), ("controller.A1", [2.0, 2.0])]
    k = applied[0]["tick"]
    assert seen < k < 2000 and applied[1]["tick"] >= k
    ref = c["ref_yaw_rad"]
    assert (ref[:k] == 0.0).all() and (ref[k:] == math.radians(20.0)).all()
    assert abs(math.degrees(s["yaw_rad"][k])) < 2 and math.degrees(s["yaw_rad"][-1]) > 15
    assert len(refused) == 5, refused
    for why in ("soft limits", "controller.mu", "must be > 0", "expected a number",
                "controller.nope"):
        assert any(why in r for r in refused), (why, refused)
    assert (c["ref_pitch_rad"] == 0.0).all()

    report = _replay(out)
    assert report["identical"] and report["compared_ticks"] == 3000

    # Without its changes the replay differs: the changes are what makes it bit for bit.
    import hil.replay as replay_module

    rec, cfg, _ = replay_module.load_recording(str(out))
    original = replay_module.recorded_changes
    replay_module.recorded_changes = lambda rec: []
    try:
        assert replay_module.replay(rec, cfg).first_difference["tick"] == k
    finally:
        replay_module.recorded_changes = original


def test_without_the_flag_changes_are_refused_and_logged(live, tmp_path):
    start, connect = live
    out = tmp_path / "off.mcap"
    run = start("simulate", "--live", "127.0.0.1:0", *AT_REST, "--set",
                "scenario.duration_s=1.5", "-o", str(out))
    client = connect(run.url)
    assert "clientPublish" not in client.server_info["capabilities"]
    client.subscribe([SAMPLE])
    _wait_for_tick(client, 300)
    client.set_parameter("scenario.reference.yaw_deg", 20.0)
    client.get_parameters([])
    client.pump(0.2)
    assert set(client.parameters) == {"live.rate_hz"}
    code, _, stderr = run.finish()
    assert code == 0, stderr
    from hil.recording import open_recording

    with open_recording(out) as rec:
        events = rec.events
        ref = rec.columns(CONTROL)["ref_yaw_rad"]
    assert not [e for e in events if e.name == EVENT_NAME]
    refused = [e.message for e in events if e.name == REFUSED_EVENT_NAME]
    assert len(refused) == 1 and "--allow-live-changes" in refused[0]
    assert (ref == 0.0).all()


def test_a_flood_of_changes_is_cut_and_the_run_keeps_every_tick(live, tmp_path):
    start, connect = live
    out = tmp_path / "flood.mcap"
    run = start("simulate", "--live", "127.0.0.1:0", "--allow-live-changes", *AT_REST,
                "--set", "scenario.duration_s=2", "-o", str(out))
    client = connect(run.url)
    client.subscribe([SAMPLE])
    _wait_for_tick(client, 300)
    for i in range(100):
        client.set_parameter("controller.gamma", 50.0 + i % 2)
    client.pump(0.2)
    code, _, stderr = run.finish()
    assert code == 0, stderr
    from hil.recording import open_recording

    with open_recording(out) as rec:
        events = rec.events
        assert len(rec.columns(SAMPLE)["tick"]) == 2000
        assert rec.metadata["hil.recording.end"]["dropped_messages"] == "0"
    applied = [e for e in events if e.name == EVENT_NAME]
    assert 20 <= len(applied) <= 40  # 20 a second, the burst may straddle a second
    assert any("more than 20 changes a second" in e.message for e in events
               if e.name == REFUSED_EVENT_NAME)
    assert _replay(out)["identical"]


def test_the_validator_refuses_what_a_set_refuses_and_more():
    cfg = load_config()
    v = ChangeValidator(json.dumps(cfg.data, sort_keys=True))
    assert set(v.parameters()) == set(ALLOWED)
    assert v.validate("scenario.reference.yaw_deg", 30) == 30.0
    v.accept()
    assert v.parameters()["scenario.reference.yaw_deg"] == 30.0
    for key, value, why in [
        ("controller.gamma", 600.0, "times the sample time"),
        ("controller.A2", [1.0], "expected a list of 2 numbers"),
        ("controller.mu", 5.0, "live changes may set only"),
        ("scenario.duration_s", 5.0, "live changes may set only"),
        ("scenario.reference.pitch_deg", -80.0, "soft limits"),
    ]:
        with pytest.raises(ConfigError, match=why):
            v.validate(key, value)
    steps = load_config(ROOT / "configs" / "paper_sim2.yaml")
    if steps["scenario.reference.kind"] != "constant":
        v2 = ChangeValidator(json.dumps(steps.data))
        with pytest.raises(ConfigError, match="constant reference only"):
            v2.validate("scenario.reference.yaw_deg", 10)
    pid = load_config(overrides=["controller.kind=pid"])
    v3 = ChangeValidator(json.dumps(pid.data))
    assert set(v3.parameters()) == {"scenario.reference.yaw_deg", "scenario.reference.pitch_deg"}
    with pytest.raises(ConfigError, match="backstepping kinds"):
        v3.validate("controller.gamma", 50.0)


def test_the_flag_needs_live_and_the_rig_prompt_names_it(monkeypatch, capsys):
    from hil.cli import main

    assert main(["simulate", "--allow-live-changes", "--set", "scenario.duration_s=0.1",
                 "--no-record"]) == 2
    assert "give --live" in capsys.readouterr().err

    from hil.commands import run as run_command

    asked = []
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True)
    monkeypatch.setattr("builtins.input", lambda prompt: asked.append(prompt) or "n")
    with pytest.raises(Exception, match="not armed"):
        run_command._confirm("/dev/ttyUSB0", live_changes=True)
    assert "LIVE CHANGES ARE ENABLED" in asked[0] and "controller.gamma" in asked[0]
    asked.clear()
    with pytest.raises(Exception, match="not armed"):
        run_command._confirm("/dev/ttyUSB0")
    assert "LIVE CHANGES" not in asked[0]


def test_a_dry_run_takes_a_change_and_replays_bit_for_bit(live, tmp_path):
    """The run loop's path (hil.runtime.runner: the command out, then the state advance, then
    the poll) through the real protocol against the emulator, in real time."""
    start, connect = live
    out = tmp_path / "dry.mcap"
    run = start("dry-run", "--live", "127.0.0.1:0", "--allow-live-changes", *AT_REST,
                "--set", "scenario.duration_s=2", "-o", str(out))
    client = connect(run.url)
    client.subscribe([SAMPLE])
    _wait_for_tick(client, 300)
    client.set_parameter("controller.gamma", 50.0)
    client.set_parameter("scenario.reference.pitch_deg", 5.0)
    client.pump(0.2)
    code, _, stderr = run.finish()
    assert code == 0, stderr
    from hil.recording import open_recording

    with open_recording(out) as rec:
        applied = [json.loads(e.message) for e in rec.events if e.name == EVENT_NAME]
        ref = rec.columns(CONTROL)["ref_pitch_rad"]
        ticks = rec.columns(SAMPLE)["tick"]
    assert [a["key"] for a in applied] == ["controller.gamma", "scenario.reference.pitch_deg"]
    first = int(ticks.searchsorted(applied[1]["tick"]))
    assert (ref[:first] == 0.0).all() and (ref[first:] == math.radians(5.0)).all()
    assert _replay(out)["identical"]
