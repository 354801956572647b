"""The memory one grading needs: `python -m coursework grade` on a file of each prioritized
script with every part right, the resident memory of the grader and all its processes summed,
sampled every 0.2 s.

    python -m benchmarks.grader_memory

Every part right: the reference's parts, each with a `pass` added so that it is not the
reference's code (which the grader passes without running it). Prints the provenance, the
command, its exit status, its time and the peak in MiB. Linux only: it reads /proc. The sum counts
memory that processes share once in each, so it errs high.
"""

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from coursework.parts import find_parts, indent_of, read_lines, splice
from plots import provenance

FILES = ["ddpg_per_rank.py", "ddpg_per_proportional.py"]
EVERY = 0.2  # seconds between samples


def children():
    """{parent pid: [child pids]} of every process now running."""
    tree = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            # the command name, in brackets, may hold spaces: the fields start after its ")"
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended between the listing and the read
            continue
        tree.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    return tree


def resident_kib(pid):
    """A process's resident memory (VmRSS) in KiB; 0 once it has ended."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def tree_kib(root):
    """The resident memory of `root` and all its descendants, summed, in KiB."""
    tree, pending, total = children(), [root], 0
    while pending:
        pid = pending.pop()
        total += resident_kib(pid)
        pending += tree.get(pid, [])
    return total


def right_but_not_identical(name, folder):
    """The reference script `name` written into `folder` with a `pass` opening every part."""
    lines = read_lines(provenance.ROOT / name)
    parts = find_parts(lines, name)
    bodies = {}
    for part in parts:
        body = lines[part.start : part.end]
        first = next(line for line in body if line.strip())
        bodies[part.number] = [indent_of(first) + "pass"] + body
    path = Path(folder) / name
    path.write_text("\n".join(splice(lines, parts, bodies)), encoding="utf-8")
    return str(path)


def main():
    scripts = [name.removesuffix(".py") for name in FILES]
    print(f"provenance: {json.dumps(provenance.record(scripts))}")
    print("command: python -m coursework grade " + " ".join(FILES), flush=True)
    with tempfile.TemporaryDirectory() as folder:
        files = [right_but_not_identical(name, folder) for name in FILES]
        command = [sys.executable, "-m", "coursework", "grade", *files]
        start, peak = time.time(), 0
        output = Path(folder) / "grade.txt"
        with output.open("w") as sink:
            grading = subprocess.Popen(command, cwd=provenance.ROOT, stdout=sink)
            while grading.poll() is None:
                peak = max(peak, tree_kib(grading.pid))
                time.sleep(EVERY)
        verdicts = output.read_text()
    print(f"exit status: {grading.returncode}")
    print("parts: " + "; ".join(line for line in verdicts.splitlines() if "parts pass" in line))
    print(f"time: {time.time() - start:.0f} s")
    print(f"peak resident memory, summed over the grader's processes: {peak / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
