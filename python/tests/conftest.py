"""Shared fixtures: the repository, the `conbal` binary (built if missing), a small scenario."""

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def cli() -> Path:
    """The command-line binary of this repository (CONBAL_BIN, else target/release/conbal)."""
    env = os.environ.get("CONBAL_BIN")
    if env:
        return Path(env)
    exe = REPO / "target" / "release" / "conbal"
    if not exe.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "conbal"], cwd=REPO, check=True)
    return exe


@pytest.fixture(scope="session")
def tiny(repo) -> Path:
    """A 120-sphere 2D scenario: compaction, isotropic stage, shear to 0.3 % (about a second)."""
    return repo / "crates" / "conbal" / "tests" / "tiny.toml"
