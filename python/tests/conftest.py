"""Shared fixtures: the repository root and the `pneuhyd` binary built from it (the
CLI the Python package must agree with)."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def cli():
    """Runs `pneuhyd ARGS...` in the repository root; returns the CompletedProcess."""
    exe = pathlib.Path(os.environ.get("PNEUHYD_BIN", ROOT / "target" / "release" / "pneuhyd"))
    if not exe.exists():
        pytest.fail(f"{exe} not found: build it with `cargo build --release` first")

    def run(*args, check=True):
        p = subprocess.run([str(exe), *map(str, args)], cwd=ROOT, capture_output=True, text=True)
        if check and p.returncode != 0:
            raise AssertionError(f"pneuhyd {' '.join(map(str, args))}: exit {p.returncode}\n{p.stderr}")
        return p

    return run
