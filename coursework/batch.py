"""Grade submission folders: one student's (Gradescope's /autograder/submission), or a class's.

A submission is a folder holding the student's files, found by the start of their names as the
grader finds them (ddpg_per_rank*.py, ddpg_per_proportional*.py, sumtree*.py). The assignment's
files (ASSIGNMENT: the PER scripts, and sumtree.py when the assignment stubs it) are graded; one
that is missing scores 0 in each of its parts. A class is a folder with one submission folder
per student: they are graded two at a time, into one CSV with a row per student.
"""

import csv
import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from coursework.grade import MISSING, FAIL, FileResult, Grader, PartResult
from coursework.parts import REPO, SCRIPTS, SUMTREE, BadFile, find_parts, kind_of, load_answer
from coursework.parts import read_lines

ASSIGNMENT = REPO / "assignment.json"  # written by make into the grader's folder
STUDENTS_AT_A_TIME = 2
MAX_FILE = 1_000_000  # bytes of a student's file


def assignment_files():
    """The files an assignment asks for: sumtree.py too if make was given --sumtree."""
    try:
        sumtree = json.loads(ASSIGNMENT.read_text(encoding="utf-8"))["sumtree"]
    except (OSError, ValueError, KeyError):
        sumtree = True  # no assignment.json (the repository): grade sumtree.py if submitted
    return SCRIPTS + (SUMTREE,) if sumtree else SCRIPTS


def found_files(folder):
    """{reference: the student's file} for the .py files in folder (and its subfolders)."""
    found = {}
    for path in sorted(Path(folder).rglob("*.py")):
        if "__pycache__" in path.parts or path.name.startswith("."):
            continue
        if path.is_symlink() or not path.is_file():
            continue  # a link (to a file of the grader's) or a folder: not the student's file
        try:
            reference = kind_of(path)
        except BadFile:
            continue  # ddpg_uniform.py, selfcheck.py, a student's notes: not graded
        if reference in found and path.name != reference:
            continue  # of several candidates, the one under the reference's own name wins
        found[reference] = path
    return found


def unread(reference, path, verdict, why):
    """A FileResult whose every part has one verdict (a missing or unreadable file)."""
    parts = find_parts(read_lines(REPO / reference), reference)
    results = [PartResult(p.number, p.description, verdict, [why]) for p in parts]
    return FileResult(reference, str(path or ""), results)


def grade_folder(folder, grader, optional_sumtree=False):
    """FileResults of one submission folder, one per file of the assignment."""
    found, results = found_files(folder), []
    for reference in assignment_files():
        path = found.get(reference)
        if path is None:
            if reference == SUMTREE and optional_sumtree:
                continue
            results.append(unread(reference, None, MISSING, f"no {reference} in the submission"))
            continue
        try:
            if path.stat().st_size > MAX_FILE:
                raise BadFile(f"{path.name}: over {MAX_FILE // 1000} kB")
            results.append(grader.grade(load_answer(path)))
        except BadFile as error:
            results.append(unread(reference, path, FAIL, str(error)[:200]))
        except Exception as error:  # the grader's own failure on this file: reported, not a pass
            why = f"the grader could not grade {reference} ({type(error).__name__})"
            results.append(unread(reference, path, FAIL, why))
    return results


def failed_files(why):
    return [unread(reference, None, FAIL, why) for reference in assignment_files()]


def csv_columns(results):
    return [f"{r.reference} part {p.number}" for r in results for p in r.parts]


def csv_row(student, results):
    """One student's row: a score per part, the total, and what the teacher should look at."""
    row = {"student": student, "score": sum(r.score for r in results)}
    row["max_score"] = sum(len(r.parts) for r in results)
    flags = []
    for result in results:
        for part in result.parts:
            row[f"{result.reference} part {part.number}"] = part.score
            if part.identical:
                flags.append(f"{result.reference} part {part.number} identical to the reference")
            elif part.verdict in ("refused",):
                flags.append(f"{result.reference} part {part.number} refused: {part.details[0]}")
        flags += [f"{result.reference}: {note}" for note in result.notes]
    row["flags"] = "; ".join(flags)
    return row


def grade_class(folder, csv_path, out=print):
    """Grade every student's subfolder of folder into csv_path, STUDENTS_AT_A_TIME at once,
    each running one hybrid at a time. Returns {student: [FileResult, ...]}."""
    students = sorted(
        p for p in Path(folder).iterdir() if p.is_dir() and not p.name.startswith(".")
    )
    if not students:
        raise BadFile(f"{folder}: no student folders in it")
    graders = {student.name: Grader(workers=1) for student in students}
    with ThreadPoolExecutor(STUDENTS_AT_A_TIME) as pool:
        futures = {s.name: pool.submit(grade_folder, s, graders[s.name]) for s in students}
        results = {}
        for name, future in futures.items():
            try:
                results[name] = future.result()
            except Exception as error:  # one student's grading fails: the others still count
                results[name] = failed_files(
                    f"the grader could not grade this folder ({type(error).__name__})"
                )
    for grader in graders.values():
        grader.close()
    columns = csv_columns(next(iter(results.values())))
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, ["student", "score", "max_score", *columns, "flags"])
        writer.writeheader()
        for name, student_results in results.items():
            row = csv_row(name, student_results)
            writer.writerow(row)
            out(f"{name}: {row['score']} of {row['max_score']}")
    out(f"wrote {csv_path}")
    return results
