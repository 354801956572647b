"""The grader's first test of a PER script: each graded part leaves what the rest of its file
reads (parts.INTERFACE), and a crash is told as the part's own line, never another's.

The grader copies this file into its scratch folder as tests/test_interface.py and runs it
before tests/test_formulas.py; grading.json beside the tests names the script, the parts taken
from the student's file ("graded") and where each part's body lies in the hybrid. The script
runs once, in this process, with test_formulas.py's flags; before each step the loop's names
are checked against what the graded parts promise. So a part left as `pass` fails as "part 4:
rb is not defined", not as the harness's KeyError or part 9's stack of an empty list.
"""

import importlib
import json
import signal
import sys
import traceback
from pathlib import Path

import pytest
import torch

from stepper import run_in_process
from test_formulas import ARGS, PER_ARGS, variant

ROOT = Path(__file__).resolve().parent.parent
GRADING = json.loads((ROOT / "grading.json").read_text(encoding="utf-8"))
SCRIPT = ROOT / GRADING["script"]
GRADED = GRADING["graded"]
TIME_LIMIT = 60  # seconds for the 48 steps: more means an endless loop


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
            raise Broken(f"self.max_priority starts at 1 (p_1 = 1): expected 1, got {rb.max_priority}")  # fmt: skip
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


def loop_promises(ns, learning, started=True):
    """Parts 4-8, on the loop's names at the start of a step (`started`: a step ran before it;
    `learning`: an update ran)."""
    promises = {
        4: lambda: "rb" in ns and isinstance(ns["rb"], ns["ReplayBuffer"]),
        5: lambda: not started or isinstance(ns.get("beta"), float),
        6: lambda: not learning or all(name in ns for name in ("batch", "weights", "indices")),
        7: lambda: (
            not learning or (torch.is_tensor(ns.get("qf_loss")) and ns["qf_loss"].dim() == 0)
        ),  # fmt: skip
        8: lambda: (
            len(ns["updates"].get("mean_weight", ())) == len(ns["updates"].get("qf_loss", ()))
        ),  # fmt: skip
    }
    said = {
        4: "rb is not defined as a ReplayBuffer (the loop calls rb.add and rb.sample)",
        5: "beta is not defined as a float (the loop passes it to rb.sample and logs it)",
        6: "batch, weights and indices are not all defined after rb.sample",
        7: f"qf_loss is a scalar tensor (the mean over the batch): got {shape_of(ns.get('qf_loss'))}",  # fmt: skip
        8: 'updates["mean_weight"] gets the batch\'s weights at every update: expected '
        f"{len(ns.get('updates', {}).get('qf_loss', ()))} entries this episode, got "
        f"{len(ns.get('updates', {}).get('mean_weight', ()))}",
    }
    for number in GRADED:
        if number in promises and "updates" in ns and not promises[number]():
            raise Broken(f"part {number}: {said[number]}")


def shape_of(value):
    return f"shape {tuple(value.shape)}" if torch.is_tensor(value) else type(value).__name__


# ----------------------------------------------------------------- where a crash happened


def part_at(line):
    """The number of the part whose body holds line (1-based) of the script, or None."""
    for number, first, last in GRADING["parts"]:
        if first <= line <= last:
            return number
    return None


def script_frame(error):
    """The innermost frame of the traceback that runs a line of the script."""
    frames = [f for f, _ in traceback.walk_tb(error.__traceback__) if Path(f.f_code.co_filename) == SCRIPT]  # fmt: skip
    return frames[-1] if frames else None


def told(error, ns=None):
    """A crash, told in the words of the graded part: its own line if it raised there; else
    the promise it broke; else the error, without the line of the code that hit it."""
    frame = script_frame(error)
    line = frame.f_lineno if frame else None
    number = part_at(line) if line else None
    if number in GRADED:
        code = SCRIPT.read_text(encoding="utf-8").split("\n")[line - 1].strip()
        return f"part {number} crashes at line {line}: {code}\n{type(error).__name__}: {error}"
    if frame is not None:
        try:
            loop_promises(frame.f_globals, learning=True)
        except Broken as broken:
            return str(broken)
    parts = ", ".join(str(n) for n in GRADED)
    return f"the code around part(s) {parts} failed on what they leave: {type(error).__name__}: {error}"  # fmt: skip


# ----------------------------------------------------------------- the test


class Watch:
    """Stands in for tqdm: checks the loop's names before each step."""

    def __init__(self, iterable, **_):
        self.iterable = iterable

    def __iter__(self):
        ns = sys._getframe(1).f_globals
        learning_starts = ns["args"].learning_starts
        for step in self.iterable:
            loop_promises(ns, learning=step >= learning_starts, started=step > 0)
            yield step
        loop_promises(ns, learning=True)

    def set_postfix(self, *args, **kwargs):
        pass

    def close(self):
        pass


def out_of_time(signum, frame):
    raise TimeoutError(f"no end within {TIME_LIMIT} s: an endless loop?")


def test_each_graded_part_leaves_what_the_file_reads(tmp_path):
    sys.path.insert(0, str(ROOT))
    signal.signal(signal.SIGALRM, out_of_time)
    signal.alarm(TIME_LIMIT)
    try:
        module = importlib.import_module(SCRIPT.stem)
        for number in (1, 3):
            if number in GRADED:
                try:
                    buffer_promises(module, number)
                except Broken as broken:
                    pytest.fail(f"part {number}: {broken}", pytrace=False)
        argv = ARGS + PER_ARGS[variant(SCRIPT)]
        run_in_process(SCRIPT, argv, tmp_path, bar=Watch)
    except Broken as broken:
        pytest.fail(str(broken), pytrace=False)
    except Exception as error:  # the student's code may raise anything
        pytest.fail(told(error), pytrace=False)
    finally:
        signal.alarm(0)
