"""Put the repository root on sys.path so the tests can `import sumtree` from any directory."""
import pathlib
import sys

REPO_ROOT = str(pathlib.Path(__file__).resolve().parent.parent)
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)
