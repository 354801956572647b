"""Fence test: the PER scripts are ddpg_uniform.py plus fenced blocks.

Every line in which a PER script differs from ddpg_uniform.py lies in a block

    # PER-BEGIN: <what and why>
    ...
    # PER-END

(markers may be indented). The definition checked here:

1. The fences are well formed: every BEGIN has a non-empty description and is closed
   by an END before the next BEGIN; no stray END; no other comment line that looks
   like a marker (``#PER-BEGIN``, ``# PER-END here``); no CRLF. ddpg_uniform.py has
   no fences.
2. Removing every fenced block (markers and content) from a PER script leaves
   ddpg_uniform.py exactly, line for line. So a PER script can only *add* fenced
   lines; it never edits or deletes a line of uniform outside a fence.
3. The line diff (difflib opcodes) of uniform vs each PER script, and of the two PER
   scripts against each other, has every non-equal range inside fences on each side
   that has fences. Lines are compared together with their fenced/unfenced status, so
   difflib cannot pair a fenced line with an identical unfenced one (e.g. a blank line),
   which would misplace the reported change.

The changed-line counts (as `diff a b | grep -c '^[<>]'`) are printed (pytest -s) and
included in assertion messages.
"""
import difflib
import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
UNIFORM = "ddpg_uniform.py"
PROPORTIONAL = "ddpg_per_proportional.py"
RANK = "ddpg_per_rank.py"
PER_SCRIPTS = [PROPORTIONAL, RANK]

BEGIN = re.compile(r"^[ \t]*# PER-BEGIN: (?P<what>.*\S.*)$")
END = re.compile(r"^[ \t]*# PER-END[ \t]*$")
MARKER_LIKE = re.compile(r"^[ \t]*#[ \t]*PER-(BEGIN|END)")  # what a marker line looks like, well formed or not


class FenceError(AssertionError):
    pass


def read_text(name):
    return (REPO / name).read_bytes().decode("utf-8")


def read_lines(name):
    return read_text(name).split("\n")


def fence_mask(lines, name="<text>"):
    """For each line, whether it is inside a fence (markers count as inside).

    Raises FenceError for a malformed fence."""
    mask, open_at = [], None
    for n, line in enumerate(lines, start=1):
        if BEGIN.match(line):
            if open_at is not None:
                raise FenceError(f"{name}:{n}: PER-BEGIN inside the fence opened at line {open_at}")
            open_at = n
            mask.append(True)
        elif END.match(line):
            if open_at is None:
                raise FenceError(f"{name}:{n}: PER-END without PER-BEGIN")
            open_at = None
            mask.append(True)
        elif MARKER_LIKE.match(line):
            raise FenceError(f"{name}:{n}: malformed fence marker {line!r}")
        else:
            mask.append(open_at is not None)
    if open_at is not None:
        raise FenceError(f"{name}:{open_at}: PER-BEGIN never closed")
    return mask


def strip_fences(lines, name="<text>"):
    mask = fence_mask(lines, name)
    return [line for line, fenced in zip(lines, mask) if not fenced]


def fenced_blocks(lines, name="<text>"):
    """(begin line number, description) of every fence."""
    fence_mask(lines, name)
    return [(n, BEGIN.match(line)["what"]) for n, line in enumerate(lines, start=1) if BEGIN.match(line)]


def tagged(lines, name):
    return list(zip(fence_mask(lines, name), lines))


def changes_outside_fences(name_a, lines_a, name_b, lines_b):
    """Non-equal diff lines that are not fenced on the side they belong to."""
    mask_a, mask_b = fence_mask(lines_a, name_a), fence_mask(lines_b, name_b)
    matcher = difflib.SequenceMatcher(None, tagged(lines_a, name_a), tagged(lines_b, name_b), autojunk=False)
    bad = []
    for tag, i1, i2, j1, j2 in matcher.get_opcodes():
        if tag == "equal":
            continue
        bad += [f"{name_a}:{i + 1}: {lines_a[i]!r}" for i in range(i1, i2) if not mask_a[i]]
        bad += [f"{name_b}:{j + 1}: {lines_b[j]!r}" for j in range(j1, j2) if not mask_b[j]]
    return bad


def changed_line_count(name_a, name_b):
    """Like `diff a b | grep -c '^[<>]'` (GNU diff when present, else difflib)."""
    if shutil.which("diff"):
        out = subprocess.run(["diff", str(REPO / name_a), str(REPO / name_b)], capture_output=True, text=True)
        assert out.returncode in (0, 1), out.stderr
        return sum(1 for line in out.stdout.splitlines() if line.startswith(("<", ">")))
    a, b = read_text(name_a).splitlines(), read_text(name_b).splitlines()
    opcodes = difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes()
    return sum((i2 - i1) + (j2 - j1) for tag, i1, i2, j1, j2 in opcodes if tag != "equal")


@pytest.fixture(scope="module")
def diff_summary():
    pairs = [(UNIFORM, PROPORTIONAL), (UNIFORM, RANK), (PROPORTIONAL, RANK)]
    summary = "changed lines: " + ", ".join(f"{a} vs {b}: {changed_line_count(a, b)}" for a, b in pairs)
    print("\n" + summary)
    return summary


# --------------------------------------------------------------------------- tests


@pytest.mark.parametrize("name", [UNIFORM, PROPORTIONAL, RANK])
def test_no_crlf(name):
    assert b"\r" not in (REPO / name).read_bytes()


def test_uniform_has_no_fences():
    lines = read_lines(UNIFORM)
    assert not any(MARKER_LIKE.match(line) for line in lines)
    assert strip_fences(lines, UNIFORM) == lines


@pytest.mark.parametrize("name", PER_SCRIPTS)
def test_fences_are_well_formed_and_described(name, diff_summary):
    lines = read_lines(name)
    blocks = fenced_blocks(lines, name)  # raises FenceError when malformed
    assert blocks, f"{name} has no PER fences; {diff_summary}"
    for n, what in blocks:
        assert what.strip(), f"{name}:{n}: empty description"


@pytest.mark.parametrize("name", PER_SCRIPTS)
def test_removing_fences_gives_uniform(name, diff_summary):
    uniform = read_lines(UNIFORM)
    stripped = strip_fences(read_lines(name), name)
    if stripped != uniform:
        diff = "\n".join(difflib.unified_diff(uniform, stripped, UNIFORM, f"{name} without fences", lineterm=""))
        pytest.fail(f"{name} minus its fenced blocks differs from {UNIFORM}; {diff_summary}\n{diff[:6000]}")


@pytest.mark.parametrize("name", PER_SCRIPTS)
def test_diff_against_uniform_is_inside_fences(name, diff_summary):
    bad = changes_outside_fences(UNIFORM, read_lines(UNIFORM), name, read_lines(name))
    assert not bad, f"changed lines outside fences ({diff_summary}):\n" + "\n".join(bad[:50])


def test_diff_between_per_scripts_is_inside_fences(diff_summary):
    bad = changes_outside_fences(PROPORTIONAL, read_lines(PROPORTIONAL), RANK, read_lines(RANK))
    assert not bad, f"changed lines outside fences ({diff_summary}):\n" + "\n".join(bad[:50])


def test_per_scripts_differ_from_uniform_and_each_other(diff_summary):
    uniform, prop, rank = (read_text(n) for n in (UNIFORM, PROPORTIONAL, RANK))
    assert prop != uniform and rank != uniform and prop != rank, diff_summary


# --------------------------------------------------------------------------- the checker itself


def test_checker_accepts_a_fenced_addition_and_rejects_edits():
    base = ["a = 1", "", "def f():", "    return a", ""]
    good = ["a = 1", "", "def f():", "    # PER-BEGIN: double it", "    a2 = 2 * a", "", "    # PER-END",
            "    return a", ""]  # fmt: skip
    assert strip_fences(good) == base
    assert changes_outside_fences("base", base, "good", good) == []
    edited = good[:-2] + ["    return a + 1", ""]
    assert strip_fences(edited) != base
    assert changes_outside_fences("base", base, "edited", edited) == ["base:4: '    return a'",
                                                                       "edited:8: '    return a + 1'"]  # fmt: skip
    for broken in (
        ["# PER-BEGIN: x", "# PER-BEGIN: y", "# PER-END", "# PER-END"],  # nested
        ["# PER-BEGIN: x", "a = 1"],  # never closed
        ["a = 1", "# PER-END"],  # stray END
        ["# PER-BEGIN:", "# PER-END"],  # no description
        ["# PER-BEGIN:    ", "# PER-END"],  # blank description
        ["#PER-BEGIN: x", "# PER-END"],  # malformed marker
        ["# PER-BEGIN: x", "# PER-END here"],  # malformed marker
    ):
        with pytest.raises(FenceError):
            fence_mask(broken)
