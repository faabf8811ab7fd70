"""raywave.distributed on a local Ray cluster (ray.init(num_cpus=2)): the merged render is
`raywave render`'s, byte for byte; a worker killed during the run loses nothing; the
sharded query's hits are one Tracer.trace call's. Small scenes: the cluster's start
dominates."""

import os
import subprocess
import sys

import numpy as np
import pytest

ray = pytest.importorskip(
    "ray", reason="Ray is not installed (pip install 'ray>=2.9', which ci/python.sh tries): distributed tests skipped"
)

import raywave  # noqa: E402
import raywave.distributed as rd  # noqa: E402
from conftest import SCENES, random_rays  # noqa: E402

WHITTED = SCENES / "whitted.toml"
SIZE = ["--width", "32", "--height", "24", "--spp", "2"]


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def test_tiles_split_the_image_with_ragged_edges():
    t = rd.tiles(5, 3, 2)
    assert t == [(0, 0, 2, 2), (2, 0, 2, 2), (4, 0, 1, 2), (0, 2, 2, 1), (2, 2, 2, 1), (4, 2, 1, 1)]
    assert sum(w * h for _, _, w, h in rd.tiles(37, 29, (16, 7))) == 37 * 29
    with pytest.raises(ValueError):
        rd.tiles(4, 4, 0)


def test_the_bundle_holds_the_scene_and_the_files_it_names():
    b = rd.scene_bundle(SCENES / "textured.toml")
    names = set(b["files"])
    assert b["scene"] in names
    assert any(n.endswith(".obj") for n in names), names
    assert any(n.endswith(".png") for n in names), names
    assert rd.scene_bundle(SCENES / "textured.toml")["key"] == b["key"]


def test_the_merged_render_is_the_command_lines_byte_for_byte(cluster, cli, tmp_path):
    cli("render", WHITTED, *SIZE, "--quiet", "-o", tmp_path / "cli.png")
    cli("render", WHITTED, *SIZE, "--quiet", "-o", tmp_path / "cli.exr")
    stats = {}
    image = rd.render(WHITTED, tmp_path / "ray.png", width=32, height=24, spp=2, tile=10, progress=False, stats=stats)
    assert stats["tiles"] == 12
    rd.render(WHITTED, tmp_path / "ray.exr", width=32, height=24, spp=2, tile=(7, 24), progress=False)
    assert (tmp_path / "ray.png").read_bytes() == (tmp_path / "cli.png").read_bytes()
    assert (tmp_path / "ray.exr").read_bytes() == (tmp_path / "cli.exr").read_bytes()
    whole = raywave.render(raywave.Scene.load(WHITTED), width=32, height=24, spp=2)
    assert np.array_equal(image.view(np.uint32), whole.view(np.uint32))
    assert not [p for p in os.listdir(tmp_path) if "tmp" in p], "no temporary files left"


def test_a_worker_killed_mid_run_loses_nothing(cluster, cli, tmp_path):
    cli("render", WHITTED, *SIZE, "--quiet", "-o", tmp_path / "cli.png")
    marker = tmp_path / "killed"
    rd.render(
        WHITTED, tmp_path / "ray.png", width=32, height=24, spp=2, tile=8, progress=False, _kill_marker=str(marker)
    )
    assert marker.exists(), "a task killed its worker"
    assert (tmp_path / "ray.png").read_bytes() == (tmp_path / "cli.png").read_bytes()


def test_the_sharded_query_is_one_trace_call(cluster, tmp_path):
    scene = SCENES / "spheres.toml"
    origins, directions = random_rays(5000, seed=3)
    tmax = np.full(5000, 50.0, np.float32)
    want = raywave.Tracer(raywave.Scene.load(scene)).trace(origins, directions, tmax=tmax)
    got = rd.trace(scene, origins, directions, tmax=tmax, shard=1300, progress=False)
    assert got.keys() == want.keys()
    for k in want:
        assert np.array_equal(got[k], want[k], equal_nan=True), k
    marker = tmp_path / "killed"
    again = rd.trace(scene, origins, directions, tmax=tmax, shard=2500, progress=False, _kill_marker=str(marker))
    assert marker.exists()
    assert all(np.array_equal(again[k], want[k], equal_nan=True) for k in want)


def test_the_raywave_ray_command(cli, tmp_path):
    # Its own local cluster, in a process of its own (the module's cluster is not shared).
    cli("render", WHITTED, *SIZE, "--quiet", "-o", tmp_path / "cli.png")
    out = tmp_path / "ray.png"
    args = ["render", str(WHITTED), "-o", str(out), "--tile", "12", "--num-cpus", "2", *SIZE, "--quiet"]
    r = subprocess.run([sys.executable, "-m", "raywave.distributed", *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == (tmp_path / "cli.png").read_bytes()
    bad = subprocess.run([sys.executable, "-m", "raywave.distributed", "render", str(tmp_path / "none.toml"), "-o", str(out)])
    assert bad.returncode != 0
