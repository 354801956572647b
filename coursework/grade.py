"""Grade a student's files part by part, with the project's own tests.

Each part is graded in a hybrid: the reference file with only that part taken from the student's
file (parts.Answer.hybrid), tested in a scratch folder that holds the hybrid, under its reference
name, and copies of the tests (SUITES). A file whose parts are all done is first tested whole:
if it passes, every part passes and no hybrid is needed. A part that is the reference's text
passes without a run; a part that still holds its stub is "not done". Hybrids run WORKERS at a
time, each pytest on one thread, and stop at their first failing test.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from coursework.parts import REPO, load_answer

WORKERS = 2  # pytest processes at a time
TIMEOUT = 300  # seconds for one hybrid's tests: more means an endless loop
MESSAGE_LINES = 10  # lines of a failing test's message shown under a FAIL
SETUP = 'failed on setup with "'  # how a junit report quotes a fixture's failure


@dataclass
class Suite:
    tests: tuple  # test files in tests/, run in this order (test_formulas.py names the formula)
    select: str = ""  # pytest -k: the tests of this file's variant


SUITES = {
    "ddpg_per_rank.py": Suite(("test_formulas.py", "test_buffers.py"), "ddpg_per_rank"),
    "ddpg_per_proportional.py": Suite(
        ("test_formulas.py", "test_buffers.py"), "ddpg_per_proportional or test_proportional_"
    ),
    "sumtree.py": Suite(("test_sumtree.py",)),
}


@dataclass
class Outcome:
    passed: bool
    details: list = field(default_factory=list)  # what failed: the test, then its message


def run_tests(reference, text):
    """Run SUITES[reference] on text saved as the reference file, in a scratch folder."""
    suite = SUITES[reference]
    with tempfile.TemporaryDirectory(prefix="grade-") as scratch:
        root = Path(scratch)
        (root / reference).write_text(text, encoding="utf-8")
        (root / "tests").mkdir()
        for path in (REPO / "tests").glob("*.py"):  # the helpers and the suite's test files
            if not path.name.startswith("test_") or path.name in suite.tests:
                shutil.copy(path, root / "tests" / path.name)
        report = root / "report.xml"
        command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"]
        command += [f"--junitxml={report}", *(f"tests/{name}" for name in suite.tests)]
        command += ["-k", suite.select] if suite.select else []
        env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")
        env["DDPG_SCRIPTS"] = str(root / reference)  # test_formulas.py: the hybrid only
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
        try:
            proc = subprocess.run(
                command, cwd=root, env=env, capture_output=True, text=True, timeout=TIMEOUT
            )
        except subprocess.TimeoutExpired:
            return Outcome(False, [f"no result within {TIMEOUT} s: an endless loop?"])
        if proc.returncode == 0:
            return Outcome(True)
        return Outcome(False, first_failure(report) or proc.stdout.strip().splitlines()[-3:])


def first_failure(report):
    """The first failing test of a junit report and the first lines of its message."""
    try:
        cases = ET.parse(report).getroot().iter("testcase")
    except (OSError, ET.ParseError):
        return None
    for case in cases:
        for problem in case:
            if problem.tag in ("failure", "error"):
                test = f"{case.get('classname', '').split('.')[-1]}.py::{case.get('name')}"
                message = problem.get("message") or problem.text or ""
                if message.startswith(SETUP):  # a failing fixture: test_formulas.py's steps
                    message = message.removeprefix(SETUP).removesuffix('"')
                lines = [line.rstrip() for line in message.splitlines() if line.strip()]
                return [test] + lines[:MESSAGE_LINES]
    return None


def syntax_error(answer):
    """(part number or None, message) of the first syntax error in the student's file."""
    try:
        compile("\n".join(answer.lines), str(answer.path), "exec")
    except SyntaxError as error:
        line = error.lineno or 0
        inside = [p.number for p in answer.parts if p.start < line <= p.end]
        return (inside[0] if inside else None), f"SyntaxError at line {line}: {error.msg}"
    return None


def part_verdicts(answer, submit):
    """{part number: 'not done', an Outcome, or a future of one} for one file."""
    numbers = [part.number for part in answer.parts]
    broken = syntax_error(answer)
    verdicts = {}
    for n in numbers:
        if not answer.done(n):
            verdicts[n] = "not done"
        elif broken and broken[0] == n:
            verdicts[n] = Outcome(False, [broken[1]])
        elif answer.same_as_reference(n):
            verdicts[n] = Outcome(True)
        else:
            verdicts[n] = submit(answer, [n])
    return verdicts


def report_lines(answer, verdicts):
    """The lines printed for one file: one per part, a FAIL's details under it."""
    lines, passed = [f"{answer.path} (graded against {answer.reference})"], 0
    for part in answer.parts:
        verdict = verdicts[part.number]
        if not isinstance(verdict, (str, Outcome)):
            verdict = verdict.result()
        word = verdict if isinstance(verdict, str) else "pass" if verdict.passed else "FAIL"
        passed += word == "pass"
        lines.append(f"part {part.number} {part.description}: {word}")
        if word == "FAIL":
            lines += [f"    {line}" for line in verdict.details]
    lines.append(f"{passed} of {len(answer.parts)} parts pass")
    if answer.edited_outside_parts():
        lines.append("note: lines outside the parts differ from the reference; they are not graded")
    return lines, passed == len(answer.parts)


def grade(paths, out=print):
    """Grade every file, print its report; True when every part of every file passes."""
    start, answers = time.time(), [load_answer(path) for path in paths]
    with ThreadPoolExecutor(WORKERS) as pool:
        runs = {}

        def submit(answer, numbers):
            key = (answer.reference, answer.hybrid(numbers))  # the same hybrid runs once
            if key not in runs:
                runs[key] = pool.submit(run_tests, *key)
            return runs[key]

        whole = [
            submit(a, [p.number for p in a.parts])
            if all(a.done(p.number) for p in a.parts)
            else None
            for a in answers
        ]
        all_pass = True
        for answer, whole_run in zip(answers, whole):
            if whole_run is not None and whole_run.result().passed:
                verdicts = {part.number: Outcome(True) for part in answer.parts}
            else:
                verdicts = part_verdicts(answer, submit)
            lines, passed = report_lines(answer, verdicts)
            all_pass &= passed
            out("\n".join(lines))
    out(f"graded in {time.time() - start:.0f} s")
    return all_pass
