"""Coursework cut from the PER fences: a handout, a self-check, a sandboxed grader, a key.

    python -m coursework make --out DIR [--sumtree] [--force]   # DIR/student/, DIR/grader/
    python -m coursework grade FILE ... | --json FILE ... | --class DIR | --gradescope [ROOT]
    python -m coursework key --out FILE [--quick]

`parts` finds the parts (the fences that hold code to write, and with --sumtree the sum tree's
loops) and writes their stubs; `sandbox` reads a part for the ways out of its file (a courtesy);
`grade` runs the checks on hybrids, one part at a time, in a process of the grader's while the
hybrid runs in a process of its own (`jail` starts it as another user, with limits; `runner` is
its side, `remote` the checks' side, `wire` the data between them); `checks` is the first check;
`batch` grades submission folders (Gradescope's, a class's); `key` measures the teacher's key;
`selfcheck.py` and `sheet.md` go to the students. README.md in this folder is the teacher's guide.
"""
