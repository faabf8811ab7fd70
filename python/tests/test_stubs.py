"""The type stubs (raywave/_raywave.pyi) match the extension module: mypy's stubtest."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mypy", reason="mypy is not installed: the stubs are not checked")


def test_stubs_match_the_extension():
    run = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "raywave", "--ignore-disjoint-bases"],
        cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True,
    )
    assert run.returncode == 0, run.stdout + run.stderr
