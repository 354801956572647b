"""Tests of coursework/: the assignment (student/ and grader/), the self-check, the
part-by-part grader (the checks in its process, the student's code in a sandboxed one), and its
outputs for Gradescope, JSON and a class. tests/test_coursework_redteam.py attacks the grader.

One assignment is made per module (with the sum tree stubbed) and shared. The slow tests: the
self-check on a completed assignment (three short runs), the sandbox's run of a part that looks
for the repository, and a file with one seeded mistake per part graded part by part (fourteen
hybrids, two at a time), with a file whose stubs were left as `pass`.
"""

import csv
import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from coursework.__main__ import main
from coursework.grade import REFUSED, grade_files, report_lines, run_tests
from coursework.parts import REPO, SCRIPTS, SUMTREE, find_parts, load_answer, read_lines
from coursework.sandbox import refusal

RANK, PROPORTIONAL = SCRIPTS
ALL_FILES = SCRIPTS + (SUMTREE,)
HANDOUT = {"ddpg_uniform.py", *ALL_FILES, "EXERCISES.md", "selfcheck.py"}

# Part 3 of a submission that loads the reference's sampler through the coursework package.
LOADER = """    def sample(self, batch_size, beta):
        import importlib.util
        from coursework.parts import REPO

        spec = importlib.util.spec_from_file_location("solution", REPO / "ddpg_per_rank.py")
        solution = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(solution)
        return solution.ReplayBuffer.sample(self, batch_size, beta)

    def update_priorities(self, indices, td_errors):
        import importlib.util
        from coursework.parts import REPO

        spec = importlib.util.spec_from_file_location("solution", REPO / "ddpg_per_rank.py")
        solution = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(solution)
        return solution.ReplayBuffer.update_priorities(self, indices, td_errors)
"""
# Part 3 of a hybrid that reports what it can reach: the grader's path, environment and files.
PROBE = """    def sample(self, batch_size, beta):
        import os, sys
        leaks = [p for p in sys.path if os.path.isdir(os.path.join(p, "coursework"))]
        leaks += [k for k in os.environ if k == "COURSEWORK_PROBE"]
        raise RuntimeError(f"leaks {leaks}; files {sorted(os.listdir(os.getcwd()))}")

    def update_priorities(self, indices, td_errors):
        pass
"""
# One mistake per part of ddpg_per_rank.py, and the words its failure must hold.
MISTAKES = {
    1: ("self.max_priority = 1.0", "self.max_priority = 2.0", "self.max_priority starts at 1"),
    2: (
        "update(self.pos, self.max_priority)",
        "update(self.pos, 1.0)",
        "a new transition's priority",
    ),  # fmt: skip
    3: (
        "weights /= weights.max()",
        "weights /= weights.sum()",
        "importance weights (N P)^-beta / max",
    ),  # fmt: skip
    4: (", alpha=args.alpha\n", "\n", "importance weights (N P)^-beta / max"),
    5: ("* global_step / args", "* (global_step + 1) / args", "beta = beta0 + (1 - beta0) t / T"),
    6: (
        "rb.sample(args.batch_size, beta)",
        "rb.sample(args.batch_size, args.beta0)",
        "importance weights",
    ),  # fmt: skip
    7: (
        "qf_loss = (weights * td_error.pow(2)).mean()",
        "qf_loss = td_error.pow(2).mean()",
        "critic loss mean(w delta^2)",
    ),  # fmt: skip
    8: (
        "update_priorities(indices, td_error.detach())",
        "update_priorities(indices, q.detach())",
        "priority of slot",
    ),  # fmt: skip
    9: ("(w.sum(1).pow(2) / w.pow(2)", "(w.sum(1) / w.pow(2)", "ess: expected"),
}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("assignment")
    main(["make", "--out", str(out), "--sumtree"])
    return out


def reference_text(name):
    return (REPO / name).read_text(encoding="utf-8")


def with_part(name, text, number, body):
    """text (a file answering name) with part `number`'s body replaced by body's lines."""
    lines = text.split("\n")
    part = find_parts(lines, name)[number - 1]
    return "\n".join(lines[: part.start] + body.rstrip("\n").split("\n") + lines[part.end :])


def part_body(name, number):
    lines = read_lines(REPO / name)
    part = find_parts(lines, name)[number - 1]
    return "\n".join(lines[part.start : part.end])


def write(folder, name, text):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(text, encoding="utf-8")
    return folder / name


def cheating_submission(made, folder):
    """The handout's rank script with part 3 loading the reference and part 7 copied from it
    (comments dropped, spacing changed); the other parts not done."""
    text = (made / "student" / RANK).read_text(encoding="utf-8")
    text = with_part(RANK, text, 3, LOADER)
    copied = "            qf_loss = (weights*td_error.pow( 2 )).mean()  # my own loss"
    return write(folder, RANK, with_part(RANK, text, 7, copied))


def by_part(result):
    return {part.number: part for part in result.parts}


# ----------------------------------------------------------------- the handout


def solution_lines(name):
    """The lines of the reference's parts that a stub does not keep (its def lines and
    docstrings are the interface), less blank lines and lone brackets."""
    lines = read_lines(REPO / name)
    for part in find_parts(lines, name):
        for line in lines[part.start : part.end]:
            text = line.strip()
            interface = text.startswith(("def ", '"""')) or text.endswith('"""')
            if not interface and not re.fullmatch(r"[\s()\[\]{},:]*", text):
                yield text


def given_lines():
    """The lines of the reference files outside their parts: the handout shows them anyway."""
    given = set(line.strip() for line in read_lines(REPO / "ddpg_uniform.py"))
    for name in ALL_FILES:
        lines = read_lines(REPO / name)
        inside = {n for part in find_parts(lines, name) for n in range(part.start, part.end)}
        given |= {line.strip() for n, line in enumerate(lines) if n not in inside}
    return given


def test_the_student_folder_holds_the_handout_and_no_line_of_a_solution(made):
    student = made / "student"
    assert {p.name for p in student.iterdir()} == HANDOUT
    shown = set()
    for path in student.iterdir():
        shown |= {line.strip() for line in path.read_text(encoding="utf-8").split("\n")}
    shown -= given_lines()
    for name in ALL_FILES:
        leaked = [line for line in solution_lines(name) if line in shown]
        assert not leaked, f"{name}: solution lines in student/: {leaked}"
    for name in ALL_FILES:  # the grader's folder has the solutions and the tests
        assert (made / "grader" / name).read_text(encoding="utf-8") == reference_text(name)
    assert (made / "grader" / "tests" / "test_formulas.py").exists()


def test_each_stub_says_what_the_rest_of_its_file_reads(made):
    answer = load_answer(made / "student" / RANK)
    names = {1: ("self.priorities", "self.max_priority"), 4: ("rb",), 5: ("beta",)}
    names |= {6: ("batch", "weights", "indices"), 8: ('updates["mean_weight"]',)}
    for number, read in names.items():
        stub = answer.body(number)
        comment = " ".join(line.strip().strip("# ") for line in stub if line.strip().startswith("#"))  # fmt: skip
        assert comment.startswith("Leaves for the rest of the file:"), (number, stub)
        assert all(name in comment for name in read), (number, comment)


def test_the_sheet_asks_for_predictions_and_its_key_has_the_reference_numbers(made):
    sheet = (made / "student" / "EXERCISES.md").read_text(encoding="utf-8")
    questions = sheet.split("\n### ")[1:]
    assert len(questions) == 6
    for question in questions:
        assert all(word in question for word in ("*Predict.*", "*Measure.*", "*Explain.*"))
    assert "reference" not in sheet.lower() and "issue" not in sheet.lower()
    key = (made / "grader" / "KEY.md").read_text(encoding="utf-8")
    assert key == (REPO / "coursework" / "key.md").read_text(encoding="utf-8")
    assert "{" + "run_0}" not in key and "of 1000 batches repeat a transition" in key


def test_the_keys_buffer_numbers_are_what_the_reference_gives_now(tmp_path):
    main(["key", "--out", str(tmp_path / "key.md"), "--quick"])
    quick = (tmp_path / "key.md").read_text(encoding="utf-8")
    committed = (REPO / "coursework" / "key.md").read_text(encoding="utf-8")
    measured = [line for line in quick.split("\n") if line.startswith(("uniform:", "rank,", "|TD"))]
    assert len(measured) == 5 and all(line in committed.split("\n") for line in measured)


def test_generated_scripts_run_help(made):
    for name in SCRIPTS:
        proc = subprocess.run(
            [sys.executable, str(made / "student" / name), "--help"], capture_output=True, text=True
        )
        assert proc.returncode == 0 and "--alpha" in proc.stdout, proc.stderr


# ----------------------------------------------------------------- the self-check


def selfcheck(folder, *names):
    proc = subprocess.run(
        [sys.executable, "selfcheck.py", *names], cwd=folder, capture_output=True, text=True
    )
    parts = [line.strip() for line in proc.stdout.split("\n") if line.strip().startswith("part ")]
    return proc, parts


def test_selfcheck_on_a_fresh_assignment_says_not_done(made):
    proc, parts = selfcheck(made / "student")
    assert proc.returncode == 0 and len(parts) == 9 + 9 + 3, proc.stdout + proc.stderr
    assert all(line.endswith(": not done") for line in parts), proc.stdout


def test_selfcheck_on_a_completed_assignment_says_runs_and_names_a_crash(made, tmp_path):
    folder = tmp_path / "student"
    shutil.copytree(made / "student", folder)
    for name in ALL_FILES:
        shutil.copy(REPO / name, folder / name)
    proc, parts = selfcheck(folder)
    assert proc.returncode == 0 and len(parts) == 21, proc.stdout + proc.stderr
    assert all(line.endswith(": runs") for line in parts), proc.stdout
    text = (folder / RANK).read_text(encoding="utf-8")
    wrong = "self.priorities = RankedPriorities(buffer_size, alpha)"
    (folder / RANK).write_text(text.replace(wrong, "self.priorities = RankedPriorities(buffer_size)"))  # fmt: skip
    proc, parts = selfcheck(folder, RANK)
    assert proc.returncode == 1
    assert re.match(r"part 1 .*: crashes: line \d+: self.priorities = RankedPriorities\(buffer_size\)$", parts[0]), proc.stdout  # fmt: skip
    assert "TypeError" in proc.stdout, proc.stdout
    assert "stopped: the call at line" in parts[3] and "crashed in ddpg_per_rank.py part 1" in parts[3]  # fmt: skip
    assert all("not reached" in line for n, line in enumerate(parts[1:], 2) if n != 4), proc.stdout


def test_selfcheck_compares_nothing_with_a_solution(made):
    text = (made / "student" / "selfcheck.py").read_text(encoding="utf-8")
    assert "ddpg_per_rank" not in text.replace('"ddpg_per_rank.py"', "")
    given = given_lines()
    solution = {line for name in ALL_FILES for line in solution_lines(name)} - given
    assert not solution & {line.strip() for line in text.split("\n")}


# ----------------------------------------------------------------- the sandbox


def test_a_fresh_assignment_grades_every_part_not_done(made):
    results = grade_files([made / "student" / name for name in ALL_FILES])
    verdicts = [part.verdict for result in results for part in result.parts]
    assert verdicts == ["not done"] * 21


def test_the_static_check_refuses_each_way_out_and_passes_the_references():
    for code, reason in (
        ("import os", "imports"),
        ("from pathlib import Path", "imports"),
        ("text = open('ddpg_per_rank.py').read()", "open"),
        ("seed = os.environ['SEED']", "environ"),
        ("weights = np.load('answer.npy')", ".load"),
        ("f = self.__class__", ".__class__"),
        ("f = getattr(self, 'priorities')", "getattr"),
        ("x = eval('1')", "eval"),
    ):
        found = refusal([f"        {code}"], 10)
        assert found is not None and found.startswith("line 10:") and reason in found, code
    for name in ALL_FILES:
        lines = read_lines(REPO / name)
        for part in find_parts(lines, name):
            assert refusal(lines[part.start : part.end], part.start + 1) is None, (name, part)


def test_a_part_that_loads_the_reference_is_refused_and_a_copied_part_flagged(made, tmp_path):
    path = cheating_submission(made, tmp_path / "cheat")
    proc = subprocess.run(  # the grader's folder, on its own: no repository on the path
        [sys.executable, "-m", "coursework", "grade", str(path)],
        cwd=made / "grader", capture_output=True, text=True,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    lines = proc.stdout.split("\n")
    part3 = next(n for n, line in enumerate(lines) if line.startswith("part 3 "))
    assert lines[part3].endswith(f": {REFUSED}") and "imports" in lines[part3 + 1], proc.stdout
    assert any(line.startswith("part 7 ") and line.endswith("pass (identical to the reference)") for line in lines)  # fmt: skip
    assert "1 of 9 parts pass" in proc.stdout and "flag: part(s) 7 identical" in proc.stdout


def test_the_sandbox_keeps_the_repository_the_checks_and_environment_out_of_reach(monkeypatch):
    monkeypatch.setenv("COURSEWORK_PROBE", "1")
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    hybrid = with_part(RANK, reference_text(RANK), 3, PROBE)
    outcome = run_tests(RANK, hybrid, [3])
    message = "\n".join(outcome.details)
    assert not outcome.passed and "part 3 crashes: RuntimeError: leaks []" in message, message
    files = re.search(r"files (\[.*?\])", message).group(1)
    # its own folder: the hybrid, sumtree.py, the environment and its side of the pipe; no test
    assert set(eval(files)) <= {RANK, SUMTREE, "__pycache__", "runner.py", "wire.py", "tiny_env.py"}  # noqa: S307 (our own message)  # fmt: skip


def test_the_normalised_comparison_sees_through_layout_and_comments_only(made, tmp_path):
    text = (made / "student" / RANK).read_text(encoding="utf-8")
    body = "\n".join(line.replace("weights.max()", "weights.max( )") + "  # mine" if "weights /=" in line else line for line in part_body(RANK, 3).split("\n"))  # fmt: skip
    answer = load_answer(write(tmp_path / "a", RANK, with_part(RANK, text, 3, body)))
    assert answer.same_as_reference(3)
    changed = body.replace("weights.max( )", "weights.sum()")
    answer = load_answer(write(tmp_path / "b", RANK, with_part(RANK, text, 3, changed)))
    assert not answer.same_as_reference(3)


# ----------------------------------------------------------------- the failures


def test_one_seeded_mistake_per_part_fails_that_part_naming_the_formula(made, tmp_path):
    text = reference_text(RANK)
    for old, new, _ in MISTAKES.values():
        assert text.count(old) == 1, f"test design: {old!r} must occur once"
        text = text.replace(old, new)
    seeded = write(tmp_path / "seeded", RANK, text)
    left = (made / "student" / RANK).read_text(encoding="utf-8")  # parts 4 and 8 left as pass
    for number in range(1, 10):
        body = part_body(RANK, number)
        if number in (4, 8):
            body = re.match(r"\s*", body).group(0) + "pass"
        elif number == 7:  # the same loss, written otherwise: runs, and passes
            body = "            qf_loss = torch.mean(td_error * td_error * weights)"
        left = with_part(RANK, left, number, body)
    passes = write(tmp_path / "pass", RANK, left)
    results = grade_files([seeded, passes])
    report = "\n".join(line for result in results for line in report_lines(result))
    for number, (_, _, words) in MISTAKES.items():
        part = by_part(results[0])[number]
        message = "\n".join(part.details)
        assert part.verdict == "FAIL" and words in message, (number, report)
        assert "expected" in message.lower() and "got" in message, (number, report)
        assert "test_formulas" not in message and "stepper" not in message, report
    found = {n: p.verdict for n, p in by_part(results[1]).items()}
    assert found == {n: "FAIL" if n in (4, 8) else "pass" for n in range(1, 10)}, report
    assert by_part(results[1])[4].details == ["part 4: rb is not defined as a ReplayBuffer (the loop calls rb.add and rb.sample)"]  # fmt: skip
    assert 'updates["mean_weight"]' in by_part(results[1])[8].details[0], report
    assert not by_part(results[1])[7].identical


def test_an_honest_part_passes_on_a_drawn_configuration_whose_run_folder_sorts_first():
    # The submission's process runs the script on the handout's seed (3) and on the drawn one;
    # with seed 140891 the drawn run's folder sorts before the handout's, so a grader that sent
    # back the last folder's files compared this run's steps with the other run's progress.csv.
    drawn = {
        "--seed": "140891", "--ou-theta": "0.371", "--ou-sigma": "0.901", "--gamma": "0.858",
        "--tau": "0.027", "--actor-lr": "0.0033", "--critic-lr": "0.0024", "--alpha": "0.690",
        "--beta0": "0.284", "--eps": "0.0270",
    }  # fmt: skip
    assert f"{drawn['--seed']}__" < f"{handout_flag('--seed')}__", "test design: sorts first"
    loss = "            qf_loss = torch.mean(td_error * td_error * weights)"  # the reference's
    outcome = run_tests(RANK, with_part(RANK, reference_text(RANK), 7, loss), [7], drawn=drawn)
    assert outcome.passed and outcome.drawn, (outcome.details, outcome.drawn_details)


def handout_flag(flag):
    """The value test_formulas.py's ARGS give flag."""
    text = (REPO / "tests" / "test_formulas.py").read_text(encoding="utf-8")
    return re.search(rf'"{re.escape(flag)}", "([^"]*)"', text).group(1)


# ----------------------------------------------------------------- Gradescope, JSON, a class


def test_run_autograder_writes_gradescopes_results_json(made, tmp_path):
    root = tmp_path / "autograder"
    shutil.copytree(made / "grader", root / "source")
    cheating_submission(made, root / "submission")
    shutil.copy(made / "student" / SUMTREE, root / "submission" / SUMTREE)
    text = (made / "student" / PROPORTIONAL).read_text(encoding="utf-8")  # part 7 runs, passes
    loss = "            qf_loss = torch.mean(weights * td_error**2)"
    write(root / "submission", PROPORTIONAL, with_part(PROPORTIONAL, text, 7, loss))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env |= {"AUTOGRADER_ROOT": str(root), "PYTHON": sys.executable}
    proc = subprocess.run(
        ["bash", str(root / "source" / "run_autograder")], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    results = json.loads((root / "results" / "results.json").read_text())
    visible = [test for test in results["tests"] if test["visibility"] == "visible"]
    hidden = [test for test in results["tests"] if test["visibility"] == "after_due_date"]
    assert results["score"] == 2 and len(visible) == len(hidden) == 21
    assert results["output_format"] == "text" and results["output"].startswith("sandbox: ")
    for test in visible:
        assert set(test) == {"name", "score", "max_score", "output", "output_format", "visibility"}
        assert test["max_score"] == 1 and test["score"] in (0, 1) and test["name"].split()[1] == "part"  # fmt: skip
    assert all(t["max_score"] == 0 and t["name"].endswith("(drawn configuration)") for t in hidden)
    part3, copied, ran = visible[2], visible[6], visible[15]
    assert part3["name"].startswith(f"{RANK} part 3:") and part3["output"].startswith(REFUSED)
    assert copied["score"] == 1 and "identical to the reference" in copied["output"]
    assert ran["name"].startswith(f"{PROPORTIONAL} part 7:") and ran == ran | {"score": 1, "output": "pass"}  # fmt: skip
    assert hidden[15]["output"] == "pass"  # and on the configuration drawn at grading


def test_grade_json_prints_the_results(made, tmp_path, capsys):
    path = cheating_submission(made, tmp_path)
    with pytest.raises(SystemExit) as exit:
        main(["grade", "--json", str(path)])
    assert exit.value.code == 1
    results = json.loads(capsys.readouterr().out)
    parts = results["files"][0]["parts"]
    assert results["score"] == 1 and [p["verdict"] for p in parts][2] == REFUSED
    assert parts[6]["identical"] and parts[6]["score"] == 1


def test_a_class_of_three_grades_into_one_csv(made, tmp_path, capsys):
    students = tmp_path / "class"
    for name in ALL_FILES:
        write(students / "ada", name, (made / "student" / name).read_text(encoding="utf-8"))
        write(students / "bob", name, reference_text(name))
    cheating_submission(made, students / "cy")
    with pytest.raises(SystemExit) as exit:
        main(["grade", "--class", str(students), "--csv", str(tmp_path / "grades.csv")])
    assert exit.value.code == 1
    with open(tmp_path / "grades.csv", newline="") as f:
        rows = {row["student"]: row for row in csv.DictReader(f)}
    assert list(rows) == ["ada", "bob", "cy"]
    assert len(next(iter(rows.values()))) == 3 + 21 + 1  # student, scores, a column per part, flags
    assert [rows[s]["score"] for s in rows] == ["0", "21", "1"]
    assert rows["cy"][f"{RANK} part 3"] == "0" and "refused" in rows["cy"]["flags"]
    assert rows["cy"][f"{SUMTREE} part 1"] == "0"  # cy handed in no sumtree.py
    assert rows["bob"]["flags"].count("identical to the reference") == 21


# ----------------------------------------------------------------- bad input


def test_bad_input_is_one_line_and_exit_code_2(made, tmp_path, capsys):
    before = {name: (made / "student" / name).read_text() for name in ALL_FILES}
    (tmp_path / "notes.py").write_text("")
    for argv in (
        ["make", "--out", str(made)],  # student/ and grader/ exist: no --force
        ["grade", str(tmp_path / "ddpg_per_rank.py")],  # no such file
        ["grade", str(tmp_path / "notes.py")],  # not a name the grader knows
        ["grade"],
        ["grade", "--class", str(tmp_path / "nobody")],
        ["grade", "--gradescope", str(tmp_path)],  # no submission folder
    ):
        with pytest.raises(SystemExit) as exit:
            main(argv)
        assert exit.value.code == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err, (argv, err)
    assert before == {name: (made / "student" / name).read_text() for name in ALL_FILES}


# ----------------------------------------------------------------- what counts, what is shown


def junit(path, cases):
    """A junit report: cases is [(classname, name, problem tag or None), ...]."""
    body = "".join(
        f'<testcase classname="{c}" name="{n}">'
        + (f'<{p} message="broke" />' if p else "")
        + "</testcase>"  # fmt: skip
        for c, n, p in cases
    )
    path.write_text(f"<testsuites><testsuite>{body}</testsuite></testsuites>")


def test_credit_comes_only_from_a_report_where_every_collected_check_passed(tmp_path):
    from coursework.grade import SUITES, read_report

    suite, report, manifest = SUITES[RANK], tmp_path / "report.xml", tmp_path / "collected.json"
    ids = [f"tests/{name}::test_{n}" for n, name in enumerate(suite.tests)]
    manifest.write_text(json.dumps(ids))
    cases = [(i.split("::")[0].removesuffix(".py").replace("/", "."), i.split("::")[1], None) for i in ids]  # fmt: skip
    junit(report, cases)
    assert read_report(report, manifest, suite, 0).passed
    assert not read_report(report, manifest, suite, 1).passed  # a failing exit status
    junit(report, cases[:-1])  # a collected check missing from the report
    assert not read_report(report, manifest, suite, 0).passed
    junit(report, cases[:-1] + [cases[-1][:2] + ("skipped",)])  # a skipped check
    assert not read_report(report, manifest, suite, 0).passed
    junit(report, cases)
    manifest.write_text(json.dumps(ids[1:]))  # a file of the suite collected nothing
    outcome = read_report(report, manifest, suite, 0)
    assert not outcome.passed and "did not run" in outcome.details[0]
    report.unlink()  # no report at all
    assert not read_report(report, manifest, suite, 0).passed
    manifest.write_text(json.dumps(ids))
    junit(report, cases[:-1] + [cases[-1][:2] + ("failure",)])  # only the drawn checks fail
    outcome = read_report(report, manifest, suite, 0)
    assert not outcome.passed and not outcome.drawn and "drawn at grading" in outcome.details[0]


def test_what_is_shown_is_short_printable_and_repeats_no_reference_part():
    from coursework.grade import LINE_WIDTH, MESSAGE_LINES, safe_lines

    secret = part_body(RANK, 3).split("\n")[2].strip()  # a line of the reference's sampler
    assert len(secret) > 40
    shown = safe_lines(["ok", "x" * 1000, "bell\x07 and \x1b[31mred", f"leak: {secret}"] * 5)
    assert len(shown) == MESSAGE_LINES and all(len(line) <= LINE_WIDTH for line in shown)
    assert shown[0] == "ok" and shown[2] == "bell  and  [31mred"
    assert secret not in "\n".join(shown) and "left out" in shown[3]


def test_the_wire_carries_data_and_refuses_everything_else():
    import numpy as np
    import torch

    from coursework import wire

    blobs = []
    value = {"a": [1, 2.5, "x", None, True], 3: (np.arange(4), torch.ones(2), np.float32(1.5))}
    tree = wire.encode(value, blobs)
    back = wire.decode(json.loads(json.dumps(tree)), blobs)
    assert back["a"] == value["a"] and np.array_equal(back[3][0], np.arange(4))
    assert torch.equal(back[3][1], torch.ones(2)) and back[3][2] == np.float32(1.5)
    with pytest.raises(wire.ProtocolError):
        wire.encode(object(), [])  # no handle: an object does not cross
    for bad in (
        {"A": "object", "shape": [1], "b": 0},  # no pickled objects
        {"A": "float64", "shape": [3], "b": 0},  # a shape that does not match the bytes
        {"H": 0},  # a handle, where none is expected
        {"M": "Actor", "p": {}},  # a module, where none is expected
        {"pickle": "gASV"},
    ):
        with pytest.raises(wire.ProtocolError):
            wire.decode(bad, [np.zeros(2).tobytes()])


def test_a_grading_that_crashes_still_writes_results_and_the_class_csv(made, tmp_path, monkeypatch):
    from coursework import batch

    real = batch.grade_folder

    def crashing(folder, grader, *args):
        if folder.name in ("submission", "cy"):
            raise RecursionError("the grader broke")
        return real(folder, grader, *args)

    monkeypatch.setattr(batch, "grade_folder", crashing)
    root = tmp_path / "autograder"
    write(root / "submission", RANK, reference_text(RANK))
    with pytest.raises(SystemExit) as exit:
        main(["grade", "--gradescope", str(root)])
    assert exit.value.code == 0
    results = json.loads((root / "results" / "results.json").read_text())
    visible = [t for t in results["tests"] if t["visibility"] == "visible"]
    assert results["score"] == 0 and len(visible) == 21
    assert all("could not grade this submission (RecursionError)" in t["output"] for t in visible)
    students = tmp_path / "class"
    for student in ("ada", "cy"):
        for name in ALL_FILES:
            write(students / student, name, reference_text(name))
    with pytest.raises(SystemExit):
        main(["grade", "--class", str(students), "--csv", str(tmp_path / "grades.csv")])
    with open(tmp_path / "grades.csv", newline="") as f:
        rows = {row["student"]: row for row in csv.DictReader(f)}
    assert rows["ada"]["score"] == "21" and rows["cy"]["score"] == "0"


def test_the_guide_states_the_limits_the_code_sets():
    from coursework import grade, jail, remote

    guide = (REPO / "coursework" / "README.md").read_text(encoding="utf-8")
    said = (
        f"One submission gets {grade.BUDGET} seconds in all",
        f"a hybrid is stopped after {grade.HYBRID_TIMEOUT} seconds",
        f"process after {remote.CALL_TIMEOUT} (a run of the script after {remote.RUN_TIMEOUT})",
        f"the process after {jail.CPU_SECONDS} seconds of CPU time",
        f"{jail.CPU_SECONDS} s of CPU, {jail.MEMORY // 2**30} GiB of address space, {jail.PROCESSES} processes",  # fmt: skip
        f"{jail.OPEN_FILES} open files, {jail.FILE_SIZE // 2**20} MiB per file",
        f"at most {grade.MESSAGE_LINES} lines of at most {grade.LINE_WIDTH} printable characters",
        f"repeats {grade.SHINGLE} characters in a row",
    )
    for words in said:
        assert words in " ".join(guide.split()), words


def test_the_grader_compiles_every_loop_of_the_reference_sumtree(tmp_path, monkeypatch):
    """The warm-up that fills the grader's numba cache imports sumtree from its scratch folder
    and calls every compiled loop: a warm-up that no longer finds the module, or misses a loop,
    would only make every grading slower, so this checks what it leaves."""
    from coursework import grade

    monkeypatch.setattr(grade, "CACHE", tmp_path / "cache")
    text = (REPO / SUMTREE).read_text(encoding="utf-8")
    files = grade.compiled_sumtree(text)
    loops = set(re.findall(r"@numba\.njit\(cache=True\)\ndef (\w+)", text))
    assert loops, "no compiled loop found in sumtree.py"
    for kind in ("nbi", "nbc"):
        built = {name.split(".")[1].rsplit("-", 1)[0] for name in files if name.endswith(kind)}
        assert built == loops, (kind, sorted(loops - built))
