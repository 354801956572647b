"""Which code ran, and on what: the record shared by the sweep, the equivalence check and the
benchmarks.

- `git`: git in the repository, retried while another process holds one of its locks; no git
  on PATH is one line (GitMissing), never a traceback.
- `project_files`: a script and the repository modules it imports, followed through theirs.
- `script_version`: the commit, each such file's blob and which have uncommitted changes.
- `machine`: python's and the packages' versions, and the CPU model.
- `script_args`: a script's `Args`, read from its source: the one way the tools learn a
  script's flags and defaults, without importing the script.
"""

import ast
import importlib.metadata
import platform
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the repository: the scripts live here
SCRIPTS = ["ddpg_uniform", "ddpg_per_proportional", "ddpg_per_rank"]
PACKAGES = ["torch", "numpy", "numba", "gymnasium", "mujoco"]  # their versions are recorded


class GitMissing(Exception):
    """git cannot be run: the message says why."""


def git(cwd, *args, text_input=None):
    """git in cwd, retried while another process holds one of git's locks (the index, a ref,
    HEAD: others commit here too, and a Slurm array commits from many nodes at once). Raises
    GitMissing where git cannot be started."""
    for attempt in range(10):
        try:
            proc = subprocess.run(
                ["git", "-C", str(cwd), *args], input=text_input, capture_output=True, text=True
            )
        except OSError as error:
            raise GitMissing(f"cannot run git: {error.strerror or error}") from None
        if proc.returncode == 0 or ".lock" not in proc.stderr:
            break
        time.sleep(0.5 * (attempt + 1))
    return proc


def git_output(*args, root=None):
    """The output of a git command in the repository, or None if it failed."""
    proc = git(root or ROOT, *args)
    return proc.stdout.strip() if proc.returncode == 0 else None


def blob_of(text):
    """The git blob hash of a text (what `git hash-object` gives for a file holding it)."""
    proc = git(ROOT, "hash-object", "--stdin", text_input=text)
    return proc.stdout.strip()


def imported_modules(source):
    """The top-level modules a Python source imports (absolute imports only)."""
    modules = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            modules += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            modules.append(node.module)
    return modules


def project_files(script, root=None):
    """The repository's files that a run of the script reads: the script and every module of
    the repository it imports, and theirs in turn (sumtree.py for the PER scripts)."""
    root = root or ROOT
    files, todo = set(), [f"{script}.py"]
    while todo:
        name = todo.pop()
        if name in files:
            continue
        files.add(name)
        modules = imported_modules((root / name).read_text())
        todo += [f"{m}.py" for m in modules if (root / f"{m}.py").is_file()]
    return sorted(files)


def cpu_model():
    """This machine's CPU model, as /proc/cpuinfo names it where there is one."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        return next(
            line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")
        )
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def machine():
    """The versions of python and the packages a run uses, and the CPU model: a run reproduces
    on the same machine with the same versions only (another CPU rounds differently)."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {"versions": versions, "cpu": cpu_model()}


def script_version(script, root=None):
    """Which text of the script and of the files it imports a run about to start reads: the
    commit, each file's blob hash, the files whose blob differs from the commit's (uncommitted
    changes, or not committed), and the machine."""
    root = root or ROOT
    files = project_files(script, root)
    blobs = {name: git_output("hash-object", name, root=root) for name in files}
    committed = {name: git_output("rev-parse", f"HEAD:./{name}", root=root) for name in files}
    changed = [name for name in files if blobs[name] is None or blobs[name] != committed[name]]
    return {
        "git_commit": git_output("rev-parse", "HEAD", root=root),
        "script_blob": blobs[f"{script}.py"],
        "script_dirty": f"{script}.py" in changed,
        "files": blobs,
        "dirty": changed,
    } | machine()


def record(scripts, root=None):
    """One line of provenance for a measurement of these scripts: the commit, the blob of each
    file they read and which have uncommitted changes, the machine."""
    versions = [script_version(script, root) for script in scripts]
    files = {name: blob for version in versions for name, blob in version["files"].items()}
    dirty = sorted({name for version in versions for name in version["dirty"]})
    keep = {"git_commit": versions[0]["git_commit"], "files": files, "dirty": dirty}
    return keep | machine()


def field_default(value):
    """The default of one field of Args: `arg(default, help)`, `field(default=...)` or a plain
    value."""
    if isinstance(value, ast.Call):
        keywords = {k.arg: k.value for k in value.keywords}
        value = keywords.get("default", value.args[0] if value.args else None)
    return ast.literal_eval(value)


def script_args(script, root=None):
    """{flag name: (type name, default)} of a script's `Args` dataclass, read from its source:
    the tools never import a training script."""
    tree = ast.parse(((root or ROOT) / f"{script}.py").read_text())
    args = next(
        node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == "Args"
    )
    return {
        node.target.id: (ast.unparse(node.annotation), field_default(node.value))
        for node in args.body
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
    }
