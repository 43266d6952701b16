"""Replay and report from recordings: bit-for-bit verification, what-if runs, plots."""

from __future__ import annotations

import builtins
import json

import pytest

from hil.cli import main
from hil.recording import open_recording

CONFIG = "configs/paper_sim1.yaml"
SHORT = ["--set", "scenario.duration_s=4"]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    sim, dry = d / "sim.mcap", d / "dry.mcap"
    assert main(["simulate", CONFIG, *SHORT, "-o", str(sim), "--json"]) == 0
    assert main(["dry-run", CONFIG, "--fast", *SHORT, "-o", str(dry), "--json"]) == 0
    return sim, dry


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("which", [0, 1], ids=["simulate", "dry-run-fast"])
def test_replay_verify_reproduces_the_recorded_commands(recordings, which, capsys):
    capsys.readouterr()
    assert main(["replay", str(recordings[which]), "--verify", "--json"]) == 0
    out = _json(capsys)
    assert out["identical"] and out["ticks"] == 4000 and out["first_difference"] is None


def test_verify_fails_when_the_recorded_commands_were_not_these(recordings, tmp_path, capsys):
    # A recording whose config says mu = 10 although its commands came from mu = 20.
    from hil.recording import Recorder
    from hil.tick_topics import TOPICS

    src = open_recording(recordings[0])
    meta = dict(src.metadata)
    cfg = json.loads(meta["config"]["resolved_json"])
    cfg["controller"]["mu"] = 10.0
    meta["config"] = {**meta["config"], "resolved_json": json.dumps(cfg)}
    forged = tmp_path / "forged.mcap"
    with Recorder.open(forged, TOPICS, {k: dict(v) for k, v in meta.items()
                                        if not k.startswith("hil.recording")}) as rec:
        cols = {t: src.columns(t) for t in TOPICS}
        names = {t: [n for n, _ in TOPICS[t]] for t in TOPICS}
        for i in range(len(cols["/trms/sample"]["tick"])):
            for t in TOPICS:
                rec.log(rec.topic(t), int(cols[t]["log_time_ns"][i]),
                        tuple(cols[t][n][i].item() for n in names[t]))
    capsys.readouterr()
    assert main(["replay", str(forged), "--verify", "--json"]) == 1
    out = _json(capsys)
    assert not out["identical"] and out["first_difference"]["tick"] >= 0


def test_what_if_replay_writes_an_open_loop_recording(recordings, tmp_path, capsys):
    out_path = tmp_path / "whatif.mcap"
    capsys.readouterr()
    assert main(["replay", str(recordings[0]), "--set", "controller.mu=5", "-o",
                 str(out_path), "--json"]) == 0
    out = _json(capsys)
    assert out["open_loop"] and not out["identical"]
    rec = open_recording(out_path)
    assert rec.metadata["run"]["command"] == "replay"
    assert "open loop" in rec.metadata["run"]["backend"]
    assert any(e.name == "replay" and "never received" in e.message for e in rec.events)
    # Same measurements, different commands.
    orig = open_recording(recordings[0])
    assert (rec.columns("/trms/sample")["enc_pitch"] == orig.columns("/trms/sample")
            ["enc_pitch"]).all()
    assert (rec.columns("/trms/control")["cmd_main_mv"] != orig.columns("/trms/control")
            ["cmd_main_mv"]).any()
    # controller.mu is per axis (yaw, pitch); one number stands for both.
    assert json.loads(rec.metadata["config"]["resolved_json"])["controller"]["mu"] == [5.0, 5.0]


def test_report_of_a_recording_equals_the_run_report(recordings, capsys):
    capsys.readouterr()
    assert main(["simulate", CONFIG, *SHORT, "--no-record", "--json", "--window", "1:4"]) == 0
    run = _json(capsys)
    assert main(["report", str(recordings[0]), "--json", "--window", "1:4"]) == 0
    rep = _json(capsys)
    assert rep["ticks"] == run["ticks"]
    assert rep["windows"] == run["windows"] and rep["overall"] == run["overall"]
    assert rep["saturation_fraction"] == run["saturation_fraction"]


def test_report_reads_a_truncated_recording_with_a_warning(recordings, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    data = recordings[0].read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    capsys.readouterr()
    assert main(["report", str(cut), "--json"]) == 0
    captured = capsys.readouterr()
    rep = json.loads(captured.out.strip().splitlines()[-1])
    assert rep["truncated"] and 0 < rep["ticks"] < 4000
    assert "truncated" in captured.err


def test_report_plot_writes_the_paper_style_png(recordings, tmp_path):
    pytest.importorskip("matplotlib")
    png = tmp_path / "fig.png"
    assert main(["report", str(recordings[1]), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_plot_without_matplotlib_is_a_clear_usage_error(recordings, tmp_path, monkeypatch,
                                                        capsys):
    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name.startswith("matplotlib"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    assert main(["report", str(recordings[0]), "--plot", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "matplotlib" in err and "trms-hil[plot]" in err and "Traceback" not in err


def test_replay_of_a_missing_or_foreign_file_exits_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.mcap")]) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["report", str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 2 and "Traceback" not in err


def test_a_failed_run_still_leaves_a_readable_recording(tmp_path, capsys):
    out = tmp_path / "fail.mcap"
    assert main(["simulate", CONFIG, "--set", "limits.pitch_deg=[-35,70]", "-o", str(out),
                 "--json"]) == 1
    rec = open_recording(out)
    n = rec.topics["/trms/sample"].message_count
    assert 1000 < n < 60_000  # everything up to the failure, then the file was finalised
    assert any(e.name == "fault" and "limit" in e.message for e in rec.events)
