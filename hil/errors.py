"""Error types that the command line turns into clear messages and exit codes."""

from __future__ import annotations

__all__ = ["HilError", "ConfigError", "UsageError", "RunError"]


class HilError(Exception):
    """Base class: a problem the user should see as one clear line, never a traceback."""

    exit_code = 1


class ConfigError(HilError):
    """A configuration value is missing, of the wrong type, or out of range (exit code 2).

    Parameters
    ----------
    key : str
        Dotted config key (``controller.gains.A1``) or a file path.
    message : str
        What is wrong and what was expected.
    """

    exit_code = 2

    def __init__(self, key: str, message: str):
        key = key if len(key) <= 200 else key[:200] + "…"
        message = message if len(message) <= 1000 else message[:1000] + "…"
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}")


class UsageError(HilError):
    """The command line itself is wrong (exit code 2)."""

    exit_code = 2


class RunError(HilError):
    """The run started but failed: diverged, a limit was exceeded, the link was lost (exit 1)."""

    exit_code = 1
