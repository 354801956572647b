"""The grader's first test of a PER script: each graded part leaves what the rest of its file
reads (parts.INTERFACE), and a crash is told as the part's own line, never another's.

The grader copies this file into its checks' folder as tests/test_interface.py and runs it before
tests/test_formulas.py; grading.json beside the tests names the script, the parts taken from the
student's file ("graded") and where each part's body lies in the hybrid. The hybrid runs in the
submission's own process (remote.py), with test_formulas.py's flags; what the loop holds at the
start of each step comes back as data, and the promises of the graded parts are checked here.
So a part left as `pass` fails as "part 4: rb is not defined", not as the harness's KeyError or
part 9's stack of an empty list.
"""

import json
from pathlib import Path

import pytest
import torch

from remote import Gone, submission
from test_formulas import ARGS, PER_ARGS, variant

ROOT = Path(__file__).resolve().parent.parent
GRADING = json.loads((ROOT / "grading.json").read_text(encoding="utf-8"))
SCRIPT = ROOT / GRADING["script"]
HYBRID = (ROOT / GRADING["hybrid"]).read_text(encoding="utf-8").split("\n")
GRADED = GRADING["graded"]


class Broken(Exception):
    """A graded part broke its promise; the message says which part and which name."""


# ----------------------------------------------------------------- the promises, part by part


def fresh_buffer(module, transitions=4):
    rb = module.ReplayBuffer(8, 2, 1, seed=0)
    for i in range(transitions):
        rb.add([i, 0.0], [0.0], 0.0, [i, 1.0], False)
    return rb


def buffer_promises(module, number):
    """Parts 1 and 3, on a buffer of their own: the names they set, what sample returns."""
    rb = module.ReplayBuffer(8, 2, 1, seed=0)
    if number == 1:
        names = ["priorities", "max_priority"]
        names += ["alpha", "eps"] if variant(SCRIPT) == "proportional" else []
        for name in names:
            if not hasattr(rb, name):
                raise Broken(f"self.{name} is not set (the buffer's other methods read it)")
        if rb.max_priority != 1:
            raise Broken(
                f"self.max_priority starts at 1 (p_1 = 1): expected 1, got {rb.max_priority}"
            )
    if number == 3:
        rb = fresh_buffer(module)
        drawn = rb.sample(2, 0.5)
        if not isinstance(drawn, tuple) or len(drawn) != 3:
            got = f"{len(drawn)} values" if isinstance(drawn, tuple) else type(drawn).__name__
            raise Broken(f"sample(batch_size, beta) returns (batch, weights, indices): got {got}")
        weights, indices = drawn[1], drawn[2]
        if not (torch.is_tensor(weights) and weights.dtype == torch.float32):
            got = weights.dtype if torch.is_tensor(weights) else type(weights).__name__
            raise Broken(f"sample's weights are a float32 tensor: got {got}")
        if tuple(weights.shape) != (2,) or len(indices) != 2:
            raise Broken(
                f"sample(2, beta) returns 2 weights and 2 indices: got weights of shape "
                f"{tuple(weights.shape)} and {len(indices)} indices"
            )
        rb.update_priorities(indices, torch.tensor([0.5, 3.0]))
        if rb.max_priority < 3.0:
            raise Broken(
                "update_priorities raises self.max_priority to the largest new priority: "
                f"expected at least 3.0 after a |TD error| of 3, got {rb.max_priority}"
            )


def loop_promises(facts, learning, started=True):
    """Parts 4-8, on what the loop held at the start of a step (`started`: a step ran before it;
    `learning`: an update ran), as runner.facts reports it."""
    promises = {
        4: lambda: facts["rb"],
        5: lambda: not started or facts["beta"] == "float",
        6: lambda: not learning or len(facts["defined"]) == 3,
        7: lambda: not learning or facts["qf_loss"] == [],
        8: lambda: facts["mean_weight"] == facts["updates_qf_loss"],
    }
    said = {
        4: "rb is not defined as a ReplayBuffer (the loop calls rb.add and rb.sample)",
        5: "beta is not defined as a float (the loop passes it to rb.sample and logs it)",
        6: "batch, weights and indices are not all defined after rb.sample",
        7: "qf_loss is a scalar tensor (the mean over the batch): "
        f"got {shape_of(facts['qf_loss'])}",
        8: 'updates["mean_weight"] gets the batch\'s weights at every update: expected '
        f"{facts['updates_qf_loss']} entries this episode, got {facts['mean_weight']}",
    }
    for number in GRADED:
        if number in promises and facts["updates"] and not promises[number]():
            raise Broken(f"part {number}: {said[number]}")


def shape_of(found):
    return f"shape {tuple(found)}" if isinstance(found, list) else str(found)[:40]


# ----------------------------------------------------------------- where a crash happened


def part_at(line):
    """The number of the part whose body holds line (1-based) of the script, or None."""
    for number, first, last in GRADING["parts"]:
        if first <= line <= last:
            return number
    return None


def told(error):
    """A crash, told in the words of the graded part: its own line if it raised there; else
    the promise it broke; else the error, without the line of the code that hit it."""
    lines = [n for n in error["lines"] if isinstance(n, int) and 1 <= n <= len(HYBRID)]
    line = lines[-1] if lines else None
    number = part_at(line) if line else None
    what = f"{error['type']}: {error['message']}"
    if number in GRADED:
        return f"part {number} crashes at line {line}: {HYBRID[line - 1].strip()}\n{what}"
    if error.get("facts"):
        try:
            loop_promises(error["facts"], learning=True)
        except Broken as broken:
            return str(broken)
    parts = ", ".join(str(n) for n in GRADED)
    return f"the code around part(s) {parts} failed on what they leave: {what}"


# ----------------------------------------------------------------- the test


def test_each_graded_part_leaves_what_the_file_reads():
    try:
        module = submission().module(SCRIPT.stem)
        for number in (1, 3):
            if number in GRADED:
                try:
                    buffer_promises(module, number)
                except Broken as broken:
                    pytest.fail(f"part {number}: {broken}", pytrace=False)
                except Gone:
                    raise
                except Exception as error:  # the student's code may raise anything
                    pytest.fail(
                        f"part {number} crashes: {type(error).__name__}: {error}", pytrace=False
                    )
        record = submission().run(SCRIPT.name, ARGS + PER_ARGS[variant(SCRIPT)])
    except Gone as gone:
        pytest.fail(str(gone), pytrace=False)
    except Exception as error:  # the module's import: the student's code may raise anything
        pytest.fail(f"the script does not import: {type(error).__name__}: {error}", pytrace=False)
    steps = record["facts"]
    learning_starts = steps[0]["learning_starts"] if steps else 0
    try:
        for step, facts in enumerate(steps):
            last = step == len(steps) - 1 and record["error"] is None
            learning = last or (learning_starts is not None and step >= learning_starts)
            loop_promises(facts, learning=learning, started=step > 0)
    except Broken as broken:
        pytest.fail(str(broken), pytrace=False)
    if record["error"] is not None:
        pytest.fail(told(record["error"]), pytrace=False)
