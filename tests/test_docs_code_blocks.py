"""Every ```python block in README.md and docs/**/*.md runs as written.

Rules (also stated in docs/index.md, "About the code on these pages"):

- A page's python blocks run in order, in one fresh interpreter per page and
  one shared namespace (a later block may use names from an earlier one, as a
  reader following the page would), in a temporary working directory.
- A block is skipped only when the line right before its opening fence is an
  HTML comment ``<!-- not-runnable: <reason> -->`` with a non-empty reason.
- Blocks in other languages (``bash``, ``toml``, ``text``, no language) are
  never executed; shell commands are shown for people to type.

A failure names the page, the block's line and the exception.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<info>[^`\s]*)[^`]*$")
NOT_RUNNABLE = re.compile(r"^\s*<!--\s*not-runnable:\s*(?P<reason>.*?)\s*-->\s*$")
PAGE_TIMEOUT_S = 120

# Pages whose owners still have to mark their non-runnable blocks. Remove an entry as soon
# as the page is fixed (the test then runs it like every other page).
PENDING: dict[str, str] = {}


@dataclass(frozen=True)
class Block:
    line: int
    """1-based line of the opening fence."""
    language: str
    code: str
    skip_reason: str | None


def parse_blocks(text: str) -> list[Block]:
    """Fenced code blocks of a Markdown text, with their not-runnable markers."""
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, indent = m.group("fence"), m.group("indent")
        language = m.group("info").lower()
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines):
            close = lines[i].strip()
            if close.startswith(fence[0] * len(fence)) and set(close) == {fence[0]}:
                break
            body.append(lines[i][len(indent) :] if lines[i].startswith(indent) else lines[i])
            i += 1
        i += 1
        reason = None
        prev = lines[start - 1] if start > 0 else ""
        marker = NOT_RUNNABLE.match(prev)
        if marker:
            reason = marker.group("reason")
        blocks.append(Block(start + 1, language, "\n".join(body) + "\n", reason))
    return blocks


def pages() -> list[Path]:
    found = [ROOT / "README.md"] if (ROOT / "README.md").is_file() else []
    found += sorted((ROOT / "docs").rglob("*.md"))
    return found


# Runs in the child interpreter: exec each block in one namespace, report the first failure.
_RUNNER = r"""
import json, sys, traceback
blocks = json.loads(sys.stdin.read())
namespace = {"__name__": "__main__"}
for block in blocks:
    try:
        exec(compile(block["code"], f"{block['page']}:{block['line']}", "exec"), namespace)
    except BaseException:
        print(f"FAILED block at {block['page']} line {block['line']}:", file=sys.stderr)
        traceback.print_exc()
        sys.exit(1)
"""


def test_parse_blocks_reads_markers_and_languages() -> None:
    text = "\n".join(
        [
            "intro",
            "```python",
            "x = 1",
            "```",
            "<!-- not-runnable: needs a GPU -->",
            "```python",
            "import cuda_thing",
            "```",
            "<!-- not-runnable: -->",
            "```python",
            "y = 2",
            "```",
            "```bash",
            "pip install x",
            "```",
            "````markdown",
            "```python",
            "inside a 4-backtick fence: not a block of its own",
            "```",
            "````",
        ]
    )
    blocks = parse_blocks(text)
    assert [(b.line, b.language) for b in blocks] == [
        (2, "python"),
        (6, "python"),
        (10, "python"),
        (13, "bash"),
        (16, "markdown"),
    ]
    assert blocks[0].skip_reason is None and blocks[0].code == "x = 1\n"
    assert blocks[1].skip_reason == "needs a GPU"
    # An empty reason is no reason: the block runs (and a test catches the missing reason).
    assert blocks[2].skip_reason == ""


def test_every_marker_gives_a_reason() -> None:
    missing = [
        f"{page.relative_to(ROOT)}:{b.line}"
        for page in pages()
        for b in parse_blocks(page.read_text(encoding="utf-8"))
        if b.skip_reason is not None and not b.skip_reason
    ]
    assert not missing, f"<!-- not-runnable: --> needs a reason: {missing}"


@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_python_blocks_run(page: Path, tmp_path: Path) -> None:
    rel = str(page.relative_to(ROOT))
    runnable = [
        {"page": rel, "line": b.line, "code": b.code}
        for b in parse_blocks(page.read_text(encoding="utf-8"))
        if b.language in ("python", "py", "python3") and not b.skip_reason
    ]
    if not runnable:
        pytest.skip(f"{rel} has no runnable python block")
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("ANYIMAGENAV_SIM_THREADS", "1")
    env["MPLBACKEND"] = "Agg"
    proc = subprocess.run(
        [sys.executable, "-c", _RUNNER],
        input=json.dumps(runnable),
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=PAGE_TIMEOUT_S,
    )
    if proc.returncode != 0 and rel in PENDING:
        pytest.xfail(f"{PENDING[rel]}: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, (
        f"{rel}: a python block failed (mark it <!-- not-runnable: reason --> if it "
        f"cannot run here)\n{proc.stderr[-4000:]}"
    )


def _nav_pages(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [p for item in node for p in _nav_pages(item)]
    if isinstance(node, dict):
        return [p for value in node.values() for p in _nav_pages(value)]
    return []


def test_every_docs_page_is_in_the_nav() -> None:
    """mkdocs only mentions pages left out of the nav; readers would never find them."""
    yaml = pytest.importorskip("yaml")
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    listed = set(_nav_pages(config.get("nav", [])))
    pages_on_disk = {str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md")}
    assert not pages_on_disk - listed, (
        f"add to the nav in mkdocs.yml: {sorted(pages_on_disk - listed)}"
    )
    assert not listed - pages_on_disk, f"in the nav but missing: {sorted(listed - pages_on_disk)}"
