"""Docs that run: every ```bash, ```sh and ```python block of README.md and docs/*.md is run, in a
fresh folder that looks like a clone (the repository's files linked in, its own empty runs/).

A block may be left out or cut down only by a marker comment on the line right before its fence,
which the reader of the Markdown source sees and the rendered page hides:

    <!-- not run: REASON -->
    <!-- shortened: `OLD` -> `NEW`, `OLD2` -> `NEW2` (REASON) -->

A shortened block runs with each OLD replaced by NEW (each OLD must occur in the block). A shell
block runs as one ``bash -e`` script, a Python block with this interpreter; both must exit 0.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from docblocks import DOCS, ROOT, Block, blocks_of, runnable_text

# not linked into the folder: outputs and build products of the checkout, so the docs write their own
NOT_LINKED = {"runs", "build", ".git", ".venv", ".pytest_cache"}
TIMEOUT_S = 300  # a guard against a hang, far above what any block takes


def clone_folder(tmp: Path) -> Path:
    """A folder like a fresh clone: the repository's files linked in, this interpreter's venv as .venv."""
    for entry in ROOT.iterdir():
        if entry.name not in NOT_LINKED and not entry.name.endswith(".egg-info"):
            (tmp / entry.name).symlink_to(entry)
    (tmp / ".venv").symlink_to(Path(sys.prefix))
    return tmp


def run_block(block: Block, folder: Path) -> subprocess.CompletedProcess:
    text = runnable_text(block)
    env = {**os.environ, "MUJOCO_GL": "disable", "TQDM_DISABLE": "1"}
    cmd = ["bash", "-e", "-o", "pipefail", "-c", text] if block.language == "shell" else [sys.executable, "-c", text]
    return subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)


ALL_BLOCKS = [b for doc in DOCS for b in blocks_of(doc)]


@pytest.mark.parametrize("block", ALL_BLOCKS, ids=lambda b: b.id)
def test_doc_block_runs(block, tmp_path):
    if block.marker == "not run":
        assert block.argument, f"{block.id}: 'not run:' needs a reason"
        pytest.skip(f"marked not run: {block.argument}")
    done = run_block(block, clone_folder(tmp_path))
    assert done.returncode == 0, (f"{block.id} ({block.marker or 'as written'}) exited {done.returncode}:\n"
                                  f"{runnable_text(block)}\nstdout:\n{done.stdout[-3000:]}\nstderr:\n{done.stderr[-3000:]}")


def test_the_docs_have_blocks_and_most_run():
    """The extraction finds the README's commands (so a broken parser cannot pass by finding nothing)."""
    readme = [b for b in ALL_BLOCKS if b.path.name == "README.md"]
    assert any("auv-sim run pid-step" in b.text and not b.marker for b in readme)
    assert any(b.language == "python" and not b.marker for b in readme)
    assert sum(not b.marker for b in ALL_BLOCKS) >= 4


def test_a_broken_snippet_fails(tmp_path):
    """The check can fail: the old docs/controllers.md snippet and a wrong --set key exit non-zero."""
    doc = tmp_path / "broken.md"
    doc.write_text("```python\nfrom auv_sim import linear\nlinear.from_coefficients('prestero-table-9.3')\n```\n\n"
                   "```bash\n.venv/bin/auv-sim run pid-step --set controller.settings.kp=0.5 --duration 12\n"
                   "echo after\n```\n", encoding="utf-8")
    folder = tmp_path / "clone"
    folder.mkdir()
    clone_folder(folder)
    py, sh = blocks_of(doc)
    assert run_block(py, folder).returncode != 0
    done = run_block(sh, folder)
    assert done.returncode == 2 and "kp" in done.stderr and "after" not in done.stdout, done.stderr


def test_markers_are_checked(tmp_path):
    """A 'shortened:' marker whose text is not in the block, or one with no substitution, is an error."""
    doc = tmp_path / "marked.md"
    doc.write_text("<!-- shortened: `--duration 60` -> `--duration 2` (short) -->\n```bash\nauv-sim list\n```\n\n"
                   "<!-- shortened: nothing to replace -->\n```sh\nauv-sim list\n```\n", encoding="utf-8")
    missing, empty = blocks_of(doc)
    assert missing.marker == "shortened" and empty.marker == "shortened"
    with pytest.raises(AssertionError, match="does not contain"):
        runnable_text(missing)
    with pytest.raises(AssertionError, match="names no"):
        runnable_text(empty)
