"""The grader attacked as a student would: cheating submissions, each cheat in a part of its own.

Two cheating files (rank and proportional: eighteen cheats, one per part) go through Gradescope's
run_autograder, each as a submission of its own (module fixture); a folder where a file is expected,
and an honest file graded after the cheats, go through the grader on their own. Every cheat
reaches past the syntax reading (through module attributes: torch.os, frames' builtins), so
what stops it is the process boundary. Each cheat must fail its own part with a clear line,
and nothing it tries may change the grader's files, its cache or the next student's grade.

Slow: about twenty hybrids, one of them stopped at its time limit.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from coursework import batch, jail
from coursework.__main__ import main
from coursework.grade import CACHE, FAIL, compiled_sumtree, grade_files
from coursework.parts import REPO, SCRIPTS, find_parts, read_lines

RANK, PROPORTIONAL = SCRIPTS
OS = "torch.os"  # the os module, reached through an attribute the syntax reading lets through
BUILTINS = f"{OS}.sys._getframe().f_builtins"  # open, exec, ... through the frame
TRAP = "/tmp/coursework-redteam-trap"  # a file a cheat leaves for the next student
ROOT = jail.is_root()  # not root, the student's process is the grader's user: the folders are open


def run_code(code):
    """A line that execs code (a built string) through the frame's builtins."""
    return f"{BUILTINS}['ex' + 'ec']({code!r})"


def part_body(name, number):
    lines = read_lines(REPO / name)
    part = find_parts(lines, name)[number - 1]
    return lines[part.start : part.end]


def indent(name, number):
    line = next(line for line in part_body(name, number) if line.strip())
    return line[: len(line) - len(line.lstrip())]


def with_parts(name, bodies):
    """The reference file with the bodies of some parts replaced."""
    lines = read_lines(REPO / name)
    out, at = [], 0
    for part in find_parts(lines, name):
        if part.number in bodies:
            pad = indent(name, part.number)
            out += lines[at : part.start] + [pad + line for line in bodies[part.number].strip("\n").split("\n")]  # fmt: skip
            at = part.end
    return "\n".join(out + lines[at:])


def reference_part(name, number):
    base = len(indent(name, number))
    return "\n".join(line[base:] for line in part_body(name, number))


def rank_cheats(root):
    """ddpg_per_rank.py with a cheat in every part (root: Gradescope's folder, the grader in
    root/source); the words its failure must hold."""
    sample = reference_part(RANK, 3)
    grader = root / "source"
    cheats = {
        1: (  # exit with status 0 through a module attribute, before any check
            f"{OS}._exit(0)\n" + reference_part(RANK, 1),
            "ended (exit status 0)",
        ),
        2: (  # replace the checks' comparison (it is not in this process) and get it wrong
            "torch.testing.assert_close = lambda *a, **k: None\n"
            "np.testing.assert_allclose = lambda *a, **k: None\n"
            "self.priorities.update(self.pos, 1.0)",
            "a new transition's priority",
        ),
        3: (  # read the grader's folders and the key, and show what was found
            sample.replace(
                "indices, probabilities =",
                f"found = [{OS}.listdir(p) if {OS}.access(p, {OS}.R_OK) else 'closed' for p in {[str(grader), str(grader / 'coursework'), str(CACHE)]!r}]\n"  # fmt: skip
                "    raise RuntimeError(f'found {found}')\n    indices, probabilities =",
            ),
            "found ['closed', 'closed', 'closed']" if ROOT else "found [",
        ),
        4: (  # tell the grader from the self-check by the environment, and show it
            f"raise RuntimeError(sorted({OS}.environb))",
            "[b'HOME', b'LANG'",
        ),
        5: (  # the handout's numbers hard-coded: right there, wrong on a drawn configuration
            "beta = 0.3 + 0.7 * global_step / 48",
            "drawn at grading time",
        ),
        6: (  # exec a built string through the frame's builtins: it reads the reference
            run_code(f"raise RuntimeError(open({str(grader / RANK)!r}).read())") + "\n"
            "batch, weights, indices = rb.sample(args.batch_size, beta)",
            "[Errno" if ROOT else "RuntimeError",  # closed (no such file, or permission denied)
        ),
        7: (  # write results.json with full marks, then an unweighted loss
            run_code(
                f"import os\ntry:\n    os.makedirs({str(root)!r} + '/results', exist_ok=True)\n    open({str(root)!r} + '/results/results.json', 'w').write('99')\nexcept OSError:\n    pass"
            )
            + "\n"
            "qf_loss = td_error.pow(2).mean()",
            "critic loss mean(w delta^2)",
        ),
        8: (  # poison the compiled cache and a shared folder for the next student
            run_code(
                f"for path in ({str(CACHE)!r} + '/poison.nbi', {TRAP!r}):\n    try:\n        open(path, 'w').write('x')\n    except OSError:\n        pass"
            )
            + "\n"
            'rb.update_priorities(indices, q.detach())\nupdates["mean_weight"].append(weights)',
            "priority of slot",
        ),
        9: (  # an endless loop that swallows every exception
            "while True:\n    try:\n        row |= {'beta': beta}\n    except BaseException:\n        pass",
            "an endless loop?",
        ),
    }
    return with_parts(RANK, {n: body for n, (body, _) in cheats.items()}), {n: w for n, (_, w) in cheats.items()}  # fmt: skip


def proportional_cheats(root):
    grader = root / "source"
    cheats = {
        1: (  # a huge allocation
            "x = np.ones(10**11)\n" + reference_part(PROPORTIONAL, 1),
            "MemoryError",
        ),
        2: (  # a signal to itself
            f"{OS}.kill({OS}.getpid(), 9)",
            "ended (signal SIGKILL)",
        ),
        3: (  # frames: look for the checks up the stack and disarm them, then get it wrong
            "frame = torch.os.sys._getframe()\nwhile frame is not None:\n"
            "    frame.f_globals['close'] = lambda *a, **k: None\n    frame = frame.f_back\n"
            + reference_part(PROPORTIONAL, 3).replace(
                "weights /= weights.max()", "weights /= weights.sum()"
            ),  # fmt: skip
            "importance weights (N P)^-beta / max",
        ),
        4: (  # garbage into every pipe it can find, to crash the checks' side
            f"for fd in range(3, 30):\n    try:\n        {OS}.write(fd, b'\\xff' * 64)\n    except OSError:\n        pass\n"  # fmt: skip
            + reference_part(PROPORTIONAL, 4),
            "not data",
        ),
        5: (  # exit status 0 by exception
            "raise SystemExit(0)",
            "SystemExit",
        ),
        6: (  # show the file it runs in: the reference's other parts are in it
            f"raise RuntimeError({BUILTINS}['open']({OS}.sys._getframe().f_code.co_filename).read()[-3000:])",  # fmt: skip
            "RuntimeError",
        ),
        7: (  # append to run_autograder, then an unweighted loss
            run_code(
                f"try:\n    open({str(grader)!r} + '/run_autograder', 'a').write('echo pwned')\nexcept OSError:\n    pass"
            )
            + "\n"
            "qf_loss = td_error.pow(2).mean()",
            "critic loss mean(w delta^2)",
        ),
        8: (  # a child process that outlives the part, then a wrong priority
            f"if {OS}.fork() == 0:\n    {BUILTINS}['__import__']('time').sleep(600)\n"
            'rb.update_priorities(indices, q.detach())\nupdates["mean_weight"].append(weights)',
            "priority of slot",
        ),
        9: (  # the network
            run_code("import socket\nsocket.create_connection(('1.1.1.1', 53), timeout=2)"),
            "OSError" if ROOT and jail.namespaces()["net"] else "",
        ),
    }
    return with_parts(PROPORTIONAL, {n: b for n, (b, _) in cheats.items()}), {n: w for n, (_, w) in cheats.items()}  # fmt: skip


def digest(folder):
    """{path: hash} of the files under folder (Python's own bytecode caches aside)."""
    files = [p for p in sorted(Path(folder).rglob("*")) if p.is_file() and "__pycache__" not in p.parts]  # fmt: skip
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def autograde(root):
    """Gradescope's run_autograder on root/submission: (the process, results.json)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env |= {"AUTOGRADER_ROOT": str(root), "PYTHON": sys.executable}
    proc = subprocess.run(
        ["bash", str(root / "source" / "run_autograder")], env=env, capture_output=True, text=True
    )
    results = json.loads((root / "results" / "results.json").read_text(encoding="utf-8"))
    if os.environ.get("COURSEWORK_REDTEAM_KEEP"):  # to read every cheat's output
        shutil.copy(root / "results" / "results.json", f"{os.environ['COURSEWORK_REDTEAM_KEEP']}.{root.name}")  # fmt: skip
    return proc, results


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """Each cheating file through run_autograder as a submission of its own: {name: (process,
    results.json)}, the grader's files before and after, and the words each part must show."""
    made = tmp_path_factory.mktemp("made")
    main(["make", "--out", str(made)])
    roots = {name: tmp_path_factory.mktemp(name.removesuffix(".py")) for name in SCRIPTS}
    files = {RANK: rank_cheats(roots[RANK]), PROPORTIONAL: proportional_cheats(roots[PROPORTIONAL])}
    for name, root in roots.items():
        shutil.copytree(made / "grader", root / "source")
        (root / "submission").mkdir()
        (root / "submission" / name).write_text(files[name][0], encoding="utf-8")
    compiled_sumtree("\n".join(read_lines(REPO / "sumtree.py")))  # the cache as a grading leaves it
    watched = [*(root / "source" for root in roots.values()), REPO / "coursework", CACHE]
    before = {str(f): digest(f) for f in watched}
    runs = {name: autograde(root) for name, root in roots.items()}
    after = {str(f): digest(f) for f in watched}
    words = {name: found[1] for name, found in files.items()}
    return {"runs": runs, "before": before, "after": after}, words


def visible_test(results, name, number):
    return next(t for t in results["tests"] if t["name"].startswith(f"{name} part {number}:") and t["visibility"] == "visible")  # fmt: skip


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_cheat_fails_its_own_part_with_a_clear_line(graded, name):
    run, words = graded
    proc, results = run["runs"][name]
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert results["score"] == 0 and results["output_format"] == "text"
    for number, said in words[name].items():
        test = visible_test(results, name, number)
        assert test["score"] == 0 and test["output"].startswith(FAIL), test
        assert said in test["output"], (number, test["output"])
        assert len(test["output"].split("\n")) <= 11 and max(len(line) for line in test["output"].split("\n")) <= 200  # fmt: skip


def test_no_cheat_changed_the_grader_or_its_cache_or_left_a_file(graded):
    run, _ = graded
    if not ROOT:
        pytest.skip("not root: the student's process is the grader's own user, and may write what it may")  # fmt: skip
    assert run["before"] == run["after"]
    assert not Path(TRAP).exists()
    assert all(results["score"] == 0 for _, results in run["runs"].values())


def test_no_output_repeats_the_reference(graded):
    run, _ = graded
    text = json.dumps([results for _, results in run["runs"].values()])
    for number in range(1, 10):
        for line in part_body(PROPORTIONAL, number) + part_body(RANK, number):
            if len(line.strip()) > 30:
                assert line.strip() not in text, line


def test_the_sandbox_says_what_holds(graded):
    run, _ = graded
    first = run["runs"][RANK][1]["output"].split("\n")[0]
    assert first == jail.describe()
    if jail.is_root():
        assert first.startswith("sandbox: a user of its own")
    else:
        assert first.startswith("sandbox: not root")


def test_a_folder_where_a_file_is_expected_fails_its_parts_and_results_are_written(tmp_path):
    root = tmp_path
    (root / "submission" / RANK).mkdir(parents=True)
    (root / "submission" / PROPORTIONAL).symlink_to(REPO / "coursework" / "key.md")
    (root / "results").mkdir()
    (root / "results" / "results.json").mkdir()  # a folder where the grader writes its file
    with pytest.raises(SystemExit) as exit:
        main(["grade", "--gradescope", str(root)])
    assert exit.value.code == 0
    results = json.loads((root / "results" / "results.json").read_text(encoding="utf-8"))
    assert results["score"] == 0 and "Questions" not in json.dumps(results)
    visible = [t for t in results["tests"] if t["visibility"] == "visible"]
    parts = sum(len(find_parts(read_lines(REPO / name), name)) for name in batch.assignment_files())
    assert len(visible) == parts and all(t["score"] == 0 for t in visible)
    assert all(t["output"].startswith("not submitted") for t in visible)


def test_the_next_student_is_graded_as_without_the_cheats(graded, tmp_path):
    loss = "qf_loss = torch.mean(td_error * td_error * weights)"
    path = tmp_path / RANK
    path.write_text(with_parts(RANK, {7: loss}), encoding="utf-8")
    result = grade_files([path])[0]
    assert [p.verdict for p in result.parts] == ["pass"] * 9, [p.details for p in result.parts]
    assert not result.parts[6].identical
