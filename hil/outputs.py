"""Output files: what a command may write to, and what it never touches.

Every command that writes a file (``-o`` of a run or a replay, ``report --plot``, ``recover
-o``) asks :func:`claim_output` first. The rules, the same everywhere:

- only a **regular file** is ever written: a device node (``/dev/null``, ``/dev/full``), a
  fifo, a directory, or a link to one of them is refused (exit 2) before anything runs;
- an **existing file is refused** unless the user passes ``--force`` (then it is replaced);
- a **new file is created exclusively** (``O_EXCL``): two runs started in the same second get
  two files, never one shared one (:func:`create_unique` numbers the default names);
- the program **removes only a file it created** itself, and only when no run took place
  (:meth:`Claim.discard`); a file that existed before is never unlinked.
"""

from __future__ import annotations

import errno
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from hil.errors import UsageError

__all__ = ["Claim", "claim_output", "create_unique", "check_output_path"]

MAX_NAME = 255
"""Longest file name (bytes) most file systems take."""


@dataclass
class Claim:
    """A path a command may write, and whether the command created the file."""

    path: Path
    created: bool
    """True when this program created the file (it did not exist): only then may it remove
    it again, when nothing was written (a run that never started)."""

    def discard(self) -> None:
        """Remove the file if this program created it; never a file that was there before."""
        if self.created:
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a fifo"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_output_path(path: Path, option: str, force: bool) -> bool:
    """Refuse ``path`` as an output unless it is creatable, or an existing regular file and
    ``force``. Returns whether it exists. Raises :class:`UsageError` naming ``option``."""
    if len(os.fsencode(path.name)) > MAX_NAME:
        raise UsageError(f"{option} {str(path)[:80]}…: the file name is longer than "
                         f"{MAX_NAME} bytes")
    if "\0" in str(path):
        raise UsageError(f"{option}: a path cannot contain a NUL byte")
    try:
        st = os.stat(path)  # follows links: a link to /dev/null is /dev/null
    except FileNotFoundError:
        if os.path.islink(path):
            raise UsageError(f"{option} {path}: a link to nothing ({os.readlink(path)}); "
                             "remove it or choose another name") from None
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise UsageError(f"{option} {path}: the folder {parent} does not exist") from None
        return False
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UsageError(f"{option} {path}: a loop of symbolic links") from None
        if exc.errno == errno.ENOTDIR:
            raise UsageError(f"{option} {path}: a part of the path is a file, not a "
                             "folder") from None
        raise UsageError(f"{option} {path}: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"{option} {path}: {_kind(st.st_mode)}, not a regular file; output "
                         "goes to regular files only")
    if not force:
        raise UsageError(f"{option} {path} exists; pass --force to replace it (nothing was "
                         "written)")
    return True


def claim_output(path: str | os.PathLike[str], option: str, force: bool) -> Claim:
    """Check ``path`` (:func:`check_output_path`) and create it: exclusively when new,
    truncated when it exists and ``force``. The file exists (empty) on return."""
    path = Path(path)
    existed = check_output_path(path, option, force)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if existed else os.O_EXCL)
    flags |= getattr(os, "O_NOFOLLOW", 0) if not existed else 0
    try:
        fd = os.open(path, flags, 0o644)
    except FileExistsError:
        raise UsageError(f"{option} {path} appeared while it was being created (another "
                         "program?); nothing was written") from None
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot create it: {exc.strerror}") from None
    os.close(fd)
    return Claim(path, created=not existed)


def create_unique(folder: Path, stem: str, suffix: str) -> Claim:
    """Create ``folder/stem.suffix`` exclusively, or ``stem_2``, ``stem_3``… when taken (by a
    run started in the same second): every run gets a file of its own."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = stem[:MAX_NAME - len(suffix) - 8]
    for n in range(1, 10_000):
        path = folder / (f"{stem}{suffix}" if n == 1 else f"{stem}_{n}{suffix}")
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            continue
        except OSError as exc:
            raise UsageError(f"cannot create a recording in {folder}: {exc.strerror}") from None
        os.close(fd)
        return Claim(path, created=True)
    raise UsageError(f"{folder}: 9 999 recordings named {stem}…; choose a name with -o")
