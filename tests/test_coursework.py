"""Tests of coursework/: the assignment generator and the part-by-part grader.

The grader runs the project's own tests on hybrids (coursework/grade.py); the slow test here
grades three files in one call, two at a time: the reference rank-based script (every part
passes), the proportional script with one seeded mistake and sumtree.py with one (that part
fails, no other does). About 30 s on two cores.
"""

import subprocess
import sys

import pytest

from coursework.__main__ import main
from coursework.grade import grade
from coursework.parts import GIVEN, REPO, SCRIPTS, SUMTREE, fence_parts, load_answer, read_lines

ALL_FILES = SCRIPTS + (SUMTREE,)
WEIGHTS = "weights /= weights.max()"  # in part 3 of both PER scripts
PARENT = "tree[node] = tree[2 * node] + tree[2 * node + 1]"  # in part 1 of sumtree.py


@pytest.fixture(scope="module")
def assignment(tmp_path_factory):
    out = tmp_path_factory.mktemp("assignment")
    main(["make", "--out", str(out), "--sumtree"])
    return out


def graded(paths):
    """(whether every part passed, the report's lines)."""
    lines = []
    passed = grade(paths, out=lambda text: lines.extend(text.splitlines()))
    return passed, lines


def verdicts(lines, path):
    """{part number: verdict} of one file's block in a report."""
    start = next(n for n, line in enumerate(lines) if line.startswith(f"{path} (graded against"))
    found = {}
    for line in lines[start + 1 :]:
        if not line.startswith(("part ", "    ")):
            break
        if line.startswith("part "):
            found[int(line.split()[1])] = line.rsplit(": ", 1)[1]
    return found


def seeded(tmp_path, name, old, new):
    """A copy of a reference file with one line changed."""
    text = (REPO / name).read_text()
    assert text.count(old) == 1, f"test design: {old!r} must occur once in {name}"
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def test_generated_scripts_run_help(assignment):
    for name in SCRIPTS:
        proc = subprocess.run(
            [sys.executable, str(assignment / name), "--help"], capture_output=True, text=True
        )
        assert proc.returncode == 0 and "--alpha" in proc.stdout, proc.stderr


def test_every_part_is_stubbed_and_given_fences_stay(assignment):
    for name in SCRIPTS:
        reference, student = read_lines(REPO / name), read_lines(assignment / name)
        answer = load_answer(assignment / name)  # the parts match the reference's by description
        assert len(answer.parts) == 9 and not any(answer.done(p.number) for p in answer.parts)
        given = [line for line in reference if line.strip().startswith("# PER-BEGIN:")]
        assert [line for line in student if line.strip().startswith("# PER-BEGIN:")] == given
        inside = {n for p in fence_parts(reference, name) for n in range(p.start, p.end)}
        assert all(line in student for n, line in enumerate(reference) if n not in inside)
    for prefix in GIVEN:  # every entry of the table still names a fence
        assert any(prefix in (REPO / name).read_text() for name in SCRIPTS), prefix


def test_fresh_assignment_grades_every_part_not_done(assignment):
    passed, lines = graded([assignment / name for name in ALL_FILES])
    parts = [line for line in lines if line.startswith("part ")]
    assert not passed and len(parts) == 9 + 9 + 3
    assert all(line.endswith(": not done") for line in parts), lines


def test_syntax_error_fails_its_part_only(assignment, tmp_path):
    text = (assignment / SCRIPTS[0]).read_text()
    path = tmp_path / SCRIPTS[0]
    path.write_text(text.replace('raise NotImplementedError("PER part 7")', "qf_loss = (weights *"))
    passed, lines = graded([path])
    assert not passed
    assert lines[7] == f"part 7 {load_answer(path).parts[6].description}: FAIL", lines
    assert lines[8].startswith("    SyntaxError at line")
    assert sum(line.endswith(": not done") for line in lines) == 8


def test_reference_passes_and_a_seeded_mistake_fails_its_part_only(tmp_path):
    rank = REPO / "ddpg_per_rank.py"
    proportional = seeded(tmp_path, "ddpg_per_proportional.py", WEIGHTS, "weights /= weights.sum()")
    tree = seeded(tmp_path, SUMTREE, PARENT, "tree[node] = tree[2 * node]")
    passed, lines = graded([rank, proportional, tree])
    assert not passed
    assert set(verdicts(lines, rank).values()) == {"pass"}, lines
    found = verdicts(lines, proportional)
    assert found[3] == "FAIL" and all(v == "pass" for n, v in found.items() if n != 3), lines
    assert "importance weights (N P)^-beta / max" in "\n".join(lines)
    found = verdicts(lines, tree)
    assert found == {1: "FAIL", 2: "pass", 3: "pass"}, lines


def test_bad_input_is_one_line_and_exit_code_2(assignment, tmp_path, capsys):
    before = {name: (assignment / name).read_text() for name in ALL_FILES}
    (tmp_path / "notes.py").write_text("")
    for argv in (
        ["make", "--out", str(assignment)],  # the files exist: no --force
        ["grade", str(tmp_path / "ddpg_per_rank.py")],  # no such file
        ["grade", str(tmp_path / "notes.py")],  # not a name the grader knows
        ["grade"],
    ):
        with pytest.raises(SystemExit) as exit:
            main(argv)
        assert exit.value.code == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err, (argv, err)
    assert before == {name: (assignment / name).read_text() for name in ALL_FILES}
