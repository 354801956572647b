"""The checks' side of a submission's process: its objects as stand-ins, its runs as data.

The checks (the project's own tests, unchanged, and checks.py) run in a process of the grader's;
the submission runs in another (jail.py, runner.py). This module joins them. `submission()` is
that process, started on first use. A `Remote` stands for an object that stays there (a
ReplayBuffer, a SumTree): an attribute, a call, an index, len() or a deep copy of it is a
request, and what comes back is data (wire.py), so a test written for an object in its own
process runs unchanged. Modules come back rebuilt as the reference's own classes, with the
submission's numbers. `run_stepwise` stands in for tests/stepper.py's: the script runs there,
its state before every step is read from here, and its files are copied here.

A request that gets no answer in time, or a process that ends, fails every later request with
the same reason: a part that hangs is stopped once.
"""

import ast
import atexit
import json
import os
import queue
import threading
from pathlib import Path

import numpy as np

try:  # in the checks' folder, beside the tests
    import jail
    import wire
except ImportError:  # in the package (its constants, read by the tests)
    from coursework import jail, wire

ROOT = Path(os.environ.get("COURSEWORK_CHECKS", Path(__file__).resolve().parent.parent))
CALL_TIMEOUT = 60  # seconds for one request; a run of the script gets RUN_TIMEOUT
RUN_TIMEOUT = 120
ERRORS = {
    cls.__name__: cls
    for cls in (ValueError, TypeError, IndexError, KeyError, AttributeError, RuntimeError)
    + (ZeroDivisionError, NotImplementedError, OverflowError, LookupError, FloatingPointError)
}


class Gone(Exception):
    """The submission's process does not answer any more (the message says why)."""


class RemoteError(Exception):
    """An error of a type the checks do not expect, raised by the submission's code."""


def grading():
    return json.loads((ROOT / "grading.json").read_text(encoding="utf-8"))


# ----------------------------------------------------------------- the reference's networks


def reference_classes(path):
    """The reference script's Actor and QNetwork (their forward is all a rebuilt module runs)."""
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    keep = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name in ("Actor", "QNetwork")]
    namespace = {"torch": torch, "nn": nn, "F": F, "np": np}
    exec(compile(ast.Module(keep, []), str(path), "exec"), namespace)  # the grader's own file
    return {name: namespace[name] for name in ("Actor", "QNetwork")}


# ----------------------------------------------------------------- the process


class Submission:
    def __init__(self, config):
        self.config = config
        self.jail = None
        self.gone = None
        self.replies = queue.Queue()
        self.runs = {}
        self.classes = None

    def start(self):
        files = {}
        for name, entry in self.config["box"].items():
            data = (ROOT / entry["path"]).read_bytes()
            files[name] = (data, entry.get("mtime", 0))
        self.jail = jail.Jail(
            hidden=self.config["hidden"],
            uid=self.config.get("uid"),
            scratch=self.config.get("scratch"),
            cpu_seconds=self.config.get("cpu_seconds", jail.CPU_SECONDS),
        )
        atexit.register(self.jail.stop)
        self.jail.start(files)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        while True:
            try:
                self.replies.put(wire.receive(self.jail.replies))
            except (EOFError, OSError, ValueError) as error:
                self.replies.put(error)
                return
            except wire.ProtocolError as error:
                self.replies.put(error)
                return

    def fail(self, reason):
        self.gone = reason
        self.jail.stop()
        raise Gone(reason)

    def ask(self, header, blobs=(), timeout=CALL_TIMEOUT, generators=()):
        if self.gone:
            raise Gone(self.gone)
        if self.jail is None:
            self.start()
        what = header.get("op")
        try:
            wire.send(self.jail.requests, header, list(blobs))
            reply = self.replies.get(timeout=timeout)
        except queue.Empty:
            self.fail(
                f"the submission's code gave no answer within {timeout} s ({what}): "
                "an endless loop?"
            )
        except OSError:
            reply = EOFError()
        if isinstance(reply, wire.ProtocolError):
            self.fail(f"the submission's process sent something that is not data: {reply}")
        if isinstance(reply, BaseException):
            self.jail.process.wait()
            status = self.jail.status()
            if status == "signal SIGXCPU":
                status += f": its {self.jail.cpu_seconds} s of CPU time ran out, an endless loop?"
            self.fail(f"the submission's process ended ({status}) during {what}")
        header, blobs = reply
        if "error" in header:
            error = header["error"]
            kind, message = str(error.get("type", "")), str(error.get("message", ""))
            raise ERRORS.get(kind, RemoteError)(message if kind in ERRORS else f"{kind}: {message}")
        try:
            value = wire.decode(header["ok"], blobs, self.handle, self.module_class)
            states = wire.decode(header.get("generators", {"L": []}), blobs)
            for generator, state in zip(generators, states):
                generator.bit_generator.state = state
        except (wire.ProtocolError, KeyError, TypeError, ValueError) as error:
            self.fail(f"the submission's process sent something that is not data: {error}")
        return value

    def handle(self, number):
        return Remote(self, number)

    def module_class(self, name):
        import torch

        if self.classes is None:
            self.classes = reference_classes(ROOT / self.config["solution"])
        if name in self.classes:
            return self.classes[name]
        cls = getattr(torch.nn, name, None)
        if isinstance(cls, type) and issubclass(cls, torch.nn.Module):
            return cls
        raise wire.ProtocolError(f"a module of class {name!r}")

    def encode(self, value, blobs):
        def handle(v):
            if isinstance(v, Remote):
                return object.__getattribute__(v, "_number")
            raise wire.ProtocolError(f"cannot send a {type(v).__name__}")

        return wire.encode(value, blobs, handle)

    def call(self, number, args, kwargs):
        blobs = []
        header = {"op": "call", "h": number, "args": self.encode(list(args), blobs)}
        header["kwargs"] = self.encode(dict(kwargs), blobs)
        generators = [a for a in args if isinstance(a, np.random.Generator)]
        return self.ask(header, blobs, generators=generators)

    def module(self, name):
        return self.ask({"op": "import", "module": name})

    def run(self, script, argv):
        """A run of script with argv (once per argv): its records, files and error, as data."""
        key = tuple(argv)
        if key not in self.runs:
            self.runs[key] = self.ask(
                {"op": "run", "script": script, "argv": list(argv)}, timeout=RUN_TIMEOUT
            )
        return self.runs[key]


_submission = None


def submission():
    global _submission
    if _submission is None:
        _submission = Submission(grading())
    return _submission


class Remote:
    """Stands for an object in the submission's process."""

    __slots__ = ("_submission", "_number")

    def __init__(self, submission, number):
        object.__setattr__(self, "_submission", submission)
        object.__setattr__(self, "_number", number)

    def _ask(self, op, **fields):
        return self._submission.ask({"op": op, "h": self._number, **fields})

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return self._ask("getattr", name=name)

    def __call__(self, *args, **kwargs):
        return self._submission.call(self._number, args, kwargs)

    def __getitem__(self, key):
        blobs = []
        return self._submission.ask(
            {"op": "getitem", "h": self._number, "key": self._submission.encode(key, blobs)}, blobs
        )

    def __len__(self):
        return self._ask("len")

    def __deepcopy__(self, memo):
        return self._ask("deepcopy")

    def __repr__(self):
        return f"<the submission's object {self._number}>"


def proxy_module(name):
    """A module's __getattr__ that reads the submission's module of that name."""

    def getattr_(attribute):
        if attribute.startswith("__"):
            raise AttributeError(attribute)
        return getattr(submission().module(name), attribute)

    return getattr_


# ----------------------------------------------------------------- tests/stepper.py's run


class Snapshot:
    """The loop's state before one step, read a name at a time (and kept) from the submission."""

    def __init__(self, remote):
        self.remote, self.cache = remote, {}

    def __getitem__(self, name):
        if name not in self.cache:
            self.cache[name] = self.remote[name]
        return self.cache[name]

    def __contains__(self, name):
        return name in self.cache or name in self.remote.keys()


def run_stepwise(script_path, argv, cwd):
    """tests/stepper.py's run_stepwise, with the script run in the submission's process: the
    snapshots before every step, read from there, and the folder cwd/run its files are copied to."""
    record = submission().run(Path(script_path).name, argv)
    if record["error"] is not None:
        error = record["error"]
        raise RuntimeError(f"the run stopped: {error['type']}: {error['message']}")
    folder = Path(cwd) / "run"
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in record["files"].items():
        if name in ("config.json", "progress.csv", "eval.csv", "replay_counts.csv"):
            (folder / name).write_text(str(text), encoding="utf-8")
    return [Snapshot(remote) for remote in record["snapshots"]], folder


if (ROOT / "grading.json").is_file():  # in the checks' process: start it while the tests load
    submission().start()
