"""Fixtures of the Python package's tests: the feedlin binary these tests compare with (FEEDLIN_BIN, else the workspace's
target/release/feedlin, which `cargo build --release` or the workspace's `cargo test --release` builds) and a runner for it."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def feedlin_bin():
    path = Path(os.environ.get("FEEDLIN_BIN", ROOT / "target" / "release" / "feedlin"))
    assert path.exists(), f"{path} does not exist: build it with `cargo build --release` (or set FEEDLIN_BIN)"
    return path


@pytest.fixture(scope="session")
def cli(feedlin_bin):
    """Runs the binary with these arguments; returns its stdout (fails the test on a non-zero exit)."""

    def run(*args):
        p = subprocess.run([str(feedlin_bin), *map(str, args)], capture_output=True, text=True)
        assert p.returncode == 0, f"feedlin {' '.join(map(str, args))} exited {p.returncode}:\n{p.stderr}"
        return p.stdout

    return run


@pytest.fixture(scope="session")
def cli_eval(cli, tmp_path_factory):
    """`feedlin eval MODEL --at POINT.json` on a point given as a dict; returns the parsed JSON."""
    folder = tmp_path_factory.mktemp("points")
    count = [0]

    def run(model, point):
        count[0] += 1
        path = folder / f"point{count[0]}.json"
        path.write_text(json.dumps(point))
        return json.loads(cli("eval", model, "--at", path))

    return run


def array(value):
    """A JSON value as a float array; JSON's null (what feedlin eval prints for a non-finite number) becomes NaN."""
    if value is None:
        return np.array(np.nan)
    return np.array(value, dtype=float) if not isinstance(value, list) else np.array(
        [array(v) for v in value], dtype=float
    )
