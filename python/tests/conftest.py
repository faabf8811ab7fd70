"""Shared fixtures of the raywave Python tests: the repository's paths, the `raywave`
command line (whose answers the package must equal bit for bit), and random rays."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import raywave

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"


def raywave_bin() -> Path:
    """The CLI binary: $RAYWAVE_BIN, else target/debug/raywave (ci/python.sh builds it)."""
    env = os.environ.get("RAYWAVE_BIN")
    if env:
        return Path(env)
    for candidate in (ROOT / "target" / "debug" / "raywave", ROOT / "target" / "release" / "raywave"):
        if candidate.exists():
            return candidate
    found = shutil.which("raywave")
    if found:
        return Path(found)
    pytest.fail("no raywave binary: run `cargo build --bin raywave` or set RAYWAVE_BIN")


@pytest.fixture(scope="session")
def cli():
    """Run `raywave ARGS...`; returns the completed process (check=True)."""
    exe = raywave_bin()

    def run(*args):
        return subprocess.run([str(exe), *map(str, args)], check=True, capture_output=True, text=True)

    return run


def random_rays(n, seed, center=(0.0, 0.8, 0.0), radius=6.0, spread=2.5):
    """Rays from a sphere of `radius` around `center` towards points within `spread` of
    it (most hit something, some miss), float32, with unnormalised directions."""
    rng = np.random.default_rng(seed)
    c = np.asarray(center, np.float64)
    u = rng.normal(size=(n, 3))
    origins = c + radius * u / np.linalg.norm(u, axis=1, keepdims=True)
    targets = c + rng.uniform(-spread, spread, size=(n, 3))
    directions = (targets - origins) * rng.uniform(0.5, 2.0, size=(n, 1))
    return origins.astype(np.float32), directions.astype(np.float32)


@pytest.fixture(scope="session", autouse=True)
def no_validation_errors():
    """With RAYWAVE_VALIDATION=1 (ci/test.sh), any Vulkan validation error fails the run."""
    yield
    assert raywave.validation_error_count() == 0, "the Vulkan validation layer reported errors"
