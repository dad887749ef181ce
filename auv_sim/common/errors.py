"""The project's errors for what the command line reports as one line. Every malformed file, setting
or option raises a subclass of :class:`InputError` whose message names the file, table and key (or
the option) and the bad value (exit status 2); a failure to write an output (a full disk, a
read-only folder) raises :class:`OutputError` naming the file (exit status 74)."""

from __future__ import annotations

import os

EXIT_BAD_INPUT = 2
EXIT_IO_ERROR = 74  # EX_IOERR of sysexits.h


class InputError(ValueError):
    """Bad input; the message says where and what."""


class OutputError(OSError):
    """An output could not be written (ENOSPC, EROFS, EACCES, EIO...): an OSError whose ``filename``
    is the output's final name (never its temporary one); ``str()`` is ``FILE: reason``."""

    def __init__(self, errno: int | None, reason: str, filename: "str | os.PathLike"):
        super().__init__(errno, reason, os.fspath(filename))

    @classmethod
    def wrap(cls, error: BaseException, filename: "str | os.PathLike") -> "OutputError":
        """``error`` (an OSError, or a writer library's error) as the failure to write ``filename``."""
        errno = getattr(error, "errno", None)
        reason = getattr(error, "strerror", None) or (os.strerror(errno) if errno else None) or str(error)
        return cls(errno, reason, filename)

    def __str__(self) -> str:
        return f"{self.filename}: {self.strerror}"
