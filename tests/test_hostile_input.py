"""Hostile or mistaken input (issue "nothing lost", items 10-13 and the small ones): every one
is a clear line and an exit code, never a traceback, a hang or an allocation without end."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from runtime_support import ROOT, SIM1, cli, deadline, sets

from hil.recording import open_recording

DATA = ROOT / "tests" / "data"
OLD = str(DATA / "sim2_simulate_af74f60.mcap")


def _one_line_error(code: int, err: str, needle: str, expected_code: int = 2) -> None:
    assert code == expected_code, err
    assert needle in err, err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) <= 2 and len(err) < 600, err


def test_special_files_as_configs_are_refused_at_once(tmp_path):
    fifo = tmp_path / "config.yaml"
    os.mkfifo(fifo)
    with deadline(10):  # a fifo without a writer used to hang; /dev/zero grew to 18 GB
        for path, needle in (("/dev/zero", "is a device"), (str(fifo), "is a fifo"),
                             (str(tmp_path), "is a directory")):
            code, _, err = cli("check", path)
            _one_line_error(code, err, needle)


def test_a_yaml_alias_bomb_is_refused_in_a_file_and_through_set(tmp_path):
    # 343 bytes that expand to 9^9 strings: under real keys, as the was.
    lines = ["scenario:", "  description: &a [x, x, x, x, x, x, x, x, x]", "  disturbances:"]
    lines += [f"    - &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]"
              for p, c in zip("abcdefgh", "bcdefghi")]
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(lines) + "\n")
    with deadline(10):
        code, _, err = cli("check", str(path))
        _one_line_error(code, err, "YAML aliases (*a) are not accepted")
        code, _, err = cli("check", "--set", "scenario.description=[&a [1, 2], *a, *a]")
        _one_line_error(code, err, "YAML aliases (*a) are not accepted")


def test_echoed_values_are_cut_short():
    code, _, err = cli("check", "--set", "scenario.seed=[" + ",".join(["1"] * 5000) + "]")
    _one_line_error(code, err, "scenario.seed: expected an integer")


@pytest.mark.parametrize("value, needle", [
    ("1.0e+12", "expected a number <= 604800"),
    ("1e12", "expected a number <= 604800"),  # YAML 1.1 read it as a string: now a number
])
def test_durations_are_bounded(value, needle):
    code, _, err = cli("check", "--set", f"scenario.duration_s={value}")
    _one_line_error(code, err, needle)


def test_a_number_written_1e5_is_a_number():
    code, out, err = cli("check", "--set", "scenario.duration_s=1e5")
    assert code == 0, err
    assert "valid (100000000 ticks" in out


def test_a_recording_larger_than_the_free_space_is_refused_before_it_starts(tmp_path):
    code, _, err = cli("simulate", SIM1, *sets("scenario.duration_s=604800",
                                               "scenario.rate_hz=20000"),
                       "-o", str(tmp_path / "huge.mcap"))
    _one_line_error(code, err, "records about")
    assert "free" in err and not (tmp_path / "huge.mcap").exists()


def test_a_recording_passed_as_a_config_is_one_line():
    code, _, err = cli("simulate", OLD)
    _one_line_error(code, err, "is not UTF-8 text (an MCAP recording?)")


@pytest.mark.parametrize("name, needle", [
    ("out.xyz", "must end in .png, .pdf, .svg"),
    ("x.mcap", "must end in .png, .pdf, .svg"),
    ("nodir/x.png", "does not exist"),
    ("adir.png", "a directory, not a regular file"),
])
def test_bad_plot_outputs_are_one_line(tmp_path, name, needle):
    (tmp_path / "adir.png").mkdir()
    code, _, err = cli("report", OLD, "--plot", str(tmp_path / name))
    _one_line_error(code, err, needle)


@pytest.mark.parametrize("command", ["report", "replay", "recover"])
def test_bad_recording_paths_are_one_line(tmp_path, command):
    loop = tmp_path / "loop.mcap"
    loop.symlink_to(loop)
    for path, needle in ((tmp_path / ("y" * 300 + ".mcap"), "File name too long"),
                         (f"{OLD}/x.mcap", "Not a directory"),
                         (loop, "Too many levels of symbolic links")):
        extra = ("-o", str(tmp_path / "out.mcap")) if command == "recover" else ()
        code, _, err = cli(command, str(path), *extra)
        _one_line_error(code, err, needle)


@pytest.mark.parametrize("name, needle", [
    ("x" * 300, "expected at most 100 characters"),
    ("a\x00b", "without control characters"),
    ("line\nbreak", "without control characters"),
])
def test_bad_scenario_names_are_one_line(name, needle):
    code, _, err = cli("check", "--set", f"scenario.name={json.dumps(name)}")
    _one_line_error(code, err, needle)


def test_a_baud_rate_out_of_range_is_a_usage_error():
    with pytest.raises(SystemExit) as info:
        cli("run", SIM1, "--port", "/dev/ttyUSB0", "--baud", "99999999999", "--yes")
    assert info.value.code == 2


def test_ctrl_d_at_the_arm_prompt_does_not_arm(monkeypatch):
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)

    def eof(prompt=""):
        raise EOFError

    monkeypatch.setattr("builtins.input", eof)
    code, _, err = cli("run", SIM1, "--port", "/dev/ttyUSB9-not-here", "--no-record")
    _one_line_error(code, err, "not armed: no answer (end of input)")


def test_a_nan_fault_switch_is_refused_on_the_cli_and_in_a_url():
    code, _, err = cli("fake-device", "--fault", "reboot_at_s=nan")
    _one_line_error(code, err, "expected a finite number, got nan")
    code, _, err = cli("dry-run", "--backend", "inproc://fake?reboot_at_s=nan", "--no-record")
    _one_line_error(code, err, "expected a finite number, got nan")


def test_stdout_to_a_full_device_is_one_line_on_stderr():
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "hil", "check"], cwd=ROOT, stdout=full,
                              stderr=subprocess.PIPE, text=True, timeout=60)
    _one_line_error(done.returncode, done.stderr, "cannot write the output: No space left",
                    expected_code=1)


@pytest.mark.parametrize("window, needle", [
    ("0:inf", "finite seconds with 0 <= FROM < TO"),
    ("-5:3", "finite seconds with 0 <= FROM < TO"),
])
def test_windows_are_finite_and_not_negative(window, needle):
    code, _, err = cli("simulate", SIM1, "--no-record", "--window", window)
    _one_line_error(code, err, needle)


def test_replay_with_an_unknown_preset_is_refused_and_a_known_one_applies():
    code, _, err = cli("replay", OLD, "--set", "plant.preset=bogus", "--no-record")
    _one_line_error(code, err, "no preset 'bogus'")
    code, out, err = cli("replay", OLD, "--set", "plant.preset=paper-authority", "--no-record",
                         "--json")
    assert code == 0 and not json.loads(out)["identical"], err  # it changed something


def test_a_config_given_as_a_pipe_is_read_once_and_attached(tmp_path):
    out = tmp_path / "piped.mcap"
    text = (ROOT / "configs" / "paper_sim2.yaml").read_text()
    done = subprocess.run(["bash", "-c", f'"{sys.executable}" -m hil simulate <(cat '
                           f'configs/paper_sim2.yaml) --set scenario.duration_s=0.2 -o {out}'],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    rec = open_recording(out)
    assert [a.data.decode() for a in rec.attachments] == [text]
    assert rec.metadata["config"]["name"] == "paper_sim2"


def test_a_file_cut_before_its_config_says_so(tmp_path):
    good = tmp_path / "good.mcap"
    assert cli("simulate", SIM1, *sets("scenario.duration_s=0.1"), "-o", str(good))[0] == 0
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:200])  # the magic, the header, part of a schema
    code, _, err = cli("report", str(cut))
    _one_line_error(code, err, "before its config was written")
