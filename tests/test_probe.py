"""``hil probe``: identity, live unarmed readings, and the bump test that names a channel
wired the wrong way round (the fake device's ``invert=CHANNEL``)."""

from __future__ import annotations

import json
import math

import pytest
from runtime_support import ROOT, cli, sets

from hil.build import load_config
from hil.errors import RunError
from hil.runtime.backends import open_backend
from hil.runtime.probe import Probe, judge
from trms_link.codec import TO_DEVICE, Arm, Configure, Deframer, DeviceState

EXP1 = str(ROOT / "configs" / "paper_exp1.yaml")
CHANNELS = ("enc_yaw", "enc_pitch", "tacho_tail", "tacho_main", "out_tail", "out_main")


def _bump(url: str, *overrides: str) -> tuple[int, dict, str]:
    code, out, err = cli("probe", EXP1, "--port", url, "--bump", "--yes", "--json",
                         *sets(*overrides))
    return code, json.loads(out), err


def test_the_emulator_passes_the_bump_test_and_ends_disarmed():
    code, rep, err = _bump("inproc://emulator?mode=lockstep")
    assert code == 0, err
    chans = rep["bump"]["channels"]
    assert list(chans) == ["out_tail", "tacho_tail", "enc_yaw", "out_main", "tacho_main",
                           "enc_pitch"]
    assert rep["bump"]["passed"] and all(c["result"] == "pass" for c in chans.values())
    # Measured as the model says (the emulator is the model): same sign, similar size.
    for name in ("tacho_tail", "enc_yaw", "tacho_main", "enc_pitch"):
        assert chans[name]["measured"] == pytest.approx(chans[name]["expected"], rel=0.3)
    assert chans["out_tail"]["measured"] == 0.5  # the device applied the pulse
    assert rep["device"]["voltage_limit_mv"] == 500  # armed with the low limit
    assert rep["safe_stop"] == "commanded 0 V and DISARM; the device acknowledged"


@pytest.mark.parametrize("channel", CHANNELS)
def test_an_inverted_channel_is_named_and_only_that_one(channel):
    code, rep, err = _bump(f"inproc://fake?mode=lockstep&invert={channel}")
    assert code == 1
    results = {name: c["result"] for name, c in rep["bump"]["channels"].items()}
    assert results[channel] == "reversed"
    assert all(r == "pass" for name, r in results.items() if name != channel), results
    assert f"the bump test failed on {channel}" in err
    assert rep["safe_stop"] == "commanded 0 V and DISARM; the device acknowledged"


def test_a_rig_wired_as_its_config_says_passes():
    """Reversed channels and a rest-pitch zero in the config, a device wired that way (the
    emulator follows the config's rig: section): the host's map undoes it, the probe passes."""
    code, rep, err = _bump("inproc://emulator?mode=lockstep", "rig.enc_yaw.sign=-1",
                           "rig.out_main.sign=-1", "rig.tacho_tail.sign=-1",
                           "rig.enc_pitch.zero.kind=rest")
    assert code == 0, err
    assert rep["bump"]["passed"]


def test_after_a_bump_on_a_free_running_device_nothing_is_latched():
    """The device is disarmed before the analysis: a free-running device's watchdog (20 ms)
    would latch a fault while the probe computes the model's response."""
    cfg = load_config(EXP1)
    backend = open_backend("inproc://emulator?mode=free-run", cfg)
    probe = Probe(cfg, backend.transport, 7, lambda *a: None)
    try:
        probe.connect(bump=True)
        probe.wait_still()
        result = probe.bump()
    finally:
        probe.close()
    device = backend.transport.device
    assert result["passed"], result
    assert device.faults == 0 and device.state is not DeviceState.ARMED
    assert device.outputs_mv == (0, 0)


def test_the_garbage_collector_stays_off_while_the_bump_is_armed():
    """A full collection with a large heap takes tens of ms, more than a 20 ms watchdog: the
    armed phase runs with the collector off (and everything before it frozen), as the run
    loop's does; it is back on afterwards."""
    import gc

    cfg = load_config(EXP1)
    backend = open_backend("inproc://emulator?mode=lockstep", cfg)
    probe = Probe(cfg, backend.transport, 7, lambda *a: None)
    during = []
    try:
        probe.connect(bump=True)
        probe.wait_still()
        result = probe.bump(progress=lambda line: during.append(gc.isenabled()))
    finally:
        probe.close()
    assert result["passed"], result
    assert during == [False, False]  # one line before each rotor's pulse
    assert gc.isenabled()


def test_streaming_never_arms_and_shows_the_beam_moved_by_hand():
    cfg = load_config(EXP1)
    backend = open_backend("inproc://emulator?mode=lockstep", cfg)
    device = backend.transport.device
    probe = Probe(cfg, backend.transport, 7, lambda *a: None)
    shown = []

    def show(reading):
        shown.append(reading)
        if len(shown) == 3:  # a person turns the beam to yaw 30° by hand
            x = device.plant.x
            device.plant.x = (math.radians(30.0), *x[1:])

    try:
        probe.connect(bump=False)
        summary = probe.stream(2.0, 0.25, show)
    finally:
        probe.close()
    assert summary["samples"] >= 2000 and 2.0 <= summary["seconds"] < 2.1
    assert all(r["status"] == "LOCKSTEP|CONFIGURED" for r in shown)  # never ARMED
    assert shown[0]["counts"]["enc_pitch"] == round(math.radians(-37.5) * 4096 / (2 * math.pi))
    assert shown[-1]["yaw_deg"] == pytest.approx(30.0, abs=0.1)
    assert shown[-1]["counts"]["enc_yaw"] == round(4096 * 30 / 360)
    assert summary["ranges"]["yaw_deg"][1] == pytest.approx(30.0, abs=0.1)
    assert device.state is not DeviceState.ARMED and device.outputs_mv == (0, 0)


def test_the_stream_prints_readings_and_link_counters():
    code, out, err = cli("probe", EXP1, "--port", "inproc://emulator?mode=lockstep",
                         "--seconds", "1")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("device: protocol 1.0, firmware 0.1.0, uid 0x454d554c41544f52")
    assert "voltage limit ±2500 mV, mode lockstep" in lines[1]
    readings = [line for line in lines if line.startswith("t ")]
    assert len(readings) >= 2
    assert "pitch  -37.53° (-427)" in readings[0] and "CONFIGURED" in readings[0]
    assert "frames" in readings[-1] and "bad 0" in readings[-1]


def test_a_beam_that_is_not_still_is_refused_before_arming():
    """paper_sim1 starts at pitch -30°, away from rest: the beam swings, the probe would
    misread the directions, so it refuses, and no ARM is ever sent."""
    code, out, err = cli("probe", str(ROOT / "configs" / "paper_sim1.yaml"), "--port",
                         "inproc://emulator?mode=lockstep", "--bump", "--yes", "--json",
                         *sets("probe.still_timeout_s=2"))
    assert code == 1
    assert "the beam is not still" in err and "probe.still_timeout_s" in err
    assert "bump" not in json.loads(out)
    cfg = load_config(str(ROOT / "configs" / "paper_sim1.yaml"), ["probe.still_timeout_s=1"])
    backend = open_backend("inproc://emulator?mode=lockstep", cfg)
    sent = []
    deframer = Deframer(TO_DEVICE)
    write = backend.transport.write
    backend.transport.write = lambda data: (sent.extend(deframer.feed(data)), write(data))
    probe = Probe(cfg, backend.transport, 7, lambda *a: None)
    with pytest.raises(RunError, match="the beam is not still"):
        try:
            probe.connect(bump=True)
            probe.wait_still()
        finally:
            probe.close()
    assert not any(type(m) is Arm for m in sent) and any(type(m) is Configure for m in sent)


def test_bump_without_yes_and_without_a_terminal_refuses_to_arm(monkeypatch):
    monkeypatch.setattr("sys.stdin.isatty", lambda: False)
    code, _, err = cli("probe", "--port", "inproc://emulator?mode=lockstep", "--bump")
    assert code == 2 and "pass --yes" in err


def test_a_ctrl_c_during_the_bump_leaves_the_device_at_0_v_and_disarmed():
    cfg = load_config(EXP1)
    backend = open_backend("inproc://emulator?mode=free-run", cfg)
    probe = Probe(cfg, backend.transport, 7, lambda *a: None)
    device = backend.transport.device

    def interrupt_at_main(line: str) -> None:
        if line.startswith("main"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        try:
            probe.connect(bump=True)
            probe.bump(interrupt_at_main)
        finally:
            outcome = probe.close()
    assert outcome == "commanded 0 V and DISARM; the device acknowledged"
    assert device.state is not DeviceState.ARMED and device.outputs_mv == (0, 0)


def test_a_bump_voltage_above_the_input_limit_is_a_config_error():
    code, _, err = cli("probe", "--port", "inproc://emulator?mode=lockstep", "--bump", "--yes",
                       *sets("probe.bump_v=3"))
    assert code == 2 and "probe.bump_v" in err


@pytest.mark.parametrize("speed, angle, expected", [
    (50, 4, ("pass", "pass", "pass")),
    (-50, -4, ("reversed", "pass", "pass")),
    (-50, 4, ("pass", "reversed", "pass")),
    (50, -4, ("pass", "pass", "reversed")),
    (1, 0.1, ("no motion", "unknown", "unknown")),
    (1, 4, ("pass", "no motion", "pass")),
    (50, 0.1, ("pass", "pass", "no motion")),
])
def test_judge_reads_the_two_observations_of_a_pulse(speed, angle, expected):
    verdict = judge(speed, angle, min_speed=5, min_angle=0.5)
    assert (verdict["output"], verdict["tacho"], verdict["encoder"]) == expected
