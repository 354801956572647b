"""python -m coursework make --out DIR [--sumtree] [--force] | grade FILE [FILE ...]"""

import argparse
import os
import sys
from pathlib import Path

from coursework.grade import grade
from coursework.parts import REPO, SCRIPTS, SUMTREE, BadFile, assignment_text, read_lines


def bad_input(message):
    """One line on stderr and exit code 2, as argparse and the scripts do."""
    print(f"python -m coursework: error: {message}", file=sys.stderr)
    sys.exit(2)


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):
        bad_input(message)


def make(out, sumtree=False, force=False):
    """Write the student copies into out: the PER scripts with their parts stubbed, and
    sumtree.py (its sum tree loops stubbed with --sumtree, else the reference, so that the
    folder runs on its own). Writes nothing if any file is refused."""
    texts = {name: assignment_text(name) for name in SCRIPTS}
    texts[SUMTREE] = assignment_text(SUMTREE) if sumtree else "\n".join(read_lines(REPO / SUMTREE))
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadFile(f"{out}: not a folder")
    existing = [name for name in texts if (out / name).exists()]
    if existing and not force:
        raise BadFile(f"{out / existing[0]} exists (--force overwrites it)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, text in texts.items():  # whole files first, then renamed into place
            (out / f".{name}.new").write_text(text, encoding="utf-8")
        for name in texts:
            os.replace(out / f".{name}.new", out / name)
    except OSError as error:
        for name in texts:
            (out / f".{name}.new").unlink(missing_ok=True)
        raise BadFile(f"{out}: {error.strerror}") from None
    for name in texts:
        print(f"wrote {out / name}")


def main(argv=None):
    parser = ArgumentParser(prog="python -m coursework", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    make_parser = commands.add_parser("make", help="write an assignment: the PER parts stubbed")
    make_parser.add_argument("--out", required=True, help="folder for the student's files")
    make_parser.add_argument("--sumtree", action="store_true", help="stub the sum tree too")
    make_parser.add_argument("--force", action="store_true", help="overwrite existing files")
    grade_parser = commands.add_parser("grade", help="grade files part by part")
    grade_parser.add_argument("files", nargs="+", help="ddpg_per_rank*.py, ... or sumtree*.py")
    args = parser.parse_args(argv)
    try:
        if args.command == "make":
            make(args.out, args.sumtree, args.force)
        else:
            sys.exit(0 if grade(args.files) else 1)
    except BadFile as error:
        bad_input(str(error))


if __name__ == "__main__":
    main()
