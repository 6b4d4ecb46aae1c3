import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("WANDB_MODE", "disabled")


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


def _run_zoo(*args, cwd=None, timeout=300):
    """Run `python -m zoo ARGS` in a fresh process; returns the CompletedProcess."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "zoo", *map(str, args)], cwd=cwd or ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def run_zoo():
    """`run_zoo("fit", "model=ggcnn", ...)` runs the CLI in a fresh process."""
    return _run_zoo
