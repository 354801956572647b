"""Grade a student's files part by part, each part in a sandbox, with the project's own tests.

A part is graded in a hybrid: the reference file with only that part taken from the student's
(parts.Answer.hybrid), so a mistake in one part fails that part and no other. Before it runs,
the part's code is read for imports, files and the environment (sandbox.py): such a part is
refused, not run. A part that still holds its stub is "not done"; a part whose code is the
reference's (up to whitespace, comments and layout) passes without a run and is flagged.

A hybrid runs in a scratch folder that holds only the hybrid, under its reference name, the
reference sumtree.py (numba's compiled loops beside it, kept between runs in CACHE) and copies
of the tests (SUITES), under `python -I` with an environment of its own: the repository, the
coursework package and the grader's environment variables are not on its path or in its
environment. pytest stops at the first failing test; the report shows that test's message.
A file whose parts are all done is first tested whole: if it passes, every part passes.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from coursework.parts import REPO, SUMTREE, find_parts, load_answer, read_lines
from coursework.sandbox import refusal

WORKERS = 2  # pytest processes at a time
TIMEOUT = 300  # seconds for one hybrid's tests: more means an endless loop
MESSAGE_LINES = 10  # lines of a failing test's message shown under a FAIL
SETUP = 'failed on setup with "'  # how a junit report quotes a fixture's failure
TESTS = REPO / "tests"
HELPERS = ("conftest.py", "stepper.py", "tiny_env.py", "reference.py")
CHECKS = Path(__file__).with_name("checks.py")  # copied as tests/test_interface.py
INTERFACE_TEST = "test_interface.py"
STAMP = 1_000_000_000  # the sandbox's sumtree.py's mtime, which numba's cache index checks
CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "coursework-numba"


@dataclass
class Suite:
    tests: tuple  # test files, run in this order (test_formulas.py names the formula)
    select: str = ""  # pytest -k: the tests of this file's variant


SUITES = {
    "ddpg_per_rank.py": Suite(
        (INTERFACE_TEST, "test_formulas.py", "test_buffers.py"), "ddpg_per_rank or interface"
    ),
    "ddpg_per_proportional.py": Suite(
        (INTERFACE_TEST, "test_formulas.py", "test_buffers.py"),
        "ddpg_per_proportional or test_proportional_ or interface",
    ),
    SUMTREE: Suite(("test_sumtree.py",)),
}
PASS, FAIL, NOT_DONE, REFUSED, MISSING = "pass", "FAIL", "not done", "refused", "not submitted"


@dataclass
class Outcome:
    passed: bool
    details: list = field(default_factory=list)  # what failed: the check, then its message


@dataclass
class PartResult:
    number: int
    description: str
    verdict: str  # PASS, FAIL, NOT_DONE, REFUSED or MISSING
    details: list = field(default_factory=list)
    identical: bool = False  # the reference's code, up to whitespace and comments

    @property
    def score(self):
        return 1 if self.verdict == PASS else 0

    def word(self):
        return f"{PASS} (identical to the reference)" if self.identical else self.verdict


@dataclass
class FileResult:
    reference: str  # the reference file it answers
    path: str  # the student's file ("" if none was submitted)
    parts: list
    notes: list = field(default_factory=list)

    @property
    def score(self):
        return sum(part.score for part in self.parts)


# ----------------------------------------------------------------- the sandbox


def place_sumtree(root, text):
    """sumtree.py in the sandbox, with numba's compiled loops of that text if CACHE has them."""
    path = root / SUMTREE
    path.write_text(text, encoding="utf-8")
    os.utime(path, (STAMP, STAMP))
    cache = CACHE / hashlib.sha1(text.encode()).hexdigest()[:16]
    if cache.is_dir():
        shutil.copytree(cache, root / "__pycache__", dirs_exist_ok=True)
    return cache


def keep_compiled(root, cache):
    """Copy numba's compiled loops from the sandbox into the cache (whole files, renamed in)."""
    for path in (root / "__pycache__").glob("sumtree.*.nb[ic]"):
        target = cache / path.name
        if target.exists() and target.read_bytes() == path.read_bytes():
            continue
        cache.mkdir(parents=True, exist_ok=True)
        partial = cache / f".{path.name}.{os.getpid()}.{threading.get_ident()}"
        shutil.copy(path, partial)
        os.replace(partial, target)


def lay_out(root, reference, text, graded):
    """The sandbox: the hybrid, sumtree.py, the tests, and grading.json for checks.py."""
    (root / reference).write_text(text, encoding="utf-8")
    sumtree = text if reference == SUMTREE else "\n".join(read_lines(REPO / SUMTREE))
    cache = place_sumtree(root, sumtree)
    (root / "tests").mkdir()
    for name in HELPERS + SUITES[reference].tests:
        source = CHECKS if name == INTERFACE_TEST else TESTS / name
        shutil.copy(source, root / "tests" / name)
    if reference != SUMTREE:
        parts = [[p.number, p.start + 1, p.end] for p in find_parts(text.split("\n"), reference)]
        grading = {"script": reference, "graded": sorted(graded), "parts": parts}
        (root / "grading.json").write_text(json.dumps(grading), encoding="utf-8")
    return cache


def run_tests(reference, text, graded):
    """Run SUITES[reference] on text (the parts `graded` the student's) in a sandbox."""
    suite = SUITES[reference]
    with tempfile.TemporaryDirectory(prefix="grade-") as scratch:
        root = Path(scratch)
        cache = lay_out(root, reference, text, graded)
        report = root / "report.xml"
        command = [sys.executable, "-I", "-B", "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"]
        command += [f"--junitxml={report}", *(f"tests/{name}" for name in suite.tests)]
        command += ["-k", suite.select] if suite.select else []
        env = {"PATH": os.environ.get("PATH", os.defpath), "HOME": str(root), "LANG": "C.UTF-8"}
        env |= {"OMP_NUM_THREADS": "1", "DDPG_SCRIPTS": str(root / reference)}
        try:
            proc = subprocess.run(
                command, cwd=root, env=env, capture_output=True, text=True, timeout=TIMEOUT
            )
        except subprocess.TimeoutExpired:
            return Outcome(False, [f"no result within {TIMEOUT} s: an endless loop?"])
        keep_compiled(root, cache)
        if proc.returncode == 0:
            return Outcome(True)
        return Outcome(False, first_failure(report) or proc.stdout.strip().splitlines()[-3:])


def check_name(case):
    """A test's name as words: test_sampling_frequencies[ddpg_per_rank] -> sampling frequencies."""
    name = case.get("name", "").split("[")[0].removeprefix("test_")
    return name.replace("_", " ")


# Lines of a message that restate the test's code (pytest) or count what differs (torch): the
# message's own lines name the formula and show the values expected and got.
NOISE = ("assert ", "+  where", "+    where", "Mismatched elements", "Greatest absolute")
NOISE += ("Greatest relative", "Absolute difference", "Relative difference")


def message_lines(message):
    """A failing check's message, less NOISE."""
    lines = []
    for line in message.splitlines():
        if line.strip() and not line.lstrip().startswith(NOISE):
            lines.append(line.rstrip().removeprefix("AssertionError: ").removeprefix("Failed: "))
    return lines[:MESSAGE_LINES]


def first_failure(report):
    """The first failing check of a junit report and the first lines of its message."""
    try:
        cases = ET.parse(report).getroot().iter("testcase")
    except (OSError, ET.ParseError):
        return None
    for case in cases:
        for problem in case:
            if problem.tag in ("failure", "error"):
                message = problem.get("message") or problem.text or ""
                if message.startswith(SETUP):  # a failing fixture: test_formulas.py's steps
                    message = message.removeprefix(SETUP).removesuffix('"')
                lines = message_lines(message)
                if case.get("classname", "").endswith("test_interface"):
                    return lines
                return [f"check: {check_name(case)}"] + lines
    return None


# ----------------------------------------------------------------- one file, part by part


def syntax_error(answer):
    """(part number or None, message) of the first syntax error in the student's file."""
    try:
        compile("\n".join(answer.lines), str(answer.path), "exec")
    except SyntaxError as error:
        line = error.lineno or 0
        inside = [p.number for p in answer.parts if p.start < line <= p.end]
        return (inside[0] if inside else None), f"SyntaxError at line {line}: {error.msg}"
    return None


def read_part(answer, number, broken):
    """What can be said of a part before it runs: a PartResult, or None (it must run)."""
    part = answer.parts[number - 1]
    result = PartResult(number, part.description, PASS)
    if not answer.done(number):
        result.verdict = NOT_DONE
    elif broken and broken[0] == number:
        result.verdict, result.details = FAIL, [broken[1]]
    elif reason := refusal(answer.body(number), part.start + 1):
        result.verdict = REFUSED
        result.details = [
            f"not run: {reason}. A part may use only the names its file already has: "
            "no imports, no files, no environment."
        ]
    elif answer.same_as_reference(number):
        result.identical = True
    else:
        return None
    return result


class Grader:
    """Runs hybrids `workers` at a time; the same hybrid runs once."""

    def __init__(self, workers=WORKERS):
        self.pool = ThreadPoolExecutor(workers)
        self.runs = {}
        self.lock = threading.Lock()

    def submit(self, answer, numbers):
        key = (answer.reference, answer.hybrid(numbers), tuple(numbers))
        with self.lock:
            if key not in self.runs:
                self.runs[key] = self.pool.submit(run_tests, *key)
            return self.runs[key]

    def grade(self, answer):
        """The FileResult of one loaded Answer."""
        broken = syntax_error(answer)
        numbers = [part.number for part in answer.parts]
        known = {n: read_part(answer, n, broken) for n in numbers}
        whole = None
        unknown = [n for n in numbers if known[n] is None]
        if unknown and all(r is None or r.verdict == PASS for r in known.values()):
            whole = self.submit(answer, numbers)
        if whole is not None and whole.result().passed:
            runs = {n: Outcome(True) for n in unknown}
        else:
            runs = {n: self.submit(answer, [n]) for n in unknown}
        parts = []
        for n in numbers:
            if known[n] is not None:
                parts.append(known[n])
                continue
            outcome = runs[n] if isinstance(runs[n], Outcome) else runs[n].result()
            verdict = PASS if outcome.passed else FAIL
            parts.append(PartResult(n, answer.parts[n - 1].description, verdict, outcome.details))
        notes = []
        if answer.edited_outside_parts():
            notes.append("lines outside the parts differ from the reference; they are not graded")
        return FileResult(answer.reference, str(answer.path), parts, notes)

    def close(self):
        self.pool.shutdown()


def grade_files(paths, workers=WORKERS):
    """FileResults of the given files (BadFile if one cannot be read as an answer)."""
    answers = [load_answer(path) for path in paths]
    grader = Grader(workers)
    try:
        return [grader.grade(answer) for answer in answers]
    finally:
        grader.close()


# ----------------------------------------------------------------- reports


def report_lines(result):
    """The lines printed for one file: one per part, a failure's details under it."""
    where = result.path or "(not submitted)"
    lines = [f"{where} (graded against {result.reference})"]
    for part in result.parts:
        lines.append(f"part {part.number} {part.description}: {part.word()}")
        lines += [f"    {line}" for line in part.details]
    lines.append(f"{result.score} of {len(result.parts)} parts pass")
    identical = [str(part.number) for part in result.parts if part.identical]
    if identical:
        lines.append(f"flag: part(s) {', '.join(identical)} identical to the reference")
    lines += [f"note: {note}" for note in result.notes]
    return lines


def as_dict(results):
    """The results as one JSON-ready dictionary (grade --json)."""
    files = []
    for result in results:
        parts = [
            {"number": p.number, "description": p.description, "verdict": p.verdict}
            | {"score": p.score, "max_score": 1, "identical": p.identical, "output": p.details}
            for p in result.parts
        ]
        files.append(
            {"file": result.reference, "path": result.path, "score": result.score}
            | {"max_score": len(result.parts), "parts": parts, "notes": result.notes}
        )
    score = sum(result.score for result in results)
    return {"score": score, "max_score": sum(len(r.parts) for r in results), "files": files}


def gradescope(results):
    """The results in Gradescope's results.json format: a score, and a test per part."""
    tests = []
    for result in results:
        for part in result.parts:
            output = "\n".join([part.word()] + part.details)
            tests.append(
                {"name": f"{result.reference} part {part.number}: {part.description}"}
                | {"score": part.score, "max_score": 1, "output": output}
            )
    lines = [line for result in results for line in report_lines(result)]
    score = sum(result.score for result in results)
    return {"score": score, "output": "\n".join(lines), "tests": tests}
