"""Put the repository root (for `import sumtree` and the scripts) and this folder (for the
shared test helpers) on sys.path, so the tests run from any directory."""

import pathlib
import sys

TESTS = pathlib.Path(__file__).resolve().parent
for path in (str(TESTS.parent), str(TESTS)):
    if path not in sys.path:
        sys.path.insert(0, path)
