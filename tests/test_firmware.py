"""The bridge firmware in C (``firmware/``): its generated header, its codec against the golden
vectors, and the host build on a pty driven by the Python host side."""

from __future__ import annotations

from pathlib import Path

from trms_link import cgen

ROOT = Path(__file__).resolve().parents[1]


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
