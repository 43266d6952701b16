"""Output files (issue "nothing lost", items 1-4): the program writes only regular files,
refuses an existing one without --force, gives every run a file of its own, and never
removes or truncates a file it did not create."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from runtime_support import ROOT, SIM1, cli, sets

from hil.errors import UsageError
from hil.outputs import check_output_path, claim_output, create_unique
from hil.recording import open_recording

SHORT = sets("scenario.duration_s=0.2")
LOCKSTEP = "inproc://emulator?mode=lockstep"


@pytest.fixture
def specials(tmp_path):
    """A fifo, a link to it, a directory and (as root) a character device node like
    /dev/null: none is a regular file."""
    made = {}
    made["fifo"] = tmp_path / "fifo"
    os.mkfifo(made["fifo"])
    made["link to a fifo"] = tmp_path / "to_fifo.mcap"
    made["link to a fifo"].symlink_to(made["fifo"])
    made["directory"] = tmp_path / "dir.mcap"
    made["directory"].mkdir()
    try:
        made["character device"] = tmp_path / "null"
        os.mknod(made["character device"], 0o666 | 0o020000, os.makedev(1, 3))
    except PermissionError:
        del made["character device"]
    return made


def _kind(path) -> str:
    import stat

    mode = os.lstat(path).st_mode
    return "link" if stat.S_ISLNK(mode) else "fifo" if stat.S_ISFIFO(mode) else \
        "dir" if stat.S_ISDIR(mode) else "chr" if stat.S_ISCHR(mode) else "file"


@pytest.mark.parametrize("command", ["simulate", "dry-run"])
def test_output_to_a_special_file_is_refused_and_the_file_is_left_alone(specials, command):
    for what, path in specials.items():
        before = _kind(path)
        extra = ("--backend", LOCKSTEP) if command == "dry-run" else ()
        code, _, err = cli(command, SIM1, *extra, *SHORT, "-o", str(path), "--force")
        assert code == 2, (what, err)
        assert "not a regular file" in err or "is a directory" in err or "directory" in err, err
        assert os.path.lexists(path) and _kind(path) == before, what


def test_an_existing_file_is_refused_without_force_on_every_command(tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text((ROOT / "configs" / "paper_sim1.yaml").read_text())
    original = mine.read_bytes()
    rec = tmp_path / "r.mcap"
    assert cli("simulate", SIM1, *SHORT, "-o", str(rec))[0] == 0
    recorded = rec.read_bytes()
    for args in (("simulate", str(mine), *SHORT, "-o", str(mine)),
                 ("dry-run", SIM1, "--backend", LOCKSTEP, *SHORT, "-o", str(mine)),
                 ("replay", str(rec), "--set", "controller.mu=10", "-o", str(rec)),
                 ("replay", str(rec), "--set", "controller.mu=10", "-o", str(mine)),
                 ("report", str(rec), "--plot", str(tmp_path / "exists.png")),
                 ("recover", str(rec), "-o", str(mine))):
        (tmp_path / "exists.png").write_bytes(b"keep")
        code, _, err = cli(*args)
        assert code == 2 and "exists; pass --force" in err or "is the recording" in err, (
            args, err)
    assert mine.read_bytes() == original and rec.read_bytes() == recorded
    assert (tmp_path / "exists.png").read_bytes() == b"keep"


def test_replay_never_writes_over_the_recording_it_reads_even_with_force(tmp_path):
    rec = tmp_path / "r.mcap"
    assert cli("simulate", SIM1, *SHORT, "-o", str(rec))[0] == 0
    recorded = rec.read_bytes()
    link = tmp_path / "hard.mcap"
    os.link(rec, link)
    for target in (rec, link):
        code, _, err = cli("replay", str(rec), "--set", "controller.mu=10", "-o", str(target),
                           "--force")
        assert code == 2 and "is the recording being replayed" in err
    assert rec.read_bytes() == recorded


def test_force_replaces_an_existing_regular_file(tmp_path):
    out = tmp_path / "again.mcap"
    out.write_bytes(b"old")
    code, _, err = cli("simulate", SIM1, *SHORT, "-o", str(out), "--force")
    assert code == 0, err
    assert open_recording(out).columns("/trms/sample")["tick"].size == 200


def test_a_run_that_cannot_open_its_port_leaves_an_existing_file_whole(tmp_path):
    precious = tmp_path / "precious.mcap"
    precious.write_bytes(b"a week of data")
    for extra in ((), ("--force",)):
        code, _, err = cli("run", SIM1, "--port", "/dev/ttyUSB9-not-here", "--yes", "-o",
                           str(precious), *extra)
        assert code in (1, 2), err
        assert precious.read_bytes() == b"a week of data", extra


def test_a_run_that_cannot_start_removes_only_the_file_it_created(tmp_path):
    new = tmp_path / "new.mcap"
    code, _, err = cli("run", SIM1, "--port", "/dev/ttyUSB9-not-here", "--yes", "-o", str(new))
    assert code == 1 and "cannot open" in err
    assert not new.exists()


def test_runs_started_in_the_same_second_get_files_of_their_own(tmp_path):
    claims = [create_unique(tmp_path, "20261216-120000_paper_sim1_simulate", ".mcap")
              for _ in range(3)]
    assert [c.path.name for c in claims] == [
        "20261216-120000_paper_sim1_simulate.mcap", "20261216-120000_paper_sim1_simulate_2.mcap",
        "20261216-120000_paper_sim1_simulate_3.mcap"]
    # Three real processes at once, as `for mu in ...; do hil simulate ... & done` starts them.
    procs = [subprocess.Popen([sys.executable, "-m", "hil", "simulate", SIM1, *SHORT, "--set",
                               f"controller.mu={mu}"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for mu in (10, 15, 20)]
    errs = [p.communicate(timeout=120)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errs
    files = sorted((tmp_path / "recordings").glob("*.mcap"))
    assert len(files) == 3, files
    mus = set()
    for f in files:
        rec = open_recording(f)
        assert rec.columns("/trms/sample")["tick"].size == 200
        import json

        mus.add(tuple(json.loads(rec.metadata["config"]["resolved_json"])["controller"]["mu"]))
    assert mus == {(10.0, 10.0), (15.0, 15.0), (20.0, 20.0)}  # mu: one gain per axis


def test_recover_through_a_hard_link_is_refused_and_the_input_kept(tmp_path):
    good = tmp_path / "good.mcap"
    assert cli("simulate", SIM1, *SHORT, "-o", str(good))[0] == 0
    data = good.read_bytes()
    hard = tmp_path / "hard.mcap"
    os.link(good, hard)
    soft = tmp_path / "soft.mcap"
    soft.symlink_to(good)
    for target in (hard, soft):
        code, _, err = cli("recover", str(good), "-o", str(target), "--force")
        assert code == 2 and "is the same file as" in err
    assert good.read_bytes() == data


def test_a_failed_recover_leaves_no_partial_output(tmp_path, monkeypatch):
    from mcap.writer import Writer

    from hil.recording import recover

    good = tmp_path / "good.mcap"
    assert cli("simulate", SIM1, *SHORT, "-o", str(good))[0] == 0
    out = tmp_path / "fixed.mcap"
    out.write_bytes(b"the previous fixed file")

    def disk_full(self):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Writer, "finish", disk_full)
    with pytest.raises(OSError, match="No space left"):
        recover(good, out)
    assert out.read_bytes() == b"the previous fixed file"  # replaced whole or not at all
    assert not list(tmp_path.glob(".fixed.mcap.partial-*"))
    monkeypatch.undo()
    recover(good, out)
    assert open_recording(out).columns("/trms/sample")["tick"].size == 200


def test_claims_check_the_path_before_anything_runs(tmp_path):
    with pytest.raises(UsageError, match="the folder .* does not exist"):
        check_output_path(tmp_path / "no" / "x.mcap", "-o", False)
    with pytest.raises(UsageError, match="longer than 255 bytes"):
        check_output_path(tmp_path / ("x" * 300), "-o", False)
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(UsageError, match="a part of the path is a file"):
        check_output_path(f / "x.mcap", "-o", False)
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    with pytest.raises(UsageError, match="loop of symbolic links"):
        check_output_path(loop, "-o", True)
    claim = claim_output(tmp_path / "new.mcap", "-o", False)
    assert claim.created and claim.path.exists()
    claim.discard()
    assert not claim.path.exists()
    kept = claim_output(f, "-o", True)
    kept.discard()
    assert f.exists()  # not created by the claim: never removed
