"""The layers point one way (docs/architecture.md): each package may import the ones below it,
never one above. Read from the source's import statements (every one, function-level
imports included), so a new upward import fails here, not in a review."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CORE = ("hil.plant", "hil.estimator", "hil.dobc", "hil.dobc_reference", "hil.trms_control",
        "hil.baselines",
        "hil.references", "hil.disturbances", "hil.sensors", "hil.rig", "hil.monitor",
        "hil.report", "hil.errors", "hil.outputs")
"""The pure core: models, estimator, controller, metrics. No I/O framework, no config."""

ABOVE_CORE = ("hil.config", "hil.build", "hil.pipeline", "hil.safety", "hil.sim_device",
              "hil.simulate", "hil.replay", "hil.monitor_eval", "hil.tick_topics",
              "hil.recording", "hil.runtime", "hil.commands", "hil.cli", "hil.plots",
              "trms_link")
CONTROL_STACK = ("hil.build", "hil.pipeline", "hil.dobc", "hil.trms_control", "hil.baselines",
                 "hil.estimator",
                 "hil.plant", "hil.simulate", "hil.sim_device", "hil.replay",
                 "hil.monitor_eval", "hil.safety", "hil.tick_topics")
IO_LIBRARIES = ("serial", "mcap", "yaml", "lz4", "zstandard", "subprocess", "socket",
                "select", "termios", "tty", "pty")

RULES: list[tuple[tuple[str, ...], tuple[str, ...], str]] = [
    (("trms_link",), ("hil", "numpy", "serial", "mcap", "yaml"),
     "the link is the protocol alone: the standard library (and the optional cobs)"),
    (CORE, ABOVE_CORE + IO_LIBRARIES, "the core does no I/O and knows no config or link"),
    (("hil.config",), CONTROL_STACK + ("hil.recording", "hil.runtime", "hil.commands",
                                       "hil.cli", "trms_link"),
     "the schema layer validates data; the construction layer (hil.build) builds from it"),
    (("hil.build", "hil.pipeline", "hil.safety", "hil.sim_device", "hil.simulate",
      "hil.monitor_eval"),
     ("hil.recording", "hil.runtime", "hil.commands", "hil.cli", "hil.tick_topics",
      "hil.replay"),
     "the controller stack runs in-process; recording and the runtime sit above it"),
    (("hil.batch",), ("hil.recording", "hil.runtime", "hil.commands", "hil.cli",
                      "hil.tick_topics", "hil.replay", "hil.sweep"),
     "the batch simulator is hil.simulate over arrays: the same layer"),
    (("hil.replay", "hil.tick_topics"), ("hil.runtime", "hil.commands", "hil.cli"),
     "what a tick records and how a recording replays: used by the runtime and commands"),
    (("hil.recording",), CONTROL_STACK + ("hil.runtime", "hil.commands", "hil.cli",
                                          "hil.config", "hil.live_changes", "trms_link"),
     "recording stores packed ticks; it knows no controller, config or link (the writer "
     "gets a run's validator of live changes pickled, never by an import)"),
    (("hil.live_changes",), ("foxglove", "websockets", "hil.recording", "hil.runtime",
                             "hil.commands", "hil.cli"),
     "live changes are applied in the loop's process and validated by the config: no server"),
    (("hil.recording.reader", "hil.recording.scan", "hil.recording.repair"),
     ("hil.recording.recorder", "hil.recording.writer", "hil.recording.spawn"),
     "reading a file needs nothing of the loop side (which spawns processes)"),
    (("hil.recording.recorder", "hil.recording.spawn", "hil.recording.handoff",
      "hil.runtime", "hil.tick_topics"),
     ("foxglove", "websockets", "hil.recording.live", "hil.recording.playback"),
     "the live view's server runs in the writer's process (or hil view's), never the loop's"),
    (("hil.runtime",), ("hil.commands", "hil.cli", "hil.sweep"),
     "the runtime is used by commands"),
    (("hil.identify",), ("hil.commands", "hil.cli", "hil.runtime", "hil.sweep",
                         "hil.tick_topics", "hil.recording.recorder", "hil.recording.writer",
                         "hil.recording.spawn"),
     "identification reads recordings and simulates the model: the commands sit above it"),
    (("hil.sweep",), ("hil.commands", "hil.cli", "hil.recording", "hil.runtime.runner",
                      "hil.runtime.session", "hil.runtime.transport", "hil.runtime.backends",
                      "hil.runtime.probe"),
     "a sweep runs in-process simulations; of the runtime it uses the OS settings (rt) only"),
]


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    found = {}
    for top in ("hil", "trms_link"):
        for path in sorted((ROOT / top).rglob("*.py")):
            found[_module_name(path)] = path
    return found


def _imports(path: Path, module: str) -> set[str]:
    """Every module named by an import statement of ``path`` (relative ones resolved)."""
    return _imports_in(path.read_text(encoding="utf-8"), module, path.name == "__init__.py")


def _imports_in(source: str, module: str, is_package: bool) -> set[str]:
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names.add(base)
            # `from hil import build` imports the module hil.build
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


MODULES = _modules()


def test_the_tree_has_the_modules_the_rules_name():
    """A rule about a module that no longer exists guards nothing: renamed rooms fail here."""
    named = {p for sources, _, _ in RULES for p in sources} | set(CORE)
    named |= {p for _, forbidden, _ in RULES for p in forbidden if p.startswith("hil.")}
    missing = sorted(p for p in named if not any(_within(m, (p,)) for m in MODULES))
    assert not missing, f"rules name modules that are not in the tree: {missing}"


@pytest.mark.parametrize("sources,forbidden,why", RULES, ids=[r[0][0] for r in RULES])
def test_imports_point_down(sources, forbidden, why):
    wrong = []
    for module, path in MODULES.items():
        if not _within(module, sources):
            continue
        for name in sorted(_imports(path, module)):
            if _within(name, forbidden) and not _within(name, (module,)):
                wrong.append(f"{module} imports {name}")
    assert not wrong, f"{why}:\n  " + "\n  ".join(wrong)


def test_the_rules_catch_an_upward_import():
    """The reader of imports sees function-level, relative and from-package imports (else the
    rules above would pass on code they are meant to refuse)."""
    src = ("def f():\n    from .runtime import runner\n    import serial\n"
           "from hil import build\n")
    names = _imports_in(src, "hil.safety", is_package=False)
    assert {"hil.runtime.runner", "serial", "hil.build"} <= names
    assert _within("hil.runtime.runner", ("hil.runtime",))
    assert not _within("hil.runtimes", ("hil.runtime",))
