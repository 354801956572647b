"""Grade a student's files part by part: the student's code in a process of its own, the checks
in the grader's.

A part is graded in a hybrid: the reference file with only that part taken from the student's
(parts.Answer.hybrid), so a mistake in one part fails that part and no other. A part that still
holds its stub is "not done"; a part whose code is the reference's (up to whitespace, comments
and layout) passes without a run and is flagged; a part that imports or names a way out of its
file is refused (sandbox.py: a courtesy to the student, not the boundary).

The boundary is the process. A hybrid's checks run in a checks process of the grader's, in a
private folder (mode 0700) that holds the project's tests, checks.py and the reference; the
hybrid itself runs in a submission process (jail.py: another user, limits, no network, an empty
folder of its own), which answers the checks' questions with data (remote.py, wire.py). A part
passes only when the checks' junit report, written by the checks process into its private
folder, lists as passed every test that process collected: an exit status, a file the
submission could write or a missing report is never a pass. Beyond the handout's configuration
(test_formulas.py's flags) every hybrid is checked on a configuration drawn when grading runs
(seed, alpha, beta0, eps, gamma, tau, learning rates, OU noise: `drawn_args`).

What comes back to a student is bounded (`safe_lines`): at most MESSAGE_LINES lines of at most
LINE_WIDTH characters, printable only, and a line that repeats a stretch of the reference's
parts or the key is left out. A submission gets BUDGET seconds in all; a hybrid that runs
past HYBRID_TIMEOUT is stopped, once.
"""

import hashlib
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from coursework import jail
from coursework.parts import REPO, SUMTREE, find_parts, load_answer, read_lines
from coursework.sandbox import refusal

WORKERS = 2  # hybrids at a time
BUDGET = 540  # seconds for one submission, every hybrid included (Gradescope allows 600)
HYBRID_TIMEOUT = 300  # seconds for one hybrid's checks; one request of them gets remote.py's
MESSAGE_LINES = 10  # lines of a failing check's message shown under a FAIL
LINE_WIDTH = 200  # characters of one such line
SHINGLE = 24  # characters in a row that a shown line may not share with the reference or key
SETUP = 'failed on setup with "'  # how a junit report quotes a fixture's failure
HERE = Path(__file__).resolve().parent
TESTS = REPO / "tests"
HELPERS = ("conftest.py", "stepper.py", "tiny_env.py", "reference.py")
CHECKS = HERE / "checks.py"  # copied as tests/test_interface.py
INTERFACE_TEST = "test_interface.py"
DRAWN_TEST = "test_drawn_formulas.py"  # test_formulas.py on a configuration drawn at grading
STAMP = 1_000_000_000  # the sandbox's sumtree.py's mtime, which numba's cache index checks
CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "coursework-numba"
CHILD_FILES = ("runner.py", "wire.py")  # the submission process's own code: no check in it
CHECKS_FILES = ("remote.py", "jail.py", "wire.py")


@dataclass
class Suite:
    tests: tuple  # test files, run in this order (test_formulas.py names the formula)
    select: str = ""  # pytest -k: the tests of this file's variant


SUITES = {
    "ddpg_per_rank.py": Suite(
        (INTERFACE_TEST, "test_formulas.py", "test_buffers.py", DRAWN_TEST),
        "ddpg_per_rank or interface",
    ),
    "ddpg_per_proportional.py": Suite(
        (INTERFACE_TEST, "test_formulas.py", "test_buffers.py", DRAWN_TEST),
        "ddpg_per_proportional or test_proportional_ or interface",
    ),
    SUMTREE: Suite(("test_sumtree.py",)),
}
PASS, FAIL, NOT_DONE, REFUSED, MISSING = "pass", "FAIL", "not done", "refused", "not submitted"


@dataclass
class Outcome:
    passed: bool
    details: list = field(default_factory=list)  # what failed: the check, then its message
    drawn: bool = True  # the checks on the drawn configuration passed (or did not run)
    drawn_details: list = field(default_factory=list)  # their failure, for after the due date


@dataclass
class PartResult:
    number: int
    description: str
    verdict: str  # PASS, FAIL, NOT_DONE, REFUSED or MISSING
    details: list = field(default_factory=list)
    identical: bool = False  # the reference's code, up to whitespace and comments
    drawn_details: list = field(default_factory=list)  # a failure on the drawn configuration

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


# ----------------------------------------------------------------- what may be shown


def normal(text):
    return " ".join(text.split())


_secrets = None


def secret_shingles():
    """Every SHINGLE-character stretch of the reference's parts and of the key (whitespace
    collapsed): a line shown to a student may hold none of them."""
    global _secrets
    if _secrets is None:
        texts = []
        for name in ("ddpg_per_rank.py", "ddpg_per_proportional.py", SUMTREE):
            lines = read_lines(REPO / name)
            texts += ["\n".join(lines[p.start : p.end]) for p in find_parts(lines, name)]
        for key in (REPO / "KEY.md", HERE / "key.md"):
            if key.is_file():
                texts.append(key.read_text(encoding="utf-8"))
        texts = [normal(t) for t in texts]
        _secrets = {hash(t[i : i + SHINGLE]) for t in texts for i in range(len(t) - SHINGLE + 1)}
    return _secrets


def safe_lines(lines, limit=MESSAGE_LINES):
    """lines cut to what may be shown: printable, short, few, and no stretch of a secret."""
    secrets, shown = secret_shingles(), []
    for line in lines:
        line = "".join(c if c.isprintable() else " " for c in str(line)).rstrip()[:LINE_WIDTH]
        flat = normal(line)
        if any(hash(flat[i : i + SHINGLE]) in secrets for i in range(len(flat) - SHINGLE + 1)):
            line = "(a line that repeats the reference or the key is left out)"
        shown.append(line)
    return shown[:limit]


# ----------------------------------------------------------------- numba's compiled loops


def compiled_sumtree(text):
    """{relative name: (bytes, mtime)}: numba's compiled loops of the reference sumtree.py,
    compiled by the grader from its own file and kept in CACHE under the hash of the text and
    of the warm-up that compiles it, each file checked against the hash the grader wrote down.
    Never anything a submission wrote."""
    key = hashlib.sha256((text + WARM_UP).encode()).hexdigest()[:24]
    folder = CACHE / key
    files = cached(folder)
    if files is None:
        compile_sumtree(text, folder)
        files = cached(folder) or {}
    return {f"__pycache__/{name}": (data, 0) for name, data in files.items()}


def cached(folder):
    try:
        manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
        files = {name: (folder / name).read_bytes() for name in manifest}
    except (OSError, ValueError):
        return None
    if any(hashlib.sha256(data).hexdigest() != manifest[name] for name, data in files.items()):
        return None
    return files


WARM_UP = """
import numpy as np, sumtree
rng = np.random.default_rng(0)
for dtype in (np.float32, np.float64):
    tree = sumtree.SumTree(8)
    tree.update(np.arange(4), np.ones(4, dtype=dtype))
    tree.update(1, 2.0)
    tree.find(np.array([0.5])); tree.sample(3, rng); tree[np.arange(2)]
    ranked = sumtree.RankedPriorities(8, 0.7, rebuild_every=2)  # so that it rebuilds too
    ranked.update(np.arange(4), np.arange(1, 5).astype(dtype))
    ranked.update(1, 2.0)
    ranked.sample(3, rng); ranked.probabilities(); ranked[np.arange(2)]
"""


def compile_sumtree(text, folder):
    """Compile the reference sumtree.py's loops in a folder of the grader's, then keep them."""
    CACHE.mkdir(parents=True, exist_ok=True)
    CACHE.chmod(0o700)
    with tempfile.TemporaryDirectory(prefix="coursework-numba-") as scratch:
        path = Path(scratch) / SUMTREE
        path.write_text(text, encoding="utf-8")
        os.utime(path, (STAMP, STAMP))
        try:
            subprocess.run(
                [sys.executable, "-E", "-s", "-c", WARM_UP],
                cwd=scratch,
                capture_output=True,
                timeout=300,
                env={"PATH": os.defpath, "HOME": scratch, "OMP_NUM_THREADS": "1"},
            )
        except subprocess.TimeoutExpired:
            return
        built = sorted((Path(scratch) / "__pycache__").glob("sumtree.*.nb[ic]"))
        if not built:
            return
        partial = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=CACHE))
        manifest = {}
        for source in built:
            shutil.copyfile(source, partial / source.name)
            manifest[source.name] = hashlib.sha256(source.read_bytes()).hexdigest()
        (partial / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
        try:
            os.replace(partial, folder)
        except OSError:  # another grading kept the same loops first
            shutil.rmtree(partial, ignore_errors=True)


# ----------------------------------------------------------------- the checks' folder


def drawn_args(rng):
    """test_formulas.py's flags with the values the formulas read drawn afresh: a part that
    hard-codes the handout's numbers fails here."""
    return {
        "--seed": str(rng.randrange(10**6)),
        "--ou-theta": f"{rng.uniform(0.2, 0.5):.3f}",
        "--ou-sigma": f"{rng.uniform(0.5, 1.0):.3f}",
        "--gamma": f"{rng.uniform(0.85, 0.97):.3f}",
        "--tau": f"{rng.uniform(0.02, 0.08):.3f}",
        "--actor-lr": f"{rng.uniform(0.001, 0.004):.4f}",
        "--critic-lr": f"{rng.uniform(0.001, 0.004):.4f}",
        "--alpha": f"{rng.uniform(0.5, 1.0):.3f}",
        "--beta0": f"{rng.uniform(0.2, 0.6):.3f}",
        "--eps": f"{rng.uniform(0.005, 0.05):.4f}",
    }


def drawn_test(values):
    """test_formulas.py with its flags (ARGS, PER_ARGS) set to the drawn values."""
    text = (TESTS / "test_formulas.py").read_text(encoding="utf-8")
    for flag, value in values.items():
        pattern = re.compile(rf'("{re.escape(flag)}", )"[^"]*"')
        text, count = pattern.subn(rf'\g<1>"{value}"', text)
        if count == 0:
            raise RuntimeError(f"test_formulas.py has no {flag} to draw")
    return text


CONFTEST = """
import json, os
from pathlib import Path


def pytest_collection_finish(session):  # what the grader requires to have passed
    ids = [item.nodeid for item in session.items]
    Path(os.environ["COURSEWORK_MANIFEST"]).write_text(json.dumps(ids), encoding="utf-8")
"""


def lay_out(root, reference, text, graded, drawn):
    """The checks' folder (root, mode 0700): the tests, checks.py, the reference and the
    modules that join them to the submission; box/ holds what the submission process gets."""
    root.chmod(0o700)
    (root / "pytest.ini").write_text("[pytest]\n", encoding="utf-8")
    tests, box = root / "tests", root / "box"
    tests.mkdir()
    box.mkdir()
    (root / "submission").mkdir()
    (root / "submission" / reference).write_text(text, encoding="utf-8")
    sumtree = text if reference == SUMTREE else "\n".join(read_lines(REPO / SUMTREE))
    entries = {reference: {"path": f"submission/{reference}"}}
    (box / SUMTREE).write_text(sumtree, encoding="utf-8")
    entries[SUMTREE] = {"path": f"box/{SUMTREE}", "mtime": STAMP}
    if reference != SUMTREE:
        for name, (data, _) in compiled_sumtree(sumtree).items():
            (box / Path(name).name).write_bytes(data)
            entries[name] = {"path": f"box/{Path(name).name}"}
    for name in CHILD_FILES:
        shutil.copy(HERE / name, box / name)
        entries[name] = {"path": f"box/{name}"}
    shutil.copy(TESTS / "tiny_env.py", box / "tiny_env.py")
    entries["tiny_env.py"] = {"path": "box/tiny_env.py"}
    for name in HELPERS + tuple(n for n in SUITES[reference].tests if n != DRAWN_TEST):
        if name in ("conftest.py", "stepper.py"):
            continue  # the checks' own: the manifest, and remote.py's run_stepwise
        source = CHECKS if name == INTERFACE_TEST else TESTS / name
        shutil.copy(source, tests / name)
    if DRAWN_TEST in SUITES[reference].tests:
        (tests / DRAWN_TEST).write_text(drawn_test(drawn), encoding="utf-8")
    for name in CHECKS_FILES:
        shutil.copy(HERE / name, tests / name)
    (tests / "conftest.py").write_text(CONFTEST, encoding="utf-8")
    (tests / "stepper.py").write_text("from remote import run_stepwise  # noqa: F401\n")
    for module in ("ddpg_per_rank", "ddpg_per_proportional", "sumtree"):
        shim = f"from remote import proxy_module\n\n__getattr__ = proxy_module({module!r})\n"
        (tests / f"{module}.py").write_text(shim, encoding="utf-8")
    (root / "solution").mkdir()
    if reference != SUMTREE:
        shutil.copy(REPO / reference, root / "solution" / reference)
    parts = []
    if reference != SUMTREE:
        parts = [[p.number, p.start + 1, p.end] for p in find_parts(text.split("\n"), reference)]
    return entries, parts


def run_tests(reference, text, graded, timeout=HYBRID_TIMEOUT, drawn=None):
    """Run SUITES[reference] on text (the parts `graded` the student's): the checks in a
    process of the grader's, the hybrid in the submission's."""
    suite = SUITES[reference]
    drawn = drawn or drawn_args(random.SystemRandom())
    scratch = Path(tempfile.mkdtemp(prefix="coursework-"))
    scratch.chmod(0o711)  # the submission's folder is made in it; nobody may list it
    root = Path(tempfile.mkdtemp(prefix="checks-", dir=scratch))
    uid = jail.next_uid()
    try:
        entries, parts = lay_out(root, reference, text, graded, drawn)
        grading = {
            "script": reference,
            "hybrid": f"submission/{reference}",
            "graded": sorted(graded),
        }
        grading |= {"parts": parts, "box": entries, "uid": uid, "scratch": str(scratch)}
        grading |= {
            "hidden": [str(REPO), str(root), str(CACHE)],
            "solution": f"solution/{reference}",
        }
        (root / "grading.json").write_text(json.dumps(grading), encoding="utf-8")
        report, manifest = root / "report.xml", root / "collected.json"
        command = [sys.executable, "-B", "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"]
        command += ["-c", str(root / "pytest.ini"), "--rootdir", str(root)]
        command += [f"--junitxml={report}", *(f"tests/{name}" for name in suite.tests)]
        command += ["-k", suite.select] if suite.select else []
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DDPG_SCRIPTS")}
        env |= {"DDPG_SCRIPTS": str(root / "tests" / reference), "OMP_NUM_THREADS": "1"}
        env |= {"COURSEWORK_MANIFEST": str(manifest), "COURSEWORK_CHECKS": str(root)}
        try:
            proc = subprocess.run(
                command,
                cwd=root,
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
                start_new_session=True,
            )
        except subprocess.TimeoutExpired:
            return Outcome(False, [f"not finished within {timeout} s: stopped (an endless loop?)"])
        return read_report(report, manifest, suite, proc.returncode)
    finally:
        if jail.is_root():
            jail.kill_uid(uid)
            if not jail.namespaces()["mount"]:
                jail.remove_files_of(uid)
        shutil.rmtree(scratch, ignore_errors=True)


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


def node_id(case):
    return case.get("classname", "").replace(".", "/") + ".py::" + case.get("name", "")


def read_report(report, manifest, suite, status):
    """The Outcome the checks' own report gives: a pass only if every test the checks process
    collected (at least one per file of the suite) is in the report, passed."""
    try:
        collected = json.loads(manifest.read_text(encoding="utf-8"))
        cases = list(ET.parse(report).getroot().iter("testcase"))
    except (OSError, ValueError, ET.ParseError):
        return Outcome(False, ["the checks left no report (they crashed): not a pass"])
    files = {
        name: [c for c in collected if c.startswith(f"tests/{name}::")] for name in suite.tests
    }
    missing = [name for name, ids in files.items() if not ids]
    if missing:
        return Outcome(False, [f"the checks of {missing[0]} did not run: not a pass"])
    found = {node_id(case): case for case in cases}
    failure = first_failure(cases)
    passed = {i for i, case in found.items() if not list(case)}  # no failure, error or skip
    drawn_ids = set(files.get(DRAWN_TEST, []))
    fixed_ok = all(i in passed for i in collected if i not in drawn_ids)
    drawn_ok = all(i in passed for i in drawn_ids)
    if fixed_ok and drawn_ok and status == 0:
        return Outcome(True)
    if not fixed_ok:
        return Outcome(False, failure[1] if failure else ["the checks did not all run: not a pass"])
    details = failure[1] if failure else ["the checks on the drawn configuration did not all run"]
    return Outcome(
        False,
        ["passes the handout's configuration but fails on one drawn at grading time"],
        False,
        details,
    )


def first_failure(cases):
    """(case, lines) of the first failing check of a junit report: its name and message."""
    for case in cases:
        for problem in case:
            if problem.tag in ("failure", "error", "skipped"):
                message = problem.get("message") or problem.text or ""
                if message.startswith(SETUP):  # a failing fixture: test_formulas.py's steps
                    message = message.removeprefix(SETUP).removesuffix('"')
                lines = message_lines(message)
                if problem.tag == "skipped":
                    lines = ["skipped: not a pass"] + lines
                if case.get("classname", "").endswith("test_interface"):
                    return case, lines
                return case, [f"check: {check_name(case)}"] + lines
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
    """Runs hybrids `workers` at a time within one submission's BUDGET; the same hybrid runs
    once."""

    def __init__(self, workers=WORKERS, budget=BUDGET):
        self.pool = ThreadPoolExecutor(workers)
        self.runs = {}
        self.lock = threading.Lock()
        self.budget, self.deadline = budget, time.monotonic() + budget
        self.protected = jail.protect([REPO, CACHE])  # where no mount namespace hides them

    def _run(self, reference, text, numbers):
        left = self.deadline - time.monotonic()
        if left < 30:
            return Outcome(
                False,
                [
                    f"not run: the submission's {self.budget} s were spent on parts "
                    "that did not finish"
                ],
            )
        try:
            return run_tests(reference, text, numbers, timeout=min(HYBRID_TIMEOUT, left))
        except Exception as error:  # the grader's own failure: reported, never a pass
            return Outcome(False, [f"the grader could not run this part ({type(error).__name__})"])

    def submit(self, answer, numbers):
        key = (answer.reference, answer.hybrid(numbers), tuple(numbers))
        with self.lock:
            if key not in self.runs:
                self.runs[key] = self.pool.submit(self._run, *key)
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
            result = PartResult(
                n, answer.parts[n - 1].description, verdict, safe_lines(outcome.details)
            )
            result.drawn_details = safe_lines(outcome.drawn_details)
            parts.append(result)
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


def gradescope(results, sandbox=""):
    """The results in Gradescope's results.json format (plain text output): a test per part,
    which carries the part's point, and beside it a hidden test (visible after the due date)
    with what the checks on the configuration drawn at grading time found."""
    tests = []
    for result in results:
        for part in result.parts:
            name = f"{result.reference} part {part.number}: {part.description}"
            output = "\n".join([part.word()] + part.details)
            tests.append(
                {"name": name, "score": part.score, "max_score": 1, "output": output}
                | {"output_format": "text", "visibility": "visible"}
            )
            drawn = "\n".join(part.drawn_details) or part.word()
            tests.append(
                {"name": f"{name} (drawn configuration)", "score": 0, "max_score": 0}
                | {"output": drawn, "output_format": "text", "visibility": "after_due_date"}
            )
    lines = [line for result in results for line in report_lines(result)]
    score = sum(result.score for result in results)
    output = "\n".join(([sandbox] if sandbox else []) + lines)
    return {"score": score, "output": output, "output_format": "text", "tests": tests}
