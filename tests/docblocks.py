"""The shell and Python blocks of the project's Markdown, with the marker comment right before each
fence (tests/test_docs.py runs them from a clone, tests/test_install.py the README's from a wheel).

    <!-- not run: REASON -->
    <!-- shortened: `OLD` -> `NEW`, `OLD2` -> `NEW2` (REASON) -->
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LANGUAGES = {"bash": "shell", "sh": "shell", "shell": "shell", "python": "python"}
FENCE = re.compile(r"^```\s*([\w+-]*)\s*$")
MARKER = re.compile(r"^<!--\s*(not run|shortened):\s*(.*?)\s*-->$")
SUBSTITUTION = re.compile(r"`([^`]+)`\s*->\s*`([^`]*)`")


@dataclass(frozen=True)
class Block:
    path: Path
    line: int           # of the opening fence, 1-based
    language: str       # "shell" or "python"
    text: str
    marker: str = ""    # "", "not run" or "shortened"
    argument: str = ""  # the marker's reason, or its substitutions and reason

    @property
    def id(self) -> str:
        where = self.path.relative_to(ROOT) if self.path.is_relative_to(ROOT) else self.path
        return f"{where}:{self.line}"


def blocks_of(path: Path) -> list[Block]:
    """The shell and Python blocks of a Markdown file, each with the marker right before its fence."""
    lines, out, i = path.read_text(encoding="utf-8").splitlines(), [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        end = next((j for j in range(i + 1, len(lines)) if lines[j].startswith("```")), None)
        assert end is not None, f"{path}:{i + 1}: code block never closed"
        language = LANGUAGES.get(m.group(1).lower())
        if language:
            prev = lines[i - 1].strip() if i else ""
            mk = MARKER.match(prev)
            out.append(Block(path, i + 1, language, "\n".join(lines[i + 1:end]) + "\n",
                             *(mk.groups() if mk else ("", ""))))
        i = end + 1
    return out


def runnable_text(block: Block) -> str:
    """The block's text as the test runs it: as written, or with the marker's substitutions."""
    if block.marker != "shortened":
        return block.text
    pairs = SUBSTITUTION.findall(block.argument)
    assert pairs, f"{block.id}: 'shortened:' names no `OLD` -> `NEW` substitution"
    text = block.text
    for old, new in pairs:
        assert old in text, f"{block.id}: 'shortened:' replaces `{old}`, which the block does not contain"
        text = text.replace(old, new)
    return text
