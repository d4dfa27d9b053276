"""What the Python tests share: the paths ctest hands over (tests/CMakeLists.txt), the package from the build
tree, and the command line's own runs to compare with."""
import csv
import os
import subprocess
import sys

import pytest

SOURCE_DIR = os.environ.get("STAGGER_SOURCE_DIR", os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))
BIN_DIR = os.environ.get("STAGGER_BIN_DIR", os.path.join(SOURCE_DIR, "build", "bin"))
PYTHON_DIR = os.environ.get("STAGGER_PYTHON_DIR", os.path.join(SOURCE_DIR, "build", "python"))
if PYTHON_DIR not in sys.path:
    sys.path.insert(0, PYTHON_DIR)


def scene(name):
    return os.path.join(SOURCE_DIR, "scenes", name)


def coordinator(*args, check=True):
    """Runs build/bin/coordinator with args; returns the CompletedProcess (stderr as text)."""
    done = subprocess.run([os.path.join(BIN_DIR, "coordinator"), *map(str, args)], capture_output=True, text=True,
                          timeout=120)
    if check and done.returncode != 0:
        raise AssertionError("coordinator %s: exit %d\n%s" % (" ".join(map(str, args)), done.returncode, done.stderr))
    return done


def read_csv(path):
    """A CSV as (header, rows of text cells): the reference side reads the files with its own parser."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        return header, list(reader)


@pytest.fixture(scope="session")
def stagger():
    import stagger as module
    return module
