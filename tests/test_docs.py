"""Tests of the Markdown documents: every relative link and #anchor resolves; no document, and no
Python file (its --help, messages, docstrings and comments), points its reader to an issue number;
and the documents' numbers are the generated results' numbers.

Links. A link [text](path), [text](path#anchor), [text](#anchor), an image ![alt](path) or a
reference definition [ref]: path must name a file or folder of the repository (tracked, or new and
not ignored), and its anchor must be a heading of the target, by GitHub's rule for heading ids: the
heading's text, lowercased, with every character but letters, digits, spaces, "-" and "_" removed
and each space made a "-"; a repeated id gets "-1", "-2", ... Links with a scheme (https:, mailto:)
are not checked. Code blocks and code spans are neither links nor headings.

Numbers. The generated results are the files under results/ other than its README.md pages, which
are documents. Each paragraph is read as one line, so that what wraps onto the next line (a link,
a code span, an interval) still counts. In every document:
- every interval written `x [lo, hi]` is, as the same three strings, an interval of some
  generated file;
- every run count written `N runs` or `N <one or two words> runs` (not `k of N runs`, a finding)
  names its runs in a code span that starts at most 60 characters after it: a folder or a glob
  under sweep/ (`sweep/field/*__ddpg_per_*`), where that many committed run folders (folders with
  a config.json) lie.
A study's page results/<study>/README.md goes further: every number of its prose (outside code)
is a number of a generated file of its own folder or of one it links to; and so is every number
of each verdict in REPRODUCTION.md's claims table, in the results that verdict links to.

The repository's files come from git, or, in a source archive without .git, from walking the tree
and leaving out what .gitignore ignores. Run folders (under sweep/<study>/) are data, not
documents, and are skipped.
"""

import fnmatch
import os
import re
import subprocess
import sys
import urllib.parse
from pathlib import Path

import pytest

from plots.analyze import run_hours
from plots.run_folders import find_run_dirs, load_run

REPO = Path(__file__).resolve().parent.parent
RESULTS = "results/"

FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
HEADING = re.compile(r"^ {0,3}(#{1,6})[ \t]+(.*?)(?:[ \t]+#+)?[ \t]*$")
CODE_SPAN = re.compile(r"(`+)(.+?)\1")
LINK = re.compile(r"!?\[((?:[^\[\]]|\[[^\[\]]*\])*)\]\(\s*<?([^)\s>]*)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$")
SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
ISSUE = re.compile(r"\bissues?\s+#?\d+", re.IGNORECASE)

# A number as the results write it: 0.086, -630, 1,746, 1.2e11. Not one glued to a word (v5, 1e-4
# is a number, Hopper-v5 is not), nor the end of a range (the 5 of 1-5).
NUMBER = r"-?\d+(?:,\d{3})*(?:\.\d+)?(?:e[+-]?\d+)?"
INTERVAL = re.compile(rf"(?<![\w.,])({NUMBER}) \[({NUMBER}), ({NUMBER})\]")
TOKEN = re.compile(rf"(?<![\w.,/-])({NUMBER})(?![\w.]\w|[\w])")
# A run count, "45 runs" or "30 PER runs", not a part of one ("5 of 10 runs" is a finding).
RUN_COUNT = re.compile(r"(?<![\w.,])(?<!\bof )(\d+(?:,\d{3})*) (?:[A-Za-z][\w-]* ){0,2}runs\b")


# The repository's files.


def git_files(root):
    """Tracked files and new ones git does not ignore, or None where git cannot tell (no .git, no
    git)."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return {line for line in out.splitlines() if (root / line).exists()}


def ignore_rules(root):
    """The patterns of root/.gitignore as (pattern, folders only, anchored at the root)."""
    path = root / ".gitignore"
    if not path.is_file():
        return []
    rules = []
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        folder_only = line.endswith("/")
        line = line.rstrip("/")
        anchored = line.startswith("/") or "/" in line
        rules.append((line.lstrip("/"), folder_only, anchored))
    return rules


def ignored(relative, is_folder, rules):
    """Whether .gitignore's rules ignore the path (relative to the root, with / separators)."""
    for pattern, folder_only, anchored in rules:
        if folder_only and not is_folder:
            continue
        name = relative if anchored else relative.rsplit("/", 1)[-1]
        if fnmatch.fnmatchcase(name, pattern):
            return True
    return False


def walked_files(root):
    """The files under root that git would list, found without git: .git and whatever .gitignore
    ignores left out."""
    rules = ignore_rules(root)
    found = set()
    for folder, subfolders, files in os.walk(root):
        base = Path(folder).relative_to(root).as_posix()
        base = "" if base == "." else base + "/"
        subfolders[:] = [
            d for d in subfolders if d != ".git" and not ignored(base + d, True, rules)
        ]
        found.update(base + f for f in files if f != ".git" and not ignored(base + f, False, rules))
    return found


def repository_files(root=REPO):
    files = git_files(root)
    return walked_files(root) if files is None else files


def is_run_data(path):
    """Inside a run folder, or another folder of a study's inputs: sweep/<study>/..."""
    return path.startswith("sweep/") and path.count("/") >= 2


def is_generated(path):
    return path.startswith(RESULTS) and Path(path).name != "README.md"


FILES = repository_files()
FOLDERS = {str(parent) for f in FILES for parent in Path(f).parents if str(parent) != "."}
DOCUMENTS = sorted(
    f for f in FILES if f.endswith(".md") and not is_run_data(f) and not is_generated(f)
)
GENERATED = sorted(f for f in FILES if is_generated(f) and f.endswith((".md", ".txt")))
PAGES = sorted(f for f in DOCUMENTS if re.fullmatch(r"results/[^/]+/README\.md", f))
SPEED_PAGE = "benchmarks/README.md"  # the speed study's page, beside the benchmarks it explains
GRADER_MEMORY = "results/speed/grader_memory.txt"  # the coursework page quotes its peak


# Reading Markdown.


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


BLOCK_START = re.compile(r"^ {0,3}(#|\||[-*+] |\d+[.)] )")


def paragraphs(text):
    """(line number, text) of each paragraph outside fenced code blocks, its lines joined by a
    space, so that a link, a code span, an interval or a run count that wraps onto the next line
    reads as one. A heading, a table row and a list item each start a paragraph."""
    number, last, lines = None, 0, []
    for at, line in outside_fences(text):
        if lines and (not line.strip() or BLOCK_START.match(line) or at != last + 1):
            yield number, " ".join(lines)
            lines = []
        if line.strip():
            if not lines:
                number = at
            lines.append(line.strip())
        last = at
    if lines:
        yield number, " ".join(lines)


def blank_code(text):
    return CODE_SPAN.sub(lambda m: " " * len(m.group(0)), text)


def prose(text):
    """(line number, text) of each paragraph, with code spans blanked."""
    for number, paragraph in paragraphs(text):
        yield number, blank_code(paragraph)


def read(path):
    return (REPO / path).read_text(encoding="utf-8")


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
    for _, line in outside_fences(read(path)):
        heading = HEADING.match(line)
        if heading:
            base = slug(heading.group(2))
            count = seen.get(base, 0)
            seen[base] = count + 1
            ids.add(base if count == 0 else f"{base}-{count}")
    return ids


def links(path):
    """(line number, target) of every link and reference definition in a Markdown file."""
    text = read(path)
    for number, paragraph in prose(text):
        for match in LINK.finditer(paragraph):
            yield number, match.group(2)
    for number, line in outside_fences(text):
        reference = REFERENCE.match(blank_code(line))
        if reference:
            yield number, reference.group(1)


def resolve(path, file_part):
    """The repository path a link's file part names from the document `path`, or None if it
    points outside the repository."""
    resolved = (REPO / path).parent / urllib.parse.unquote(file_part)
    try:
        return resolved.resolve().relative_to(REPO.resolve()).as_posix()
    except ValueError:
        return None


def broken(path, target):
    """Why a link from the document `path` does not resolve, or None if it does."""
    if not target or SCHEME.match(target):
        return None
    file_part, _, anchor = target.partition("#")
    if file_part:
        if file_part.startswith("/"):
            return "an absolute path does not resolve on GitHub; use a relative one"
        relative = resolve(path, file_part)
        if relative is None:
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
    found = [
        f"{path}:{number}: {match.group(0)!r}"
        for number, line in enumerate(read(path).splitlines(), 1)
        for match in ISSUE.finditer(line)
    ]
    assert not found, "\n".join(found)


# The documents' numbers against the generated results.


def generated_intervals():
    return {triple for path in GENERATED for triple in INTERVAL.findall(read(path))}


def untied_intervals(path, known):
    """Each `x [lo, hi]` of a document's prose that no generated file holds."""
    return [
        f"{path}:{number}: {x} [{lo}, {hi}] is in no file under {RESULTS}"
        for number, paragraph in prose(read(path))
        for x, lo, hi in INTERVAL.findall(paragraph)
        if (x, lo, hi) not in known
    ]


@pytest.mark.parametrize("path", DOCUMENTS)
def test_intervals_come_from_results(path):
    problems = untied_intervals(path, generated_intervals())
    assert not problems, "\n".join(problems)


def run_folders(pattern):
    """The committed run folders a code span names: a folder under sweep/ and every run folder in
    it, at any depth, or a glob of run folders."""
    pattern = pattern.rstrip("/")
    folders = {f[: -len("/config.json")] for f in FILES if f.endswith("/config.json")}
    return {f for f in folders if fnmatch.fnmatchcase(f, pattern) or f.startswith(pattern + "/")}


def run_counts(text):
    """(line number, count, the code span naming its runs or None) of every `N runs`: the first
    code span of its paragraph that starts within 60 characters after it."""
    for number, paragraph in paragraphs(text):
        for match in RUN_COUNT.finditer(blank_code(paragraph)):
            span = CODE_SPAN.search(paragraph, match.end())
            near = span and span.start() - match.end() <= 60
            yield number, int(match.group(1).replace(",", "")), span.group(2) if near else None


def wrong_run_counts(path):
    problems = []
    for number, count, named in run_counts(read(path)):
        if named is None or not named.startswith("sweep/"):
            problems.append(f"{path}:{number}: {count} runs names no folder under sweep/ after it")
        elif len(found := run_folders(named)) != count:
            problems.append(f"{path}:{number}: {count} runs, but `{named}` holds {len(found)}")
    return problems


@pytest.mark.parametrize("path", DOCUMENTS)
def test_run_counts_match_the_run_folders(path):
    problems = wrong_run_counts(path)
    assert not problems, "\n".join(problems)


def page_sources(page):
    """The generated files a study's page may take its numbers from: its own folder's (the speed
    page's are in results/speed/) and those it links to."""
    folder = "results/speed/" if page == SPEED_PAGE else str(Path(page).parent) + "/"
    linked = {resolve(page, target.partition("#")[0]) for _, target in links(page)}
    return [p for p in GENERATED if p.startswith(folder) or p in linked]


def prose_numbers(text):
    """(line number, number) of the prose: code, link targets and run counts (checked against
    the run folders instead) left out."""
    for number, paragraph in prose(text):
        paragraph = LINK.sub(lambda m: m.group(1), paragraph)
        paragraph = RUN_COUNT.sub(" runs", paragraph)
        for token in TOKEN.findall(paragraph):
            yield number, token


def foreign_numbers(page):
    sources = page_sources(page)
    known = {token for p in sources for token in TOKEN.findall(read(p))}
    return [
        f"{page}:{number}: {token} is in none of {', '.join(sources) or 'no generated file'}"
        for number, token in prose_numbers(read(page))
        if token not in known
    ]


def test_every_study_has_a_page():
    """A study with runs under sweep/<study>/ and results under results/<study>/ has its page
    there, and every page has results beside it."""
    results = {p.split("/")[1] for p in GENERATED}
    with_runs = {s for s in results if any(f.startswith(f"sweep/{s}/") for f in FILES)}
    assert with_runs, f"no study with both runs and results under {RESULTS}"
    pages = {p.split("/")[1] for p in PAGES}
    assert with_runs <= pages, f"studies without a page: {sorted(with_runs - pages)}"
    assert pages <= results, f"pages without results: {sorted(pages - results)}"


@pytest.mark.parametrize("page", [*PAGES, SPEED_PAGE])
def test_pages_numbers_come_from_their_results(page):
    problems = foreign_numbers(page)
    assert not problems, "\n".join(problems)


def verdicts(text):
    """(line number, verdict) of each row of the table under "## The verdicts": its last cell."""
    rows, inside = [], False
    for number, line in outside_fences(text):
        if HEADING.match(line):
            inside = HEADING.match(line).group(2) == "The verdicts"
        elif inside and line.startswith("|") and not re.match(r"^\|\s*(#|-)", line):
            rows.append((number, line.rstrip().rstrip("|").rstrip().rsplit(" | ", 1)[-1]))
    return rows


def linked_results(path, text):
    """The generated files a piece of a document links to: those it names, and those beside the
    study pages it names."""
    targets = {resolve(path, m.group(2).partition("#")[0]) for m in LINK.finditer(text)}
    folders = {str(Path(t).parent) + "/" for t in targets if t in PAGES}
    return [p for p in GENERATED if p in targets or any(p.startswith(f) for f in folders)]


def test_verdicts_numbers_come_from_results():
    """Each verdict of REPRODUCTION.md's claims table cites only numbers of the results it links
    (the paper's own numbers stay in the claim's column)."""
    rows = verdicts(read("REPRODUCTION.md"))
    assert len(rows) >= 6, rows
    problems = []
    for number, verdict in rows:
        sources = linked_results("REPRODUCTION.md", verdict)
        known = {token for path in sources for token in TOKEN.findall(read(path))}
        prose = LINK.sub(lambda m: m.group(1), CODE_SPAN.sub(" ", verdict))
        problems += [
            f"REPRODUCTION.md:{number}: {token} is in none of {', '.join(sources) or 'no file'}"
            for token in TOKEN.findall(prose)
            if token not in known
        ]
    assert not problems, "\n".join(problems)


# The checkers themselves, on known cases.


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


@pytest.fixture
def repo(tmp_path, monkeypatch):
    """A scratch repository root for the checkers, with the given files."""
    module = sys.modules[__name__]
    monkeypatch.setattr(module, "REPO", tmp_path)

    def make(files):
        for name, text in files.items():
            (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / name).write_text(text)
        found = walked_files(tmp_path)
        monkeypatch.setattr(module, "FILES", found)
        monkeypatch.setattr(
            module, "FOLDERS", {str(p) for f in found for p in Path(f).parents if str(p) != "."}
        )
        monkeypatch.setattr(module, "GENERATED", sorted(f for f in found if is_generated(f)))
        return tmp_path

    return make


def test_checker_catches_broken_links(repo):
    """A missing file, a missing anchor and a missing local anchor are reported; good links,
    repeated headings' ids, web links and links inside code are not."""
    repo(
        {
            "doc.md": "# Title\n\n## Part\n\n## Part\n\n```bash\n# not a heading\n"
            "[x](missing-in-code.md)\n```\n\n"
            "[a](doc.md#part-1) [b](#title) [c](https://example.org/#nowhere) `[d](nowhere.md)`\n"
            "[e](nowhere.md) [f](doc.md#nowhere) [g](#not-a-heading) [h](#part-2)\n"
        }
    )
    assert anchors("doc.md") == {"title", "part", "part-1"}
    problems = {target: broken("doc.md", target) for _, target in links("doc.md")}
    assert [t for t, why in problems.items() if why] == [
        "nowhere.md",
        "doc.md#nowhere",
        "#not-a-heading",
        "#part-2",
    ]


def test_verdicts_are_the_last_cells_of_the_verdicts_table():
    text = (
        "## The verdicts\n\n| # | claim 2000 | our verdict |\n|---|---|---|\n"
        "| 1 | half the episodes | **no**: 0.75 [0.68, 0.85] |\n| 2 | x | y 507 |\n\n"
        "## Next\n\n| # | a | b |\n|---|---|---|\n| 3 | c | d |\n"
    )
    assert verdicts(text) == [(5, "**no**: 0.75 [0.68, 0.85]"), (6, "y 507")]


def test_walk_without_git_leaves_out_what_gitignore_ignores(repo):
    root = repo(
        {
            ".gitignore": "# a comment\n__pycache__/\n/runs/\n*.egg-info/\nsweep.log\n",
            "README.md": "x",
            "a/__pycache__/m.pyc": "",
            "a/m.py": "",
            "runs/r/config.json": "",
            "sweep/runs/r/config.json": "",
            "sweep/sweep.log": "",
            "p.egg-info/PKG-INFO": "",
            ".git/HEAD": "",
        }
    )
    assert git_files(root) is None  # not a git repository: the fallback is what is used
    assert repository_files(root) == {
        ".gitignore",
        "README.md",
        "a/m.py",
        "sweep/runs/r/config.json",
    }


@pytest.mark.skipif(git_files(REPO) is None, reason="a source archive: git has nothing to compare")
def test_walk_finds_what_git_lists():
    """On this checkout the fallback finds every file git lists (git's cache may also list files
    deleted since, which neither counts), so a source archive is checked as a clone is."""
    walked = walked_files(REPO)
    listed = git_files(REPO)
    assert listed <= walked
    documents = {f for f in walked - listed if f.endswith((".md", ".py"))}
    assert not documents, f"found by walking, ignored by git: {sorted(documents)}"


def test_checker_ties_numbers_to_results(repo):
    """An interval or a page's number that no generated file holds is reported, and a run count
    that does not match its folders or names none; those that match are not."""
    repo(
        {
            "results/paper/results.md": "| 0.33 [0.21, 0.46] | 1,737 [1,246, 2,123] | seeds 1, 5 |",
            "results/paper/README.md": "Here 0.33 [0.21, 0.46] and 1,737, in Hopper-v5, seeds 1-5."
            " Not 0.34 [0.21, 0.46], nor 1,738. `--tau 0.001` is code. Wrapped: 0.35 [0.21,\n"
            "0.46] too.\n",
            "sweep/paper/a__1/config.json": "{}",
            "sweep/paper/b__1/config.json": "{}",
            "sweep/paper/b__2/config.json": "{}",
            "sweep/paper/nested/c__1/config.json": "{}",
            "doc.md": "4 runs (`sweep/paper/`), 2 b runs (`sweep/paper/b__*`), 3 runs"
            " (`sweep/paper/`), 5 runs here `code`, 4 runs\n(`sweep/paper/`) wrapped, 1 runs\n\n"
            "`sweep/paper/` a paragraph too far, 3 of 4 runs a part.\n```\n9 runs\n```\n"
            "7 runs, and then a stretch of words that goes on for far too long to name them,"
            " `sweep/paper/`.\n",
        }
    )
    known = generated_intervals()
    assert untied_intervals("results/paper/README.md", known) == [
        "results/paper/README.md:1: 0.34 [0.21, 0.46] is in no file under results/",
        "results/paper/README.md:1: 0.35 [0.21, 0.46] is in no file under results/",
    ]
    assert [p.split(": ", 1)[1] for p in foreign_numbers("results/paper/README.md")] == [
        "0.34 is in none of results/paper/results.md",
        "1,738 is in none of results/paper/results.md",
        "0.35 is in none of results/paper/results.md",
    ]
    assert [p.split(": ", 1)[1] for p in wrong_run_counts("doc.md")] == [
        "3 runs, but `sweep/paper/` holds 4",
        "5 runs names no folder under sweep/ after it",
        "1 runs names no folder under sweep/ after it",
        "7 runs names no folder under sweep/ after it",
    ]


def test_the_graders_memory_is_its_benchmarks_output():
    peak = re.search(r"summed over the grader's processes: (\d+) MiB", read(GRADER_MEMORY))
    assert peak, f"{GRADER_MEMORY} gives no peak"
    assert re.findall(r"peaked at (\d+) MiB", read("coursework/README.md")) == [peak.group(1)]


def test_the_run_times_of_two_cpus_come_from_their_run_folders():
    # sweep/README.md's example of why --hours matches the CPU model exactly: the field preset's
    # PER runs on Hopper-v5, whole minutes per CPU model, from each run's last sps.
    minutes = {}
    for path in find_run_dirs([REPO / "sweep" / "field"])[0]:
        run = load_run(path)
        if run.env_id == "Hopper-v5" and run.script.startswith("ddpg_per_"):
            cpu = run.provenance["cpu"]
            minutes.setdefault(cpu, []).append(round(run_hours(run) * 60))
    first = sorted(minutes["Intel(R) Xeon(R) Processor"])
    second = sorted(minutes["Intel(R) Xeon(R) Processor @ 2.00GHz"])
    text = " ".join(read("sweep/README.md").split())
    quoted = re.search(r"(\d+) and (\d+) minutes on the first, (\d+) to (\d+) on the second", text)
    assert quoted, "sweep/README.md no longer quotes the two CPUs' run times"
    assert [int(n) for n in quoted.groups()] == [*first, second[0], second[-1]]
