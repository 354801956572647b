"""The parts of an assignment, their stubs, and hybrids of a reference file and a student's.

A PER script's parts are its fences (`# PER-BEGIN: <description>` ... `# PER-END`, see
tests/test_diff.py) that hold code to write; the others (GIVEN) stay as they are. The body of a
part is replaced by a stub: the `def` lines and docstrings it holds stay, every body becomes one
`raise NotImplementedError("PER part N")`. sumtree.py's parts are the bodies of
the sum tree's compiled loops (SUMTREE_PARTS), below their docstrings.

A part is graded inside the reference file: the hybrid is the reference with that one part's
body taken from the student's file, so a mistake in one part fails that part and no other.
"""

import ast
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCRIPTS = ("ddpg_per_rank.py", "ddpg_per_proportional.py")
SUMTREE = "sumtree.py"

BEGIN = re.compile(r"^(?P<indent>[ \t]*)# PER-BEGIN: (?P<what>.*\S.*)$")
END = re.compile(r"^[ \t]*# PER-END[ \t]*$")

# Fences that hold nothing to implement (matched by the start of their description), and why.
GIVEN = {
    "the docstring names the variant": "the module docstring: text, nothing to run",
    "the priority structure, the one module": "the import of the priority structure",
    "the prioritization hyperparameters": "the Args fields: --help and the tests use them as given",
    "the ranges of the prioritization hyperparameters": "input checks (tests/test_scripts.py)",
    "the largest priority exponent": "a float64 bound on alpha, numerics rather than PER",
    "the buffer keeps a priority per slot": "the buffer's docstring and signature: its interface",
    "log beta, the importance weights": "the names of progress.csv's PER columns",
}
SUMTREE_PARTS = ("_set_leaves", "_find_leaves", "_sample_leaves")  # SumTree's update, find, sample

# What the rest of its file reads from each part: the stub's comment says it, and
# coursework/checks.py checks it before the formulas. Both PER scripts have these nine parts.
INTERFACE = {
    1: "self.priorities (the priority structure) and self.max_priority (the running maximum "
    "priority, 1 at first): add, sample, update_priorities and the log read them.",
    2: "no new name; the priority of slot self.pos in self.priorities, which sample reads.",
    3: "sample(batch_size, beta) returns (batch, weights, indices): weights a float32 tensor of "
    "shape (batch_size,), indices the slots drawn. update_priorities(indices, td_errors) writes "
    "the new priorities and raises self.max_priority.",
    4: "rb, the ReplayBuffer: the loop calls rb.add, rb.sample and rb.update_priorities and logs "
    "rb.max_priority.",
    5: "beta, a float: the loop passes it to rb.sample and the log writes it.",
    6: "batch (the critic and the actor read it), weights (the loss) and indices (the new "
    "priorities, the replay diagnostics).",
    7: "qf_loss, a scalar tensor: the loop calls qf_loss.backward() and logs it.",
    8: "updates[\"mean_weight\"], one entry per update (the batch's weights): the episode's row "
    "averages it and part 9 reads it.",
    9: 'row["beta"], row["max_priority"] and row["ess"]: progress.write(row) writes them.',
}
PROPORTIONAL_INTERFACE = {
    1: INTERFACE[1] + " Also self.alpha and self.eps, which add and update_priorities read."
}
SUMTREE_INTERFACE = {
    1: "nothing returned: it writes tree in place; SumTree.total, find and sample read the sums.",
    2: "an int64 array of leaf indices, one per value: SumTree.find calls it.",
    3: "an int64 array of len(uniforms) leaf indices: SumTree.sample calls it.",
}


@dataclass
class Part:
    """Part `number`: lines [start, end) of its file are the body a student writes."""

    number: int
    description: str
    start: int
    end: int
    stub_line: str  # the line of the stub that marks the part as not done


class BadFile(Exception):
    """A file that cannot be graded or cut into an assignment (the message says why)."""


def kind_of(path):
    """'ddpg_per_rank.py', 'ddpg_per_proportional.py' or 'sumtree.py': which reference a file
    answers, from the start of its name (as tests/test_formulas.py tells the variant)."""
    name = Path(path).name
    for reference in SCRIPTS + (SUMTREE,):
        if name.startswith(reference.removesuffix(".py")):
            return reference
    raise BadFile(
        f"{path}: the name must start with ddpg_per_rank, ddpg_per_proportional or sumtree"
    )


def is_given(description):
    return any(description.startswith(prefix) for prefix in GIVEN)


def raise_line(indent, label, number):
    """The stub's line: the part's description stands above it (its PER-BEGIN or docstring)."""
    return f'{indent}raise NotImplementedError("{label} part {number}")'


def interface_of(reference, number):
    """What the rest of the file reads from part `number` of `reference` (INTERFACE)."""
    if reference == SUMTREE:
        return SUMTREE_INTERFACE[number]
    if reference == "ddpg_per_proportional.py":
        return PROPORTIONAL_INTERFACE.get(number, INTERFACE[number])
    return INTERFACE[number]


def interface_comment(indent, reference, number):
    """The stub's comment lines: what the rest of the file reads from this part."""
    label = "Returns" if reference == SUMTREE else "Leaves for the rest of the file"
    text = f"{label}: {interface_of(reference, number)}"
    width = 100 - len(indent) - 2
    return [f"{indent}# {line}" for line in textwrap.wrap(text, width)]


def fence_parts(lines, name):
    """The parts of a PER script: its fences that are not GIVEN, numbered from 1."""
    parts, begin, indent, what = [], None, "", ""
    for n, line in enumerate(lines):
        if match := BEGIN.match(line):
            if begin is not None:
                raise BadFile(f"{name}:{n + 1}: PER-BEGIN inside the fence opened at {begin + 1}")
            begin, indent, what = n, match["indent"], match["what"]
        elif END.match(line):
            if begin is None:
                raise BadFile(f"{name}:{n + 1}: PER-END without PER-BEGIN")
            if not is_given(what):
                stub = raise_line(indent, "PER", len(parts) + 1).strip()
                parts.append(Part(len(parts) + 1, what, begin + 1, n, stub))
            begin = None
    if begin is not None:
        raise BadFile(f"{name}:{begin + 1}: PER-BEGIN never closed")
    return parts


def function_parts(lines, name):
    """The parts of sumtree.py: the bodies of SUMTREE_PARTS, below their docstrings."""
    try:
        tree = ast.parse("\n".join(lines))
    except SyntaxError as error:
        raise BadFile(f"{name}:{error.lineno}: {error.msg}") from None
    functions = {node.name: node for node in tree.body if isinstance(node, ast.FunctionDef)}
    parts = []
    for number, function in enumerate(SUMTREE_PARTS, start=1):
        if function not in functions:
            raise BadFile(f"{name}: no function {function}")
        node = functions[function]
        docstring = ast.get_docstring(node) or ""
        summary = docstring.splitlines()[0].rstrip(".") if docstring else ""
        description = f"{function}: {summary}"
        first = node.body[0]
        start = first.end_lineno if docstring else first.lineno - 1
        stub = raise_line("", "sumtree", number).strip()
        parts.append(Part(number, description, start, node.end_lineno, stub))
    return parts


def find_parts(lines, name):
    return function_parts(lines, name) if kind_of(name) == SUMTREE else fence_parts(lines, name)


def read_lines(path):
    try:
        return Path(path).read_text(encoding="utf-8").split("\n")
    except (OSError, UnicodeDecodeError) as error:
        raise BadFile(f"{path}: {error.strerror if isinstance(error, OSError) else error}")


def indent_of(line):
    return line[: len(line) - len(line.lstrip())]


def stub_body(lines, part, reference):
    """The stub of a part: its def lines and docstrings kept (not the comments of the body),
    each body one raise, and above them a comment naming what the rest of the file reads from
    the part."""
    label = "sumtree" if reference == SUMTREE else "PER"
    body = lines[part.start : part.end]
    indent = indent_of(next(line for line in body if line.strip()))
    comment = interface_comment(indent, reference, part.number)
    if label == "sumtree":
        return comment + [raise_line(indent, label, part.number)]
    base = min(len(indent_of(line)) for line in body if line.strip())
    code = "\n".join(line[base:] for line in body)
    functions = [node for node in ast.parse(code).body if isinstance(node, ast.FunctionDef)]
    if not functions:
        return comment + [raise_line(indent, label, part.number)]
    stub = comment
    for node in functions:
        first = node.body[0]
        keep = first.end_lineno if ast.get_docstring(node) else first.lineno - 1
        inner = indent_of(body[first.lineno - 1])
        header = [line for line in body[node.lineno - 1 : keep] if not line.strip().startswith("#")]
        stub += header + [
            raise_line(inner, label, part.number),
            "",
        ]
    return stub


def assignment_text(reference):
    """A reference file (a name in REPO) with every part replaced by its stub."""
    lines = read_lines(REPO / reference)
    parts = find_parts(lines, reference)
    return "\n".join(
        splice(lines, parts, {p.number: stub_body(lines, p, reference) for p in parts})
    )


def dedented(lines):
    """A part's lines as code at column 0: the indent of its least indented code line removed,
    comment lines indented less than that blanked (they would break the parse)."""
    code = [line for line in lines if line.strip() and not line.strip().startswith("#")]
    base = min((len(indent_of(line)) for line in code), default=0)
    return "\n".join(line[base:] if not line[:base].strip() else "" for line in lines)


def normalised(lines):
    """A part's code with whitespace, comments and layout normalised away (its AST), or None
    if it does not parse."""
    try:
        return ast.dump(ast.parse(dedented(lines)))
    except SyntaxError:
        return None


def splice(lines, parts, bodies):
    """lines with the body of each part whose number is in bodies replaced by bodies[number]."""
    out, at = [], 0
    for part in parts:
        if part.number in bodies:
            out += lines[at : part.start] + bodies[part.number]
            at = part.end
    return out + lines[at:]


@dataclass
class Answer:
    """A student's file matched against its reference, part by part."""

    path: Path
    reference: str  # the name of the reference file in REPO
    lines: list
    parts: list
    reference_lines: list
    reference_parts: list

    def body(self, number):
        part = self.parts[number - 1]
        return self.lines[part.start : part.end]

    def done(self, number):
        part = self.parts[number - 1]
        return not any(line.strip() == part.stub_line for line in self.body(number))

    def reference_body(self, number):
        ref = self.reference_parts[number - 1]
        return self.reference_lines[ref.start : ref.end]

    def same_as_reference(self, number):
        """Whether the part is the reference's code, up to whitespace, comments and layout."""
        theirs = normalised(self.body(number))
        return theirs is not None and theirs == normalised(self.reference_body(number))

    def hybrid(self, numbers):
        """The reference file with the parts `numbers` taken from the student's file."""
        bodies = {n: self.body(n) for n in numbers}
        return "\n".join(splice(self.reference_lines, self.reference_parts, bodies))

    def edited_outside_parts(self):
        """Whether lines outside the parts differ from the reference (the grader ignores them)."""
        empty = {p.number: [] for p in self.parts}
        mine = splice(self.lines, self.parts, empty)
        theirs = splice(self.reference_lines, self.reference_parts, empty)
        return [line.rstrip() for line in mine] != [line.rstrip() for line in theirs]


def load_answer(path):
    """A student's file and its reference; BadFile unless their parts match by description."""
    path = Path(path)
    reference = kind_of(path)
    lines = read_lines(path)
    parts = find_parts(lines, path)
    reference_lines = read_lines(REPO / reference)
    reference_parts = find_parts(reference_lines, reference)
    for ours, theirs in zip(reference_parts, parts + [None] * len(reference_parts)):
        if theirs is None or theirs.description != ours.description:
            found = f"'{theirs.description}'" if theirs else "nothing"
            raise BadFile(
                f"{path}: part {ours.number} should be '{ours.description}', found {found} "
                "(keep the line that opens each part as the assignment gives it)"
            )
    if len(parts) != len(reference_parts):
        raise BadFile(f"{path}: {len(parts)} parts, the assignment has {len(reference_parts)}")
    return Answer(path, reference, lines, parts, reference_lines, reference_parts)
