"""Fence test: the PER scripts are ddpg_uniform.py with fenced blocks added or swapped in.

Every line in which a PER script differs from ddpg_uniform.py lies in a block

    # PER-BEGIN: <what and why>
    ...
    # PER-END

(markers may be indented). The definition checked here:

1. Well-formed fences: every BEGIN has a non-empty description and is closed by an END
   before the next BEGIN; no stray END; no comment line that only looks like a marker
   (``#PER-BEGIN: x``, ``# PER-END here``); no CRLF. ddpg_uniform.py has no fences, so
   removing its fenced blocks leaves it unchanged.
2. Structure (alignment-free): write a PER script as U0 F1 U1 F2 ... Fm Um, with Fk its
   fenced blocks and Uk the unfenced runs between them. Then ddpg_uniform.py must be
   U0 D1 U1 D2 ... Dm Um for some runs Dk of uniform lines (possibly empty): the lines
   that fence k replaces. So removing the fenced blocks from the PER script, and the
   replaced runs Dk from uniform, leaves the same text line for line; a PER script never
   edits or deletes a line of uniform except where a fence stands.
3. Line diff (difflib opcodes), as `diff` would show it: uniform vs each PER script,
   every non-equal opcode's PER-side range lies inside fences, and a pure deletion from
   uniform sits next to a fence. PER vs PER: every non-equal opcode lies inside fences in
   both files. Lines are compared together with their fenced/unfenced status, so difflib
   cannot pair a fenced line with an identical unfenced one (e.g. a blank line).

The changed-line counts (as `diff a b | grep -c '^[<>]'`) are printed (pytest -s) and
are part of every assertion message.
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
MARKER_LIKE = re.compile(r"^[ \t]*#[ \t]*PER-(BEGIN|END)")  # a marker line, well formed or not


class FenceError(AssertionError):
    pass


# --------------------------------------------------------------------------- helpers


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
    """(line number of BEGIN, description) of every fence."""
    fence_mask(lines, name)
    return [
        (n, BEGIN.match(line)["what"]) for n, line in enumerate(lines, start=1) if BEGIN.match(line)
    ]


def unfenced_runs(lines, name="<text>"):
    """[U0, U1, ..., Um]: the unfenced runs before, between and after the m fences."""
    mask = fence_mask(lines, name)
    runs, current, previous = [], [], False
    for line, fenced in zip(lines, mask):
        if fenced and not previous:
            runs.append(current)
            current = []
        if not fenced:
            current.append(line)
        previous = fenced and not END.match(line)  # an END closes its fence
    runs.append(current)
    return runs


def find_run(base, run, start):
    """Leftmost position >= start where run occurs in base, or None."""
    for at in range(start, len(base) - len(run) + 1):
        if base[at : at + len(run)] == run:
            return at
    return None


def replaced_runs(base, lines, name="<text>"):
    """Match base against U0 * U1 * ... * Um (Uk: the unfenced runs of lines, anchored at both
    ends). Returns [D1, ..., Dm], the base lines each fence replaces, or raises FenceError.

    For a pattern of literal pieces separated by wildcards, taking the leftmost occurrence of
    each middle piece is always safe: it leaves the most room for the pieces after it."""
    runs = unfenced_runs(lines, name)
    if len(runs) == 1:
        if base != runs[0]:
            raise FenceError(f"{name} has no fences but differs from the base")
        return []
    first, middle, last = runs[0], runs[1:-1], runs[-1]
    if base[: len(first)] != first:
        raise FenceError(f"{name}: the lines before the first fence are not the base's first lines")
    tail_at = len(base) - len(last)
    if tail_at < len(first) or base[tail_at:] != last:
        raise FenceError(f"{name}: the lines after the last fence are not the base's last lines")
    begins = [n for n, _ in fenced_blocks(lines, name)]
    pos, replaced = len(first), []
    for k, run in enumerate(middle, start=1):
        at = find_run(base[:tail_at], run, pos)
        if at is None:
            raise FenceError(
                f"{name}: the {len(run)} unfenced lines after fence {k} (PER-BEGIN at line "
                f"{begins[k - 1]}) do not follow in the base in order: one of them was added, "
                f"edited or deleted outside a fence (first of them: {run[0]!r})"
            )
        replaced.append(base[pos:at])
        pos = at + len(run)
    replaced.append(base[pos:tail_at])
    return replaced


def interleave(runs, replaced):
    """U0 D1 U1 ... Dm Um: the base text rebuilt from unfenced and replaced runs."""
    out = list(runs[0])
    for d, u in zip(replaced, runs[1:]):
        out += d + u
    return out


def tagged(lines, name):
    return list(zip(fence_mask(lines, name), lines))


def diff_opcodes(name_a, lines_a, name_b, lines_b):
    matcher = difflib.SequenceMatcher(
        None, tagged(lines_a, name_a), tagged(lines_b, name_b), autojunk=False
    )
    return [op for op in matcher.get_opcodes() if op[0] != "equal"]


def next_to_fence(mask, j):
    """Whether a deletion at position j (between lines j-1 and j) touches a fence."""
    return (j > 0 and mask[j - 1]) or (j < len(mask) and mask[j])


def changes_outside_fences_vs_base(base_name, base, name, lines):
    """Diff lines against an unfenced base: the PER side of every change must be fenced; a
    base line may disappear only where a fence stands."""
    mask = fence_mask(lines, name)
    bad = []
    for _, i1, i2, j1, j2 in diff_opcodes(base_name, base, name, lines):
        bad += [f"{name}:{j + 1}: {lines[j]!r}" for j in range(j1, j2) if not mask[j]]
        if j1 == j2 and not next_to_fence(mask, j1):
            bad += [f"{base_name}:{i + 1}: deleted {base[i]!r}" for i in range(i1, i2)]
    return bad


def changes_outside_fences_between(name_a, lines_a, name_b, lines_b):
    """Diff lines between two fenced files: every changed line must be fenced in its file."""
    mask_a, mask_b = fence_mask(lines_a, name_a), fence_mask(lines_b, name_b)
    bad = []
    for _, i1, i2, j1, j2 in diff_opcodes(name_a, lines_a, name_b, lines_b):
        bad += [f"{name_a}:{i + 1}: {lines_a[i]!r}" for i in range(i1, i2) if not mask_a[i]]
        bad += [f"{name_b}:{j + 1}: {lines_b[j]!r}" for j in range(j1, j2) if not mask_b[j]]
    return bad


def changed_line_count(name_a, name_b):
    """Like `diff a b | grep -c '^[<>]'` (GNU diff when present, else difflib)."""
    if shutil.which("diff"):
        out = subprocess.run(
            ["diff", str(REPO / name_a), str(REPO / name_b)], capture_output=True, text=True
        )
        assert out.returncode in (0, 1), out.stderr
        return sum(1 for line in out.stdout.splitlines() if line.startswith(("<", ">")))
    a, b = read_text(name_a).splitlines(), read_text(name_b).splitlines()
    opcodes = difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes()
    return sum((i2 - i1) + (j2 - j1) for tag, i1, i2, j1, j2 in opcodes if tag != "equal")


@pytest.fixture(scope="module")
def diff_summary():
    pairs = [(UNIFORM, PROPORTIONAL), (UNIFORM, RANK), (PROPORTIONAL, RANK)]
    summary = "changed lines: " + ", ".join(
        f"{a} vs {b}: {changed_line_count(a, b)}" for a, b in pairs
    )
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
    blocks = fenced_blocks(read_lines(name), name)  # raises FenceError when malformed
    assert blocks, f"{name} has no PER fences; {diff_summary}"
    for n, what in blocks:
        assert what.strip(), f"{name}:{n}: empty description"


@pytest.mark.parametrize("name", PER_SCRIPTS)
def test_uniform_is_per_script_with_fences_swapped_back(name, diff_summary):
    uniform, lines = read_lines(UNIFORM), read_lines(name)
    replaced = replaced_runs(uniform, lines, name)  # raises FenceError with the first mismatch
    runs = unfenced_runs(lines, name)
    assert interleave(runs, replaced) == uniform, diff_summary
    assert strip_fences(lines, name) == [line for run in runs for line in run]
    n_replaced = sum(len(run) for run in replaced)
    print(f"\n{name}: {len(replaced)} fences replace {n_replaced} uniform lines")


@pytest.mark.parametrize("name", PER_SCRIPTS)
def test_diff_against_uniform_is_inside_fences(name, diff_summary):
    bad = changes_outside_fences_vs_base(UNIFORM, read_lines(UNIFORM), name, read_lines(name))
    assert not bad, f"changed lines outside fences ({diff_summary}):\n" + "\n".join(bad[:50])


def test_diff_between_per_scripts_is_inside_fences(diff_summary):
    bad = changes_outside_fences_between(
        PROPORTIONAL, read_lines(PROPORTIONAL), RANK, read_lines(RANK)
    )
    assert not bad, f"changed lines outside fences ({diff_summary}):\n" + "\n".join(bad[:50])


def test_per_scripts_differ_from_uniform_and_each_other(diff_summary):
    uniform, prop, rank = (read_text(n) for n in (UNIFORM, PROPORTIONAL, RANK))
    assert prop != uniform and rank != uniform and prop != rank, diff_summary


# --------------------------------------------------------------------------- the checker itself

BASE = ["a = 1", "", "def f():", "    return a", ""]
ADDED = [
    "a = 1",
    "",
    "def f():",
    "    # PER-BEGIN: double it",
    "    a2 = 2 * a",
    "",
    "    # PER-END",
]
ADDED += ["    return a", ""]
SWAPPED = [
    "a = 1",
    "",
    "def f():",
    "    # PER-BEGIN: return double",
    "    return 2 * a",
    "    # PER-END",
    "",
]
EDITED = ADDED[:-2] + ["    return a + 1", ""]  # an unfenced edit
DELETED = [
    "a = 1",
    "def f():",
    "    # PER-BEGIN: x",
    "    pass",
    "    # PER-END",
    "    return a",
    "",
]  # "" gone


def test_checker_accepts_fenced_additions_and_replacements():
    for lines in (ADDED, SWAPPED, BASE):
        assert interleave(unfenced_runs(lines), replaced_runs(BASE, lines)) == BASE
        assert changes_outside_fences_vs_base("base", BASE, "per", lines) == []
    assert replaced_runs(BASE, ADDED) == [[]]
    assert replaced_runs(BASE, SWAPPED) == [["    return a"]]
    other = [line.replace("2 * a", "3 * a") for line in ADDED]  # different fence content only
    assert changes_outside_fences_between("added", ADDED, "other", other) == []
    # a line one file replaces and the other keeps unfenced is a change outside a fence
    assert changes_outside_fences_between("added", ADDED, "swapped", SWAPPED) == [
        "added:8: '    return a'"
    ]


def test_checker_rejects_unfenced_edits_and_deletions():
    for lines in (EDITED, DELETED):
        with pytest.raises(FenceError):
            replaced_runs(BASE, lines)
    assert changes_outside_fences_vs_base("base", BASE, "edited", EDITED) == [
        "edited:8: '    return a + 1'"
    ]
    assert changes_outside_fences_vs_base("base", BASE, "deleted", DELETED) == [
        "base:2: deleted ''"
    ]
    assert changes_outside_fences_between("added", ADDED, "edited", EDITED) == [
        "added:8: '    return a'",
        "edited:8: '    return a + 1'",
    ]


def test_checker_rejects_malformed_fences():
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
