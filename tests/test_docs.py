"""Tests of the Markdown documents: every relative link and #anchor resolves, and no document,
and no Python file (its --help, messages, docstrings and comments), points its reader to an
issue number.

A link [text](path), [text](path#anchor), [text](#anchor), an image ![alt](path) or a reference
definition [ref]: path must name a file or folder of the repository (tracked, or new and not
ignored), and its anchor must be a heading of the target, by GitHub's rule for heading ids:
the heading's text, lowercased, with every character but letters, digits, spaces, "-" and "_"
removed and each space made a "-"; a repeated id gets "-1", "-2", ... Links with a scheme
(https:, mailto:) are not checked. Code blocks and code spans are neither links nor headings.
Run folders (sweep/runs/, benchmarks/results/) are data, not documents, and are skipped.
"""

import re
import subprocess
import sys
import urllib.parse
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DATA = ("sweep/runs/", "benchmarks/results/")

FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
HEADING = re.compile(r"^ {0,3}(#{1,6})[ \t]+(.*?)(?:[ \t]+#+)?[ \t]*$")
CODE_SPAN = re.compile(r"(`+)(.+?)\1")
LINK = re.compile(r"!?\[((?:[^\[\]]|\[[^\[\]]*\])*)\]\(\s*<?([^)\s>]*)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$")
SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
ISSUE = re.compile(r"\bissues?\s+#?\d+", re.IGNORECASE)


def repository_files():
    """Tracked files and new ones git does not ignore, as paths relative to the root."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {line for line in out.splitlines() if (REPO / line).exists()}


FILES = repository_files()
FOLDERS = {str(parent) for f in FILES for parent in Path(f).parents if str(parent) != "."}
DOCUMENTS = sorted(f for f in FILES if f.endswith(".md") and not f.startswith(DATA))


def outside_fences(text):
    """(line number, line) of the lines outside fenced code blocks."""
    fence = None
    for number, line in enumerate(text.splitlines(), 1):
        match = FENCE.match(line)
        if fence is None and match:
            fence = match.group(1)
            continue
        if fence is not None:
            if match and match.group(1)[0] == fence[0] and len(match.group(1)) >= len(fence):
                fence = None
            continue
        yield number, line


def prose_lines(text):
    """(line number, line) outside fenced code blocks, with code spans blanked."""
    for number, line in outside_fences(text):
        yield number, CODE_SPAN.sub(lambda m: " " * len(m.group(0)), line)


def slug(heading):
    """GitHub's id for a heading's text (before the -1, -2 of repeated ids)."""
    text = re.sub(r"(`+)(.+?)\1", r"\2", heading)  # code spans keep their text
    text = LINK.sub(lambda m: m.group(1), text)  # links keep their text
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML
    text = text.strip().lower()
    text = "".join(c for c in text if c.isalnum() or c in " -_")
    return text.replace(" ", "-")


def anchors(path):
    """Every heading id of a Markdown file, by GitHub's rule."""
    seen, ids = {}, set()
    for _, line in outside_fences((REPO / path).read_text(encoding="utf-8")):
        heading = HEADING.match(line)
        if heading:
            base = slug(heading.group(2))
            count = seen.get(base, 0)
            seen[base] = count + 1
            ids.add(base if count == 0 else f"{base}-{count}")
    return ids


def links(path):
    """(line number, target) of every link and reference definition in a Markdown file."""
    for number, line in prose_lines((REPO / path).read_text(encoding="utf-8")):
        for match in LINK.finditer(line):
            yield number, match.group(2)
        reference = REFERENCE.match(line)
        if reference:
            yield number, reference.group(1)


def broken(path, target):
    """Why a link from the document `path` does not resolve, or None if it does."""
    if not target or SCHEME.match(target):
        return None
    file_part, _, anchor = target.partition("#")
    file_part = urllib.parse.unquote(file_part)
    if file_part:
        if file_part.startswith("/"):
            return "an absolute path does not resolve on GitHub; use a relative one"
        resolved = (REPO / path).parent / file_part
        try:
            relative = resolved.resolve().relative_to(REPO).as_posix()
        except ValueError:
            return "points outside the repository"
        if relative not in FILES and relative not in FOLDERS and relative != ".":
            return f"no such file or folder in the repository: {relative}"
    else:
        relative = path
    if anchor and relative.endswith(".md"):
        if urllib.parse.unquote(anchor) not in anchors(relative):
            return f"{relative} has no heading with the id #{anchor}"
    return None


def test_documents_found():
    assert "README.md" in DOCUMENTS
    assert len(DOCUMENTS) >= 5, DOCUMENTS


@pytest.mark.parametrize("path", DOCUMENTS)
def test_links_resolve(path):
    problems = [
        f"{path}:{number}: ({target}) {why}"
        for number, target in links(path)
        if (why := broken(path, target))
    ]
    assert not problems, "\n".join(problems)


PYTHON = sorted(p for p in FILES if p.endswith(".py") and p != "tests/test_docs.py")


@pytest.mark.parametrize("path", DOCUMENTS + PYTHON)
def test_no_issue_numbers(path):
    """A reader has the repository, not its issue tracker: documents name the thing itself."""
    text = (REPO / path).read_text(encoding="utf-8")
    found = [
        f"{path}:{number}: {match.group(0)!r}"
        for number, line in enumerate(text.splitlines(), 1)
        for match in ISSUE.finditer(line)
    ]
    assert not found, "\n".join(found)


# The checker itself, on known cases.


@pytest.mark.parametrize(
    "heading, expected",
    [
        ("Install and run", "install-and-run"),
        ("The paper's claims, and our verdicts", "the-papers-claims-and-our-verdicts"),
        ("Stop by a given time: `--hours`", "stop-by-a-given-time---hours"),
        ("The 300,000-step tasks", "the-300000-step-tasks"),
        ("Checking the suite: `mutate.py`", "checking-the-suite-mutatepy"),
        ("snake_case stays", "snake_case-stays"),
        ("Where PER's time goes", "where-pers-time-goes"),
        ("A [linked](https://example.org) word", "a-linked-word"),
    ],
)
def test_slug(heading, expected):
    assert slug(heading) == expected


def test_checker_catches_broken_links(tmp_path, monkeypatch):
    """A missing file, a missing anchor and a missing local anchor are reported; good links,
    repeated headings' ids, web links and links inside code are not."""
    module = sys.modules[__name__]
    doc = tmp_path / "doc.md"
    doc.write_text(
        "# Title\n\n## Part\n\n## Part\n\n```bash\n# not a heading\n[x](missing-in-code.md)\n```\n\n"
        "[a](doc.md#part-1) [b](#title) [c](https://example.org/#nowhere) `[d](nowhere.md)`\n"
        "[e](nowhere.md) [f](doc.md#nowhere) [g](#not-a-heading) [h](#part-2)\n"
    )
    monkeypatch.setattr(module, "REPO", tmp_path)
    monkeypatch.setattr(module, "FILES", {"doc.md"})
    monkeypatch.setattr(module, "FOLDERS", set())
    assert anchors("doc.md") == {"title", "part", "part-1"}
    problems = {target: broken("doc.md", target) for _, target in links("doc.md")}
    assert [t for t, why in problems.items() if why] == [
        "nowhere.md",
        "doc.md#nowhere",
        "#not-a-heading",
        "#part-2",
    ]
