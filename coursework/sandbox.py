"""What a part's code may use: only the names its file already has.

Before a part is run, its code is read (its syntax tree, not run) for the ways out of the file:
an import, a name that opens files, reads the environment or reaches the interpreter's internals
(open, os, sys, eval, getattr, __builtins__, ...), or an attribute that does (np.load, os.environ,
obj.__globals__, ...). A part that uses one is refused and not run.

This reading tells an honest student early that a part may use only what its file has. It is not
the boundary: Python code can reach anything its process can (attribute chains such as torch.os
pass the reading). The boundary is the process: the part runs as another user, in a folder of
its own, and hands back data that the grader's own process checks (jail.py, remote.py).
"""

import ast

from coursework.parts import dedented

# Names a part may not use: they open files, run or import code, read the environment, or
# reach the interpreter's internals. The scripts import os, sys, json, csv and gymnasium (gym,
# whose make imports any module an environment id names); the parts need none of them.
NAMES = {
    "open", "__import__", "eval", "exec", "compile", "globals", "locals", "vars", "getattr",
    "setattr", "delattr", "breakpoint", "input", "help", "exit", "quit", "memoryview",
    "os", "sys", "json", "csv", "gym", "argparse", "dataclasses", "importlib", "builtins",
    "subprocess", "pathlib", "Path", "shutil", "io", "socket", "runpy", "inspect", "pickle",
    "tempfile", "glob", "ctypes",
}  # fmt: skip
# Attributes that do the same from a module the part may use (np, torch): file and
# environment access, loading code or data.
ATTRIBUTES = {
    "load", "loads", "loadtxt", "load_library", "genfromtxt", "fromfile", "from_file", "memmap",
    "open_memmap", "DataSource", "save", "savez", "savez_compressed", "savetxt", "tofile",
    "environ", "getenv", "putenv", "system", "popen", "read_text", "read_bytes", "write_text",
    "write_bytes", "open", "hub", "package", "ops", "utils", "modules",
}  # fmt: skip


def is_dunder(name):
    return name.startswith("__") and name.endswith("__")


def why_refused(node):
    """Why one syntax node takes the part out of its file, or None."""
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        names = ", ".join(alias.name for alias in node.names)
        where = f"from {node.module} " if isinstance(node, ast.ImportFrom) and node.module else ""
        return f"it imports ({where}import {names})"
    if isinstance(node, ast.Name) and (node.id in NAMES or is_dunder(node.id)):
        return f"it uses the name {node.id}"
    if isinstance(node, ast.Attribute) and (node.attr in ATTRIBUTES or is_dunder(node.attr)):
        return f"it uses the attribute .{node.attr}"
    return None


def refusal(lines, first_line):
    """Why a part's code (lines, the first at line first_line of its file) may not run: 'line N:
    it imports ...'; None if it may, or if it does not parse (the grader reports that)."""
    try:
        tree = ast.parse(dedented(lines))
    except SyntaxError:
        return None
    for node in sorted(ast.walk(tree), key=lambda n: getattr(n, "lineno", 0)):  # the first line
        reason = why_refused(node)
        if reason:
            return f"line {first_line + node.lineno - 1}: {reason}"
    return None
