"""Check that your parts run: python selfcheck.py [FILE ...]

For each part of the files (by default every file of the assignment in this folder), one line:

    not done       it still raises NotImplementedError
    runs           a short run on a tiny environment went through it without an error
    crashes: ...   the run stopped with an error in it; the line and the error follow
    stopped: ...   a call from it crashed in another part
    not reached    the run stopped before it (the line says where)

A script runs for 48 steps on a tiny environment of episodes of 3 and 5 steps, in a scratch
folder; sumtree.py's loops run on a tree of five priorities. It says whether your code runs, not
whether it is right: nothing is compared with a solution. Numba's compiler is off here, so that
a crash in sumtree.py names its line.
"""

import json
import os
import runpy
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PARTS = None  # {file: [[number, description, stub line], ...]}: make writes them here
HERE = Path(__file__).resolve().parent
TIME_LIMIT = 300  # seconds for one run: more means an endless loop
ENV_ID = "SelfCheckChain-v0"
RUN_ARGS = [
    "--env-id", ENV_ID, "--seed", "1", "--total-timesteps", "48", "--learning-starts", "12",
    "--batch-size", "6", "--buffer-size", "20", "--eval-every", "24", "--eval-episodes", "1",
    "--threads", "1", "--no-capture-video", "--no-save-model",
]  # fmt: skip


# ----------------------------------------------------------------- the run (a child process)


def register_tiny_env():
    """Observations [episode, t]; the even episodes end at t = 3, the odd ones are truncated at
    t = 5; the reward is t plus half the action."""
    import gymnasium as gym

    class Chain(gym.Env):
        def __init__(self, render_mode=None):
            self.observation_space = gym.spaces.Box(0.0, 1e6, shape=(2,), dtype=np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
            self.render_mode, self.episode, self.t = render_mode, -1, 0

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.episode, self.t = self.episode + 1, 0
            return np.array([self.episode, 0], dtype=np.float32), {}

        def step(self, action):
            self.t += 1
            reward = self.t + 0.5 * float(np.clip(np.ravel(action)[0], -1, 1))
            terminated = self.episode % 2 == 0 and self.t == 3
            return np.array([self.episode, self.t], dtype=np.float32), reward, terminated, False, {}

    gym.register(id=ENV_ID, entry_point=Chain, max_episode_steps=5)


def exercise_sumtree():
    import sumtree

    tree = sumtree.SumTree(5)
    tree.update(np.arange(5), np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    tree.find(np.array([0.5, 7.0, 15.0]))
    tree.sample(3, np.random.default_rng(0))


def child(target):
    """Run target (a script, or sumtree.py's loops), recording the lines of this folder's files
    that ran; print them and the error, if any, as JSON on the last line."""
    ran = {}

    def trace(frame, event, arg):
        path = frame.f_code.co_filename
        if Path(path).parent != HERE:
            return None
        lines = ran.setdefault(Path(path).name, set())

        def local(frame, event, arg):
            if event == "line":
                lines.add(frame.f_lineno)
            return local

        lines.add(frame.f_lineno)
        return local

    error = None
    sys.path.insert(0, str(HERE))
    sys.argv = [str(HERE / target), *RUN_ARGS]
    sys.settrace(trace)
    try:
        if target == "sumtree.py":
            exercise_sumtree()
        else:
            register_tiny_env()
            runpy.run_path(str(HERE / target), run_name="__main__")
    except BaseException as exception:  # noqa: BLE001 (the student's code may raise anything)
        error = where(exception)
    finally:
        sys.settrace(None)
    print(json.dumps({"ran": {k: sorted(v) for k, v in ran.items()}, "error": error}))


def where(exception):
    """The innermost line of this folder's files in the exception's traceback, and the error."""
    frames = []
    tb = exception.__traceback__
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).parent == HERE:
            frames.append((Path(tb.tb_frame.f_code.co_filename).name, tb.tb_lineno))
        tb = tb.tb_next
    file, line = frames[-1] if frames else (None, None)
    error = f"{type(exception).__name__}: {exception}"
    return {"file": file, "line": line, "error": error, "callers": frames[:-1]}


# ----------------------------------------------------------------- the report


def parts_of(name, lines):
    """[(number, description, first line, last line, done)] of a file's parts (1-based)."""
    if name == "sumtree.py":
        return sumtree_parts(lines)
    described = {d: (n, stub) for n, d, stub in PARTS[name]}
    found, begin = [], None
    for n, line in enumerate(lines, start=1):
        text = line.strip()
        if text.startswith("# PER-BEGIN: "):
            begin, what = n, text.removeprefix("# PER-BEGIN: ")
        elif text == "# PER-END" and begin and what in described:
            number, stub = described[what]
            done = not any(body.strip() == stub for body in lines[begin : n - 1])
            found.append((number, what, begin + 1, n - 1, done))
    return found


def sumtree_parts(lines):
    import ast

    functions = {f.name: f for f in ast.parse("\n".join(lines)).body if hasattr(f, "name")}
    found = []
    for number, name, stub in PARTS["sumtree.py"]:
        node = functions.get(name)
        if node is None:
            continue
        done = not any(body.strip() == stub for body in lines[node.lineno : node.end_lineno])
        found.append((number, name, node.lineno, node.end_lineno, done))
    return found


def failed(message):
    """A child's result for a run that sent none: nothing ran, and why."""
    return {"ran": {}, "error": {"file": None, "line": None, "error": message}}


def run(target):
    """The child's JSON result for target, run in a scratch folder."""
    command = [sys.executable, str(Path(__file__).resolve()), "--child", target]
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory(prefix="selfcheck-") as scratch:
        try:
            proc = subprocess.run(
                command, cwd=scratch, env=env, capture_output=True, text=True, timeout=TIME_LIMIT
            )
        except subprocess.TimeoutExpired:
            return failed(f"no end within {TIME_LIMIT} s: an endless loop?")
    try:
        return json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return failed((proc.stderr.strip().splitlines() or ["no output"])[-1])


def stopped_at(error, parts_by_file):
    """Where the run stopped, in words: a part's number or a line outside the parts."""
    for name, parts in parts_by_file.items():
        for number, _, first, last, done in parts:
            if error["file"] == name and first <= (error["line"] or 0) <= last:
                return f"{name} part {number}" + ("" if done else ", not done yet")
    if error["file"]:
        return f"{error['file']} line {error['line']}"
    return "before any part"


def verdict(name, part, result, lines, parts_by_file):
    number, _, first, last, done = part
    if not done:
        return "not done"
    error = result["error"]
    if error and error["file"] == name and first <= (error["line"] or 0) <= last:
        code = lines[error["line"] - 1].strip()
        return f"crashes: line {error['line']}: {code}\n        {error['error']}"
    callers = [line for file, line in (error or {}).get("callers", ()) if file == name]
    calling = [line for line in callers if first <= line <= last]
    if calling:
        return (
            f"stopped: the call at line {calling[-1]} crashed in {stopped_at(error, parts_by_file)}"
        )
    ran = [n for n in result["ran"].get(name, ()) if first <= n <= last]
    if any(not lines[n - 1].strip().startswith(("def ", "@")) for n in ran):  # a def is no run
        return "runs"
    if error:
        return f"not reached (the run stopped at {stopped_at(error, parts_by_file)})"
    return "not reached"


def check(name, sources):
    """Print one file's lines; True unless something crashed."""
    parts = parts_of(name, sources[name])
    todo = [part for part in parts if part[4]]
    result = run(name) if todo else {"ran": {}, "error": None}
    parts_by_file = {n: parts_of(n, text) for n, text in sources.items()}
    print(name)
    for part in parts:
        said = verdict(name, part, result, sources[name], parts_by_file)
        print(f"  part {part[0]} {part[1]}: {said}")
    error = result["error"]
    outside = error and stopped_at(error, parts_by_file).startswith(f"{error['file']} line")
    if error and outside:
        code = sources[error["file"]][error["line"] - 1].strip() if error["file"] in sources else ""
        print(
            f"  the run stopped outside the parts, at {error['file']} line {error['line']}: {code}"
        )
        print(f"        {error['error']}")
        print("  (the comment in each stub says what the rest of the file reads from it)")
    return not error or not todo or error["error"].startswith("NotImplementedError")


def main(argv):
    if argv[:1] == ["--child"]:
        return child(argv[1])
    names = [Path(arg).name for arg in argv] or [n for n in PARTS if (HERE / n).exists()]
    for name in names:
        if name not in PARTS or not (HERE / name).exists():
            print(
                f"selfcheck.py: error: {name}: not a file of the assignment in {HERE}",
                file=sys.stderr,
            )
            sys.exit(2)
    sources = {
        n: (HERE / n).read_text(encoding="utf-8").split("\n") for n in PARTS if (HERE / n).exists()
    }
    fine = [check(name, sources) for name in names]
    sys.exit(0 if all(fine) else 1)


if __name__ == "__main__":
    main(sys.argv[1:])
