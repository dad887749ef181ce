"""Atomic, durable output: every file is written under a temporary name in its folder, flushed to
disk and renamed into place (the folder flushed after), so neither a kill nor a crash of the machine
leaves a truncated file under the final name. Files are created with the umask's mode (0644 under
umask 022), as ``open()`` would; a write that fails is an :class:`OutputError` naming the file."""

from __future__ import annotations

import os
import secrets
import stat
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError, OutputError

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def check_replaceable(path: "str | Path", option: str | None = None) -> Path:
    """Refuse (:class:`InputError`) an output path that exists and is not a regular file: a FIFO,
    a device, a socket or a folder is never replaced by a file."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except OSError:
        return path  # absent (or a dangling link): nothing to protect
    for test, kind in _KINDS:
        if test(mode):
            where = f"{option} {path}" if option else str(path)
            raise InputError(f"{where}: is {kind}, not a regular file; refusing to replace it")
    return path


def temporary_name(path: Path) -> Path:
    """Create an empty, unique temporary file beside ``path`` (same folder, so the rename is atomic),
    with mode 0666 less the umask (``tempfile.mkstemp`` would give 0600 whatever the umask)."""
    path = Path(path)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.part"
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666))
            return tmp
        except FileExistsError:
            continue


def sync_file(path: Path) -> None:
    """Flush ``path``'s data to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def sync_folder(folder: Path) -> None:
    """Flush ``folder``'s entries (a rename in it) to disk; a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a folder; the rename itself is still atomic
    finally:
        os.close(fd)


def replace(tmp: Path, path: Path) -> None:
    """Rename the written temporary ``tmp`` onto ``path`` after flushing it (the caller syncs the
    folder); a failure is an :class:`OutputError` naming ``path``."""
    check_replaceable(path)
    try:
        sync_file(tmp)
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError.wrap(e, path) from e


@contextmanager
def atomic_path(path: "str | Path"):
    """Yield a temporary path to write; on success it replaces ``path`` (durably), on error it is
    removed. An OSError while writing it is re-raised as an :class:`OutputError` naming ``path``."""
    path = Path(path)
    check_replaceable(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_name(path)
    except OSError as e:
        raise OutputError.wrap(e, path) from e
    try:
        try:
            yield tmp
        except OSError as e:
            raise OutputError.wrap(e, path) from e
        replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    sync_folder(path.parent)


def write_text(path: "str | Path", text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def output_folder(path: "str | Path", option: str = "--out") -> Path:
    """Create ``path`` if needed and check that files can be written in it, before any work is done;
    an empty name, a file in the way or a folder that cannot be written is an :class:`InputError`
    naming ``option``."""
    if str(path) == "":
        raise InputError(f"{option} '': expected a folder name")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        temporary_name(path / "probe").unlink()
    except OSError as e:
        raise InputError(f"{option} {path}: cannot write there ({e.strerror or e})") from None
    return path


def output_file(path: "str | Path", option: str = "--out") -> Path:
    """Check that ``path`` can be written as a file (its folder is created) before any work is done:
    an empty name, a folder, a FIFO or a device is an :class:`InputError` naming ``option``."""
    if str(path) == "":
        raise InputError(f"{option} '': expected a file name")
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder, expected a file name")
    check_replaceable(path, option)
    output_folder(path.parent, f"{option} {path}: folder")
    return path
