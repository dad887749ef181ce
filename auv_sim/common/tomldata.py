"""Reading the project's TOML data files (coefficient sets, scenarios) by name or path."""

from __future__ import annotations

import tomllib
from pathlib import Path


def read_named(name_or_path: "str | Path", folder: Path, kind: str, error: type[Exception]) -> tuple[dict, Path]:
    """The decoded document and its path: a ``.toml`` path as given, otherwise ``folder/NAME.toml``.
    Unknown names, missing files and malformed TOML raise ``error`` naming the file."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = folder / f"{name_or_path}.toml"
        if not p.exists():
            known = ", ".join(sorted(q.stem for q in folder.glob("*.toml")))
            raise error(f"unknown {kind} {str(name_or_path)!r}; known: {known}")
    try:
        return tomllib.loads(p.read_text()), p
    except FileNotFoundError:
        raise error(f"{kind} file not found: {p}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{p}: malformed TOML: {e}") from None
