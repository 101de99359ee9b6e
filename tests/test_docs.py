"""The docs as a newcomer meets them (issue 26): a short README whose quickstart comes first, every doc
reachable from it, no page too long to read, links that resolve, and reference pages the code generates
(tools/reference.py) still current. Every `dyret` command in README and docs/ parses as written."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from dyretkit.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = REPO / "docs"
MAX_DOC_LINES = 600
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _links(page: Path) -> list[str]:
    """The link targets of a page's prose (code blocks hold code, not links)."""
    return LINK.findall(re.sub(r"```.*?```", "", page.read_text(), flags=re.S))


def _markdown() -> list[Path]:
    return sorted(DOCS.rglob("*.md"))


def test_the_readme_is_a_front_door():
    lines = README.read_text().splitlines()
    assert len(lines) <= 250
    head = "\n".join(lines[:40])
    for step in ("pip install -e", "pytest", "dyret evolve", "dyret run", "dyret serve", "Foxglove", "dyret replay"):
        assert step in head, f"the quickstart (README's first 40 lines) lacks {step!r}"
    assert "mutmut" not in README.read_text() and "mypy" not in README.read_text()  # in docs/testing.md


def test_no_doc_is_over_600_lines():
    long = {str(p.relative_to(REPO)): n for p in _markdown() if (n := len(p.read_text().splitlines())) > MAX_DOC_LINES}
    assert not long


def test_every_relative_link_resolves():
    broken = []
    for page in [README, *_markdown()]:
        for target in _links(page):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(REPO)} -> {target}")
    assert not broken


def test_every_doc_is_reachable_from_the_readme():
    seen, todo = set(), [README]
    while todo:
        page = todo.pop()
        for target in _links(page):
            path = (page.parent / target).resolve()
            if path.suffix == ".md" and path.is_file() and path not in seen:
                seen.add(path)
                todo.append(path)
    unreachable = [str(p.relative_to(REPO)) for p in _markdown() if p.resolve() not in seen]
    assert not unreachable


def test_the_generated_reference_is_current():
    """docs/reference/cli/ and docs/reference/config.md are what the parser and the schemas say today."""
    r = subprocess.run([sys.executable, str(REPO / "tools" / "reference.py"), "--check"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr


def _commands(text: str) -> list[str]:
    """The `dyret ...` lines of a page's bash blocks, continuation lines joined, comments cut."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.strip()
            if line.startswith("(cd ") and line.endswith(")"):  # (cd /tmp && dyret ...)
                line = line[1:-1].split("&&", 1)[1].strip()
            if line.startswith("dyret "):
                out.append(line)
    return out


def _without_comment(line: str) -> list[str]:
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    words = list(lexer)
    for i, w in enumerate(words):
        if w in (";", "&&", "||", "|", ">", "&"):
            return words[:i]
    return words


PAGES = [README, *_markdown()]


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(REPO)) for p in PAGES])
def test_every_dyret_command_in_the_docs_parses_as_written(page):
    """A command a page shows has a sub-command and flags that exist: a renamed flag fails here."""
    parser = build_parser()
    bad = []
    for line in _commands(page.read_text()):
        argv = _without_comment(line)[1:]
        if not argv or argv[0] in ("-h", "--help", "--version"):
            continue
        try:
            parser.parse_args(argv)
        except SystemExit:
            bad.append(line)
        except Exception as exc:  # noqa: BLE001 - a UserError: the parser refused it
            bad.append(f"{line}  ({exc})")
    assert not bad


def test_the_readme_python_example_runs_as_written():
    """The README's Python block, executed as it stands (tests/test_runtime_boundary.py checks what it does)."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1
    scope: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), scope)  # noqa: S102 - our own README, not user input
    assert scope["rt"].report()["segments"][0]["achieved_speed"] > 0.01
