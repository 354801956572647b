"""python -m coursework make | grade | key: write an assignment, grade it, measure the key."""

import argparse
import json
import os
import shutil
import stat
import sys
from pathlib import Path

from coursework import batch, jail
from coursework.grade import HELPERS, as_dict, gradescope, grade_files, report_lines
from coursework.parts import REPO, SCRIPTS, SUMTREE, SUMTREE_PARTS, BadFile, assignment_text
from coursework.parts import find_parts, raise_line, read_lines

HERE = Path(__file__).resolve().parent
UNIFORM = "ddpg_uniform.py"
GRADER_TESTS = ("test_formulas.py", "test_buffers.py", "test_sumtree.py")
PACKAGE = ("__init__.py", "__main__.py", "parts.py", "grade.py", "sandbox.py", "batch.py")
PACKAGE += ("checks.py", "selfcheck.py", "key.py", "sheet.md", "key.md", "key_template.md")
PACKAGE += ("jail.py", "remote.py", "runner.py", "wire.py")
AUTOGRADER = ("setup.sh", "run_autograder", "requirements.txt", "README.md")


def bad_input(message):
    """One line on stderr and exit code 2, as argparse and the scripts do."""
    print(f"python -m coursework: error: {message}", file=sys.stderr)
    sys.exit(2)


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):
        bad_input(message)


# ----------------------------------------------------------------- make


def selfcheck_text(names):
    """selfcheck.py with the parts of the assignment's files written in (their descriptions
    and stub lines: the student's files show both)."""
    parts = {}
    for name in names:
        label = "sumtree" if name == SUMTREE else "PER"
        found = find_parts(read_lines(REPO / name), name)
        described = SUMTREE_PARTS if name == SUMTREE else [p.description for p in found]
        parts[name] = [
            [p.number, what, raise_line("", label, p.number)] for p, what in zip(found, described)
        ]
    text = (HERE / "selfcheck.py").read_text(encoding="utf-8")
    line = next(line for line in text.split("\n") if line.startswith("PARTS = None"))
    return text.replace(line, f"PARTS = {json.dumps(parts, indent=4)}", 1)


def student_files(sumtree):
    """{name: text} of the handout: nothing in it shows a part's solution."""
    files = {name: assignment_text(name) for name in SCRIPTS}
    files[UNIFORM] = (REPO / UNIFORM).read_text(encoding="utf-8")
    files[SUMTREE] = assignment_text(SUMTREE) if sumtree else (REPO / SUMTREE).read_text("utf-8")
    files["EXERCISES.md"] = (HERE / "sheet.md").read_text(encoding="utf-8")
    files["selfcheck.py"] = selfcheck_text(SCRIPTS + ((SUMTREE,) if sumtree else ()))
    return files


def grader_files(sumtree):
    """{relative path: source path or text} of the grader's folder: the references, the tests,
    this package, the key and Gradescope's files; it runs without the repository."""
    files = {name: REPO / name for name in SCRIPTS + (UNIFORM, SUMTREE)}
    files |= {f"tests/{name}": REPO / "tests" / name for name in HELPERS + GRADER_TESTS}
    files |= {f"coursework/{name}": HERE / name for name in PACKAGE}
    files |= {name: HERE / "autograder" / name for name in AUTOGRADER}
    files["KEY.md"] = HERE / "key.md"
    files["assignment.json"] = json.dumps({"sumtree": sumtree}) + "\n"
    return files


def write_tree(folder, files):
    for relative, source in files.items():
        path = folder / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(source, Path):
            shutil.copyfile(source, path)
        else:
            path.write_text(source, encoding="utf-8")
        if relative in ("run_autograder", "setup.sh", "selfcheck.py"):
            path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)


def make(out, sumtree=False, force=False):
    """Write out/student (the handout) and out/grader (the grader, the key); each is written
    whole in a scratch folder beside them, then renamed into place."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadFile(f"{out}: not a folder")
    folders = {"student": student_files(sumtree), "grader": grader_files(sumtree)}
    existing = [out / name for name in folders if (out / name).exists()]
    if existing and not force:
        raise BadFile(f"{existing[0]} exists (--force replaces it)")
    scratch = out / f".make-{os.getpid()}"
    try:
        for name, files in folders.items():
            write_tree(scratch / name, files)
        for name in folders:
            if (out / name).exists():
                shutil.rmtree(out / name)
            os.replace(scratch / name, out / name)
    except OSError as error:
        raise BadFile(f"{out}: {error.strerror}") from None
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    for name, files in folders.items():
        print(f"wrote {out / name}/: {', '.join(sorted(f for f in files if '/' not in f))}")


# ----------------------------------------------------------------- grade


def write_results(root, results, protected=()):
    """root/results/results.json, written whole and renamed into place (a link or a folder
    the submission left there is replaced, never followed)."""
    results_folder = root / "results"
    if results_folder.is_symlink() or results_folder.exists() and not results_folder.is_dir():
        results_folder.unlink()
    results_folder.mkdir(exist_ok=True)
    sandbox = jail.describe()
    if protected:
        sandbox += f"; closed to other users: {', '.join(protected)}"
    text = json.dumps(gradescope(results, sandbox), indent=2) + "\n"
    partial = results_folder / f".results.{os.getpid()}.json"
    partial.write_text(text, encoding="utf-8")
    target = results_folder / "results.json"
    if target.is_dir() and not target.is_symlink():
        shutil.rmtree(target)
    os.replace(partial, target)


def grade(args):
    """Exit status 0 when every part passes, 1 otherwise."""
    modes = [bool(args.files), args.gradescope is not None, args.cls is not None]
    if sum(modes) != 1:
        raise BadFile("grade takes FILE ..., --gradescope [ROOT] or --class DIR (one of them)")
    if args.cls is not None:
        if not Path(args.cls).is_dir():
            raise BadFile(f"{args.cls}: not a folder")
        results = batch.grade_class(args.cls, args.csv or Path(args.cls) / "grades.csv")
        return all(r.score == len(r.parts) for rs in results.values() for r in rs)
    if args.gradescope is not None:
        root = Path(args.gradescope or os.environ.get("AUTOGRADER_ROOT", "/autograder"))
        if not (root / "submission").is_dir():
            raise BadFile(f"{root / 'submission'}: no such folder")
        try:
            grader = batch.Grader()
            protected = grader.protected
            try:
                results = batch.grade_folder(root / "submission", grader)
            finally:
                grader.close()
        except Exception as error:  # whatever happens, Gradescope gets a results.json
            results = batch.failed_files(
                f"the grader could not grade this submission ({type(error).__name__})"
            )
            protected = []
        write_results(root, results, protected)
        print("\n".join(line for r in results for line in report_lines(r)))
        print(f"wrote {root / 'results' / 'results.json'}")
        return True  # the score is in results.json; the autograder itself succeeded
    results = grade_files(args.files)
    if args.json:
        print(json.dumps(as_dict(results), indent=2))
    else:
        print("\n".join(line for r in results for line in report_lines(r)))
    return all(r.score == len(r.parts) for r in results)


def main(argv=None):
    parser = ArgumentParser(prog="python -m coursework", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    make_parser = commands.add_parser("make", help="write an assignment: student/ and grader/")
    make_parser.add_argument("--out", required=True, help="folder for student/ and grader/")
    make_parser.add_argument("--sumtree", action="store_true", help="stub the sum tree too")
    make_parser.add_argument("--force", action="store_true", help="replace student/, grader/")
    grade_parser = commands.add_parser("grade", help="grade files, a submission or a class")
    grade_parser.add_argument("files", nargs="*", help="ddpg_per_rank*.py, ... or sumtree*.py")
    grade_parser.add_argument("--json", action="store_true", help="print the results as JSON")
    grade_parser.add_argument(
        "--gradescope",
        nargs="?",
        const="",
        metavar="ROOT",
        help="grade ROOT/submission into ROOT/results/results.json "
        "(ROOT: $AUTOGRADER_ROOT, else /autograder)",
    )
    grade_parser.add_argument(
        "--class", dest="cls", metavar="DIR", help="grade each student's subfolder of DIR"
    )
    grade_parser.add_argument("--csv", help="with --class: the CSV to write (DIR/grades.csv)")
    key_parser = commands.add_parser("key", help="measure the teacher's key with the reference")
    key_parser.add_argument("--out", required=True, help="the key's markdown file")
    key_parser.add_argument("--quick", action="store_true", help="only the buffer questions")
    args = parser.parse_args(argv)
    try:
        if args.command == "make":
            make(args.out, args.sumtree, args.force)
        elif args.command == "key":
            from coursework.key import write_key

            write_key(args.out, quick=args.quick)
        else:
            sys.exit(0 if grade(args) else 1)
    except BadFile as error:
        bad_input(str(error))


if __name__ == "__main__":
    main()
