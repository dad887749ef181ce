"""Reading the project's TOML data files (coefficient sets, scenarios, campaigns) by name or path."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

# A data file's name, also used for output files: no path separators, no leading dot.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")


def is_plain_name(name: str) -> bool:
    """True for a name that is safe as a file name (letters, digits, ``._+-``; no separators)."""
    return isinstance(name, str) and NAME_PATTERN.fullmatch(name) is not None and ".." not in name


def named_path(name_or_path: "str | Path", folder: Path) -> Path:
    """Where a name or path points: a ``.toml`` path as given, otherwise ``folder/NAME.toml``."""
    p = Path(name_or_path)
    return p if p.suffix == ".toml" else folder / f"{name_or_path}.toml"


def read_named(name_or_path: "str | Path", folder: Path, kind: str, error: type[Exception]) -> tuple[dict, Path]:
    """The decoded document and its path (:func:`named_path`). Unknown names, missing or unreadable
    files, non-UTF-8 text and malformed TOML raise ``error`` naming the file."""
    p = named_path(name_or_path, folder)
    if Path(name_or_path).suffix != ".toml" and (not is_plain_name(str(name_or_path)) or not p.is_file()):
        known = ", ".join(sorted(q.stem for q in folder.glob("*.toml")))
        raise error(f"unknown {kind} {str(name_or_path)!r} (give a name or a path ending in .toml); "
                    f"known: {known}")
    try:
        text = p.read_bytes().decode("utf-8")
        return tomllib.loads(text), p
    except FileNotFoundError:
        raise error(f"{kind} file not found: {p}") from None
    except IsADirectoryError:
        raise error(f"{kind} file {p} is a directory") from None
    except UnicodeDecodeError as e:
        raise error(f"{p}: not UTF-8 text (byte {e.start}: {e.reason})") from None
    except OSError as e:
        raise error(f"{p}: cannot read: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{p}: malformed TOML: {e}") from None
