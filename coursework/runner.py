"""The submission's side: run its code and answer questions about it, with data.

This runs in the submission's own process, as an unprivileged user in an empty folder (jail.py
starts it; its files arrive through the request pipe). It holds no check, no reference value and
no key: it runs what it is asked to (the hybrid script for a few dozen steps, a method of a
buffer or a tree) and sends back what came out (wire.py). The checks' process decides what that
is worth, so nothing this process does or claims is a pass by itself.

Requests (one JSON header each, wire.py): run a script with a recording progress bar, import a
module, and getattr / call / getitem / len / deepcopy on anything it holds (by handle).
"""

import copy
import importlib
import itertools
import os
import runpy
import sys
import traceback

try:
    import wire
except ModuleNotFoundError:  # imported as coursework.runner (tests/stepper.py)
    from coursework import wire

MODELS = ("actor", "qf", "actor_target", "qf_target", "noise")
OPTIMIZERS = ("actor_optimizer", "qf_optimizer")
LOOP_VALUES = (
    "obs", "action", "reward", "next_obs", "terminated", "truncated", "episode_return",
    "episode_length", "batch", "weights", "indices", "beta", "target_q", "q", "td_error",
    "qf_loss", "actor_loss",
)  # fmt: skip
RUN_FILES = ("config.json", "progress.csv", "eval.csv", "replay_counts.csv")
MESSAGE = 300  # characters of an error's message that are sent back
RUNS = itertools.count()  # numbers the runs' folders, work/0, work/1, ...


class Held:
    """A snapshot kept here: the other side reads it a name at a time."""

    def __init__(self, state):
        self.state = state

    def __getitem__(self, name):
        return self.state[name]

    def keys(self):
        return list(self.state)


class Objects:
    """What this process holds for the other side, by number."""

    def __init__(self):
        self.held = []

    def handle(self, value):
        self.held.append(value)
        return len(self.held) - 1

    def get(self, number):
        if not isinstance(number, int) or not 0 <= number < len(self.held):
            raise LookupError(f"no object {number}")
        return self.held[number]


# ----------------------------------------------------------------- a run, step by step


def facts(ns):
    """What the loop holds at the start of a step: the names the parts promise, as data."""
    import torch

    rb_class = ns.get("ReplayBuffer")
    qf_loss = ns.get("qf_loss")
    updates = ns.get("updates")
    return {
        "rb": "rb" in ns and isinstance(rb_class, type) and isinstance(ns["rb"], rb_class),
        "beta": type(ns.get("beta")).__name__,
        "defined": [name for name in ("batch", "weights", "indices") if name in ns],
        "qf_loss": list(qf_loss.shape) if torch.is_tensor(qf_loss) else type(qf_loss).__name__,
        "updates": isinstance(updates, dict),
        "mean_weight": len(updates.get("mean_weight", ())) if isinstance(updates, dict) else 0,
        "updates_qf_loss": len(updates.get("qf_loss", ())) if isinstance(updates, dict) else 0,
        "learning_starts": getattr(ns.get("args"), "learning_starts", None),
    }


def snapshot(step, ns):
    """A deep copy of what the loop holds before `step` (an int, or "end" after the loop)."""
    import torch

    state = {"step": step, "args": ns.get("args")}
    for name in MODELS + ("rb",):
        if name in ns:
            state[name] = copy.deepcopy(ns[name])
    for name in OPTIMIZERS:
        if name in ns:
            state[name] = copy.deepcopy(ns[name].state_dict())
    for name in LOOP_VALUES:
        if name in ns:
            value = ns[name]
            state[name] = value.detach().clone() if torch.is_tensor(value) else copy.deepcopy(value)
    state["deterministic"] = torch.are_deterministic_algorithms_enabled()
    return state


class RecordingBar:
    """Stands in for tqdm: records the loop's facts and a snapshot before each step."""

    last = None

    def __init__(self, iterable, **_):
        self.iterable, self.snapshots, self.facts = iterable, [], []
        RecordingBar.last = self

    def __iter__(self):
        ns = sys._getframe(1).f_globals  # the script's module: the loop runs there
        for step in self.iterable:
            self.facts.append(facts(ns))
            self.snapshots.append(snapshot(step, ns))
            yield step
        self.facts.append(facts(ns))
        self.snapshots.append(snapshot("end", ns))

    def set_postfix(self, *args, **kwargs):
        pass

    def close(self):
        pass


def crash(error, script):
    """An error as data: its type, the start of its message, the lines of the script it ran and
    what the loop held where it stopped."""
    frames = [
        f for f, _ in traceback.walk_tb(error.__traceback__) if f.f_code.co_filename == script
    ]
    try:
        held = facts(frames[-1].f_globals) if frames else None
    except Exception:  # what the loop holds is the submission's: anything may fail on it
        held = None
    return {
        "type": type(error).__name__[:60],
        "message": str(error)[:MESSAGE],
        "lines": [f.f_lineno for f in frames],
        "facts": held,
    }


def run(script, argv):
    """Run script with argv in a folder of its own; its steps' records and the files it wrote."""
    import tqdm

    script = os.path.abspath(script)
    if os.path.exists("tiny_env.py"):
        importlib.import_module("tiny_env")  # registers the environments the checks run on
    # A fresh folder for every run: the files sent back are this run's, never an earlier one's
    # whose run folder sorts after it (runs_dir/{env_id}__{script}__{seed}__{time}).
    home, work = os.getcwd(), os.path.join("work", str(next(RUNS)))
    os.makedirs(work)
    os.chdir(work)
    sys.argv = [script, *argv]
    tqdm.tqdm = RecordingBar
    RecordingBar.last = None
    error = None
    try:
        runpy.run_path(script, run_name="__main__")
    except BaseException as caught:  # the submission's code may raise anything, exit included
        error = crash(caught, script)
    finally:
        os.chdir(home)
    bar = RecordingBar.last
    files = {}
    runs = os.path.join(work, "runs")
    for folder in sorted(os.listdir(runs)) if os.path.isdir(runs) else []:
        for name in RUN_FILES:
            path = os.path.join(runs, folder, name)
            if os.path.isfile(path) and not os.path.islink(path):
                with open(path, encoding="utf-8", errors="replace") as f:
                    files[name] = f.read(2**20)
    return {
        "snapshots": [Held(state) for state in bar.snapshots] if bar else [],
        "facts": bar.facts if bar else [],
        "files": files,
        "error": error,
    }


# ----------------------------------------------------------------- answering requests


def answer(request, objects):
    """The value a request asks for (raises what the submission's code raised)."""
    op = request.get("op")
    if op == "run":
        return run(str(request["script"]), [str(a) for a in request["argv"]])
    if op == "import":
        return importlib.import_module(str(request["module"]))
    target = objects.get(request.get("h"))
    if op == "getattr":
        name = str(request["name"])
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(target, name)
    if op == "getitem":
        return target[request["key"]]
    if op == "keys":
        return target.keys()
    if op == "len":
        return len(target)
    if op == "deepcopy":
        return copy.deepcopy(target)
    if op == "call":
        return target(*request["args"], **request["kwargs"])
    raise wire.ProtocolError(f"no request {op!r}")


def serve(requests, replies):
    objects = Objects()
    while True:
        try:
            header, blobs = wire.receive(requests)
        except EOFError:
            return
        generators = []

        def local(tree):
            value = wire.decode(tree, blobs, handle=objects.get)
            return value

        try:
            request = dict(header)
            for key in ("key",):
                if key in request:
                    request[key] = local(request[key])
            if "args" in request:
                request["args"] = local(request["args"])
                request["kwargs"] = local(request["kwargs"])
                generators = [a for a in request["args"] if type(a).__name__ == "Generator"]
            value = answer(request, objects)
            out = []
            reply = {"ok": wire.encode(value, out, objects.handle)}
            reply["generators"] = wire.encode([g.bit_generator.state for g in generators], out)
        except BaseException as error:  # the submission's code may raise anything, exit included
            out = []
            reply = {"error": {"type": type(error).__name__[:60], "message": str(error)[:MESSAGE]}}
        wire.send(replies, reply, out)


def main(request_fd, reply_fd):
    import gymnasium  # noqa: F401 (loaded while the checks' process loads the tests)
    import torch  # noqa: F401
    import tqdm  # noqa: F401

    requests = os.fdopen(request_fd, "rb")
    replies = os.fdopen(reply_fd, "wb")
    sys.stdin = open(os.devnull)
    serve(requests, replies)
