"""The teacher's key: the numbers the reference gives for the exercise sheet's measurements.

    python -m coursework key --out coursework/key.md           # all: about 3 minutes here
    python -m coursework key --out /tmp/key.md --quick         # the buffer questions only

Questions 1 and 4 are measured on the reference buffers in this process, by the sheet's own
snippets (BUFFER_SNIPPETS, the same text as in sheet.md). Questions 2, 3, 5 and 6 train the
reference scripts (RUNS: the rank-based script, two one-line variants of it, and uniform DDPG)
for 3000 steps on InvertedPendulum-v5 with seed 1, two at a time in a scratch folder, and read
each run's files with the sheet's summary.py (SUMMARY). The explanations are written in
KEY_TEXT; its placeholders take the measured tables.
"""

import contextlib
import io
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from coursework.grade import STAMP, compiled_sumtree
from coursework.parts import REPO, SUMTREE, BadFile

HERE = Path(__file__).resolve().parent
# The sheet's command ("Running your code"), which every question that trains uses.
RUN_ARGS = ["--env-id", "InvertedPendulum-v5", "--total-timesteps", "3000", "--eval-every", "3000"]
RUN_ARGS += ["--seed", "1"]
# name: (script, the one-line change the question asks the student to make, or None)
RUNS = {
    "rank": ("ddpg_per_rank.py", None),
    "rank, weights / sum": (
        "ddpg_per_rank.py",
        ("weights /= weights.max()", "weights /= weights.sum()"),
    ),
    "rank, new at 1": (
        "ddpg_per_rank.py",
        (
            "self.priorities.update(self.pos, self.max_priority)",
            "self.priorities.update(self.pos, 1.0)",
        ),
    ),
    "uniform": ("ddpg_uniform.py", None),
}


def sheet_block(marker):
    """The code of the first block of sheet.md after the line holding marker (a heredoc's
    python, for the blocks that write a file or feed python)."""
    text = (HERE / "sheet.md").read_text(encoding="utf-8")
    after = text[text.index(marker) :]
    match = re.search(r"```(?:python|bash)\n(.*?)```", after, re.S)
    code = match.group(1)
    if code.startswith("python - <<'EOF'\n"):  # a heredoc: the python between the markers
        code = code.removeprefix("python - <<'EOF'\n").rsplit("EOF", 1)[0]
    if code.startswith("cat > summary.py <<'EOF'\n"):
        code = code.removeprefix("cat > summary.py <<'EOF'\n").rsplit("EOF", 1)[0]
    return code


def run_snippet(code, folder):
    """Run a snippet of the sheet with folder's scripts importable; return what it printed."""
    out = io.StringIO()
    sys.path.insert(0, str(folder))
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(code, "sheet.md", "exec"), {"__name__": "__main__"})
    finally:
        sys.path.remove(str(folder))
        for name in ("ddpg_uniform", "ddpg_per_rank", "ddpg_per_proportional"):
            sys.modules.pop(name, None)
    return out.getvalue().rstrip()


def with_sumtree(folder):
    """folder with the reference sumtree.py (numba's compiled loops from the grader's cache)."""
    text = (REPO / SUMTREE).read_text(encoding="utf-8")
    (folder / SUMTREE).write_text(text, encoding="utf-8")
    os.utime(folder / SUMTREE, (STAMP, STAMP))
    for name, (data, _) in compiled_sumtree(text).items():
        (folder / name).parent.mkdir(exist_ok=True)
        (folder / name).write_bytes(data)


def reference_folder(root):
    for name in ("ddpg_uniform.py", "ddpg_per_rank.py", "ddpg_per_proportional.py"):
        shutil.copy(REPO / name, root / name)
    return with_sumtree(root)


def train(root, name):
    """One run of RUNS in its own folder under root; returns its run folder."""
    script, change = RUNS[name]
    folder = root / re.sub(r"\W+", "-", name)
    folder.mkdir()
    with_sumtree(folder)
    text = (REPO / script).read_text(encoding="utf-8")
    if change:
        if text.count(change[0]) != 1:
            raise BadFile(f"{script}: the line the key changes is gone: {change[0]}")
        text = text.replace(*change)
    (folder / script).write_text(text, encoding="utf-8")
    command = [sys.executable, script, *RUN_ARGS, "--runs-dir", "runs"]
    subprocess.run(command, cwd=folder, check=True, capture_output=True)
    return next((folder / "runs").iterdir())


def summaries(root):
    """{run name: summary.py's output on it}."""
    with ThreadPoolExecutor(2) as pool:
        folders = dict(zip(RUNS, pool.map(lambda name: train(root, name), RUNS)))
    code = sheet_block("Save this as `summary.py`")
    found = {}
    for name, run_dir in folders.items():
        argv, sys.argv = sys.argv, ["summary.py", str(run_dir)]
        try:
            found[name] = run_snippet(code, root)
        finally:
            sys.argv = argv
    return found


def write_key(out, quick=False):
    with tempfile.TemporaryDirectory(prefix="key-") as scratch:
        root = Path(scratch)
        reference_folder(root)
        values = {
            "q1": run_snippet(sheet_block("<!-- question 1 -->"), root),
            "q4": run_snippet(sheet_block("<!-- question 4 -->"), root),
        }
        if not quick:
            runs = summaries(root)
            values |= {f"run_{i}": runs[name] for i, name in enumerate(RUNS)}
    text = (HERE / "key_template.md").read_text(encoding="utf-8")
    for key, value in values.items():
        text = text.replace("{" + key + "}", value)
    # --quick: the training runs' blocks keep their placeholders
    Path(out).write_text(text, encoding="utf-8")
    print(f"wrote {out}")
