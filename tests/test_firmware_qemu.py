"""The bridge firmware cross-compiled for a Cortex-M4F (``firmware/target.mk``): the target
build within its budget, and the QEMU build (``make -C firmware qemu``: the core, the QEMU
board's HAL and the C plant on QEMU's ``mps2-an386``) driven by ``hil run`` over QEMU's pty.

The device conformance tests over a pty run against the QEMU build too, as the third device
of ``tests/test_emulator_pty.py``. Every test here skips, saying why, where ``make``,
``arm-none-eabi-gcc`` or ``qemu-system-arm`` is missing.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from firmware_support import FIRMWARE
from qemu_support import ARM_CC, QemuBridge, missing_tools, qemu_argv
from runtime_support import SIM1, STALL_SLACK, TRACKING_TARGETS, sets

from hil.recording import open_recording

ROOT = Path(__file__).resolve().parents[1]
ARM_BUILD = FIRMWARE / "build" / "arm"
FLASH_BUDGET = 16 * 1024
RAM_BUDGET = 4 * 1024
DURATION_S = 20
SAMPLE_COLUMNS = ("tick", "enc_yaw", "enc_pitch", "tacho_tail", "tacho_main",
                  "u_tail_in_effect_mv", "u_main_in_effect_mv")
COMMAND_COLUMNS = ("cmd_tail_mv", "cmd_main_mv")


def hil_json(*argv: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "hil.cli", *argv, "--json"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.fixture
def qemu():
    started: list[QemuBridge] = []

    def start(*args: str) -> QemuBridge:
        started.append(QemuBridge("emulate", *args))
        return started[-1]

    yield start
    for bridge in started:
        bridge.stop()


# --- the target build ------------------------------------------------------------------------


def sizes(elf: Path) -> dict[str, int]:
    """``arm-none-eabi-size -A``: each section's size (bytes)."""
    out = subprocess.run([ARM_CC.replace("gcc", "size"), "-A", str(elf)], capture_output=True,
                         text=True, check=True).stdout
    return {m[1]: int(m[2]) for m in re.finditer(r"^(\.\S+)\s+(\d+)\s+\d+$", out, re.M)}


def need_arm_tools() -> None:
    why = missing_tools("make", ARM_CC)
    if why:
        pytest.skip(why)


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?(?:\\n(\d+) bytes \(([a-z,]+)\))?"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def deepest_stack(sources: list[str], roots: tuple[str, ...], out: Path,
                  library_frame: int) -> tuple[int, list[str]]:
    """The deepest call chain from ``roots`` through the ``sources`` compiled for the target,
    from GCC's call graph with each function's frame (``-fcallgraph-info=su``): its bytes and
    the chain. A function outside the sources (libgcc's 64-bit division, memset) counts
    ``library_frame`` bytes; a frame that is not static, or a cycle, fails."""
    frames: dict[str, int | None] = {}
    calls: dict[str, set[str]] = {}
    for i, src in enumerate(sources):
        obj = out / f"{i}.o"
        subprocess.run([ARM_CC, "-std=c99", "-Os", "-ffunction-sections", "-fdata-sections",
                        "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16",
                        "-Icore", "-Iboards/common", "-fcallgraph-info=su", "-c", src,
                        "-o", str(obj)], cwd=FIRMWARE, check=True, capture_output=True)
        graph = obj.with_suffix(".ci").read_text()
        for name, size, kind in _NODE.findall(graph):
            if size:
                assert kind == "static", f"{name}: a {kind} stack frame"
                frames[name] = int(size)
            else:
                frames.setdefault(name, None)
        for a, b in _EDGE.findall(graph):
            calls.setdefault(a, set()).add(b)

    def depth(fn: str, path: tuple[str, ...]) -> tuple[int, list[str]]:
        assert fn not in path, f"recursion: {' -> '.join(path + (fn,))}"
        own = frames.get(fn)
        best = (0, [])
        for callee in calls.get(fn, ()):
            best = max(best, depth(callee, path + (fn,)))
        return (library_frame if own is None else own) + best[0], [fn, *best[1]]

    return max(depth(root, ()) for root in roots)


def test_the_target_build_keeps_the_core_within_16_kib_of_flash_and_4_kib_of_ram(tmp_path):
    """``make target`` builds the NUCLEO-F446RE image and the core against a HAL that does
    nothing; the core's flash (vector table, code, constants, initial data) and RAM (data,
    bss and the stack it reserves) are within budget, and the stack reserved holds the
    deepest call chain of the core (GCC's own frame sizes, not a guess)."""
    need_arm_tools()
    proc = subprocess.run(["make", "-C", str(FIRMWARE), "target"], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "trms-core-stub.elf" in proc.stdout and "trms-bridge-nucleo-f446re.elf" in proc.stdout
    core = sizes(ARM_BUILD / "trms-core-stub.elf")
    flash = core[".isr_vector"] + core[".text"] + core.get(".ARM.exidx", 0) + core[".data"]
    ram = core[".data"] + core[".bss"] + core[".stack"]
    assert 1024 <= core[".text"] and flash <= FLASH_BUDGET, core
    assert ram <= RAM_BUDGET, core
    need, chain = deepest_stack(
        ["core/trms_frame.c", "core/trms_msg.c", "core/trms_device.c", "core/trms_bridge.c",
         "boards/stub/stub.c", "boards/common/cm4_start.c"], ("cm4_reset",), tmp_path,
        library_frame=64)
    assert 200 < need <= core[".stack"], (need, chain)
    board = sizes(ARM_BUILD / "trms-bridge-nucleo-f446re.elf")
    assert board[".text"] > core[".text"]  # the port adds its HAL to the same core
    board_need, chain = deepest_stack(
        ["core/trms_frame.c", "core/trms_msg.c", "core/trms_device.c", "core/trms_bridge.c",
         "boards/nucleo-f446re/board.c", "boards/common/cm4_start.c"], ("cm4_reset",),
        tmp_path, library_frame=64)
    assert need <= board_need <= board[".stack"], (board_need, chain)


# --- the QEMU build ----------------------------------------------------------------------------


def recorded(path: Path) -> dict[str, np.ndarray]:
    rec = open_recording(path)
    sample, control = rec.columns("/trms/sample"), rec.columns("/trms/control")
    return {**{c: sample[c] for c in SAMPLE_COLUMNS}, **{c: control[c] for c in COMMAND_COLUMNS}}


def test_hil_run_against_the_qemu_device_meets_the_tracking_targets_as_the_dry_run(qemu,
                                                                                   tmp_path):
    """A shortened paper_sim1 (20 s) on the Cortex-M4F image under QEMU: the TRMS plant in C,
    built with newlib's libm, inside the firmware, lockstep.

    What is compared with ``hil dry-run --fast`` (the Python emulator): the tracking targets
    that fall within 20 s (the 15..30 s target over 15..20 s; the 50..60 s target lies
    beyond the run), met by both; and the recordings: every tick's encoder and tacho counts
    and outputs in effect (the device's samples) and the controller's commands, equal, tick
    for tick. Newlib's libm is not the host's: the plant's states may differ in their last
    bits (about 3e-14 when the plant alone ran under QEMU), which the protocol does not
    show; the counts rounded from them are what is compared, exactly, and with equal counts
    the controller's commands are equal too.

    A lockstep device's watchdog runs on the wall clock, and so does the host's link timeout:
    QEMU and the host share a loaded machine, and a stall of 20 or 100 ms is no subject here,
    so both runs get runtime_support's STALL_SLACK (the samples depend on neither while
    neither fires)."""
    dev = qemu("--lockstep")  # the built-in preset: paper_sim1's
    targets = [((a, min(b, DURATION_S)), bound) for (a, b), bound in TRACKING_TARGETS
               if a < DURATION_S]
    assert targets, "no tracking target starts within the shortened run"
    windows = [arg for (a, b), _ in targets for arg in ("--window", f"{a:g}:{b:g}")]
    short = [*sets(f"scenario.duration_s={DURATION_S}", *STALL_SLACK), *windows]
    run = hil_json("run", SIM1, "--port", dev.where, "--yes", *short, "-o",
                   str(tmp_path / "qemu.mcap"))
    dry = hil_json("dry-run", SIM1, "--fast", *short, "-o", str(tmp_path / "dry.mcap"))
    ticks = DURATION_S * 1000
    assert run["ticks"] == dry["ticks"] == ticks and run["link"]["samples_lost"] == 0
    assert run["device"]["device_uid"] == "0x554d45514d525454"  # "TTRMQEMU": the QEMU image
    for report in (run, dry):
        for window, bound_deg in targets:
            (w,) = [w for w in report["windows"] if (w["from_s"], w["to_s"]) == window]
            assert w["ticks"] == round((window[1] - window[0]) * 1000)
            for axis in ("yaw", "pitch"):
                assert w[axis]["max_abs_err_deg"] < bound_deg, (axis, w[axis])
    on_qemu, emulated = recorded(tmp_path / "qemu.mcap"), recorded(tmp_path / "dry.mcap")
    assert np.array_equal(on_qemu["tick"], np.arange(ticks))
    for name in (*SAMPLE_COLUMNS, *COMMAND_COLUMNS):
        assert np.array_equal(on_qemu[name], emulated[name]), name
    # Not a vacuous comparison: the commands move, and the outputs follow them a tick late.
    assert np.count_nonzero(np.diff(on_qemu["cmd_main_mv"])) > 1000
    assert np.array_equal(on_qemu["u_main_in_effect_mv"][1:], on_qemu["cmd_main_mv"][:-1])
    code, err = dev.stop()
    assert code == 0 and "lockstep device, TRMS plant, default preset" in err


def test_hil_probe_bump_passes_against_the_qemu_device_serving_an_exported_plant(qemu,
                                                                                 tmp_path):
    """paper_exp1's plant (at rest, as the probe needs) goes to the firmware as the params
    file hil export-plant writes, read by semihosting."""
    params = tmp_path / "exp1.params"
    export = subprocess.run([sys.executable, "-m", "hil.cli", "export-plant",
                             "configs/paper_exp1.yaml", "-o", str(params)], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert export.returncode == 0, export.stderr
    dev = qemu("--lockstep", "--params", str(params))
    # Its subject is the bump, not the watchdog or the link timeout, which in lockstep run on
    # the wall clock of a shared machine (each tripped once in a clean-clone CI run).
    probe = hil_json("probe", "configs/paper_exp1.yaml", "--port", dev.where, "--bump", "--yes",
                     *sets(*STALL_SLACK))
    assert probe["bump"]["passed"], probe["bump"]
    assert "TRMS plant of the params file" in dev.stop()[1]


@pytest.mark.parametrize("argv, message", [
    (["--bogus"], "unknown argument --bogus"),
    (["--plant", "elbow"], "--plant elbow: expected trms or integrator"),
    (["--plant"], "--plant needs a value"),
    (["--plant", "integrator", "--params", "p.txt"], "takes no --params"),
    (["--params", "no-such.params"], "--params no-such.params: no-such.params: cannot open"),
])
def test_qemu_build_usage_mistakes_are_one_line_and_end_qemu_with_2(argv, message):
    proc = subprocess.run(qemu_argv("emulate", *argv), capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
