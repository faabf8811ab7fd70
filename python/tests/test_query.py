"""Tracer.trace / occluded / spawn equal `raywave query` bit for bit on the same rays."""

import threading
import time

import numpy as np
import pytest

import raywave
from conftest import SCENES, random_rays

SCENE_FILES = ["default.toml", "spheres.toml", "mesh.toml", "shapes.toml"]


def write_rays(path, origins, directions, tmin, tmax):
    rays = np.zeros((len(origins), 8), np.float32)
    rays[:, 0:3], rays[:, 3:6], rays[:, 6], rays[:, 7] = origins, directions, tmin, tmax
    path.write_bytes(b"RWRAYS01" + rays.astype("<f4").tobytes())


def read_hits(path):
    data = path.read_bytes()
    assert data[:8] == b"RWHITS02"
    rec = np.frombuffer(data[8:], dtype=np.dtype([("t", "<f4"), ("object", "<u4"), ("prim", "<u4"),
                                                  ("point", "<f4", 3), ("normal", "<f4", 3), ("error", "<f4", 3)]))
    return rec


def read_rays(path):
    data = path.read_bytes()
    assert data[:8] == b"RWRAYS01"
    return np.frombuffer(data[8:], dtype="<f4").reshape(-1, 8)


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


def query_rays(n=3000, seed=1):
    origins, directions = random_rays(n, seed)
    rng = np.random.default_rng(seed + 100)
    tmin = np.where(rng.random(n) < 0.2, rng.uniform(0, 0.5, n), 0).astype(np.float32)
    tmax = np.where(rng.random(n) < 0.2, rng.uniform(0.2, 1.5, n), np.inf).astype(np.float32)
    return origins, directions, tmin, tmax


@pytest.mark.parametrize("name", SCENE_FILES)
def test_trace_equals_cli_bit_for_bit(name, cli, tmp_path):
    scene_path = SCENES / name
    origins, directions, tmin, tmax = query_rays()
    write_rays(tmp_path / "rays.bin", origins, directions, tmin, tmax)
    cli("query", scene_path, "--rays", tmp_path / "rays.bin", "--out", tmp_path / "hits.bin")
    want = read_hits(tmp_path / "hits.bin")

    hits = raywave.Tracer(raywave.Scene.load(scene_path)).trace(origins, directions, tmin, tmax)
    hit = want["object"] != 0xFFFFFFFF
    assert 0.2 < hit.mean() < 0.98, "the rays should both hit and miss"
    np.testing.assert_array_equal(hits["object"], np.where(hit, want["object"].astype(np.int64), -1))
    np.testing.assert_array_equal(hits["prim"][hit], want["prim"][hit].astype(np.int64))
    np.testing.assert_array_equal(bits(hits["t"][hit]), bits(want["t"][hit]))
    for key in ("point", "normal", "error"):
        np.testing.assert_array_equal(bits(hits[key][hit]), bits(want[key][hit]), err_msg=key)
    # Misses: t inf, object and prim -1, NaN in the rest.
    assert np.all(np.isinf(hits["t"][~hit])) and np.all(hits["prim"][~hit] == -1)
    assert np.all(np.isnan(hits["point"][~hit])) and np.all(np.isnan(hits["normal"][~hit]))


@pytest.mark.parametrize("name", ["default.toml", "shapes.toml"])
def test_occluded_equals_cli(name, cli, tmp_path):
    scene_path = SCENES / name
    origins, directions, tmin, tmax = query_rays(seed=2)
    write_rays(tmp_path / "rays.bin", origins, directions, tmin, tmax)
    cli("query", scene_path, "--rays", tmp_path / "rays.bin", "--out", tmp_path / "any.csv", "--any")
    want = np.array([line == "1" for line in (tmp_path / "any.csv").read_text().split()])
    tracer = raywave.Tracer(raywave.Scene.load(scene_path))
    blocked = tracer.occluded(origins, directions, tmin, tmax)
    assert blocked.dtype == np.bool_ and blocked.shape == (len(origins),)
    np.testing.assert_array_equal(blocked, want)
    # Any hit agrees with closest hit.
    np.testing.assert_array_equal(blocked, tracer.trace(origins, directions, tmin, tmax)["object"] >= 0)


@pytest.mark.parametrize("ray_origin", ["error-bounds", "epsilon=0.001"])
def test_spawn_equals_cli(ray_origin, cli, tmp_path):
    scene_path = SCENES / "default.toml"
    origins, directions = random_rays(2000, seed=3)
    n = len(origins)
    rng = np.random.default_rng(4)
    targets = rng.normal(size=(n, 3)).astype(np.float32)
    points = rng.random(n) < 0.5
    lines = [f"{x:.9e},{y:.9e},{z:.9e},{1 if p else 0}" for (x, y, z), p in zip(targets, points)]
    (tmp_path / "to.csv").write_text("\n".join(lines) + "\n")
    write_rays(tmp_path / "rays.bin", origins, directions, 0, np.inf)
    cli("query", scene_path, "--rays", tmp_path / "rays.bin", "--out", tmp_path / "hits.bin",
        "--spawn", tmp_path / "to.csv", "--spawned", tmp_path / "spawned.bin", "--ray-origin", ray_origin)
    want = read_rays(tmp_path / "spawned.bin")

    tracer = raywave.Tracer(raywave.Scene.load(scene_path), ray_origin=ray_origin)
    hits = tracer.trace(origins, directions)
    # The CSV's targets as the CLI parsed them: float32 from 9-digit decimals, exactly.
    to = np.array([[float(v) for v in line.split(",")[:3]] for line in lines], np.float32)
    by_dir = tracer.spawn(hits, directions=to)
    by_point = tracer.spawn(hits, points=to)
    got = {k: np.where(points[:, None] if by_dir[k].ndim == 2 else points, by_point[k], by_dir[k])
           for k in by_dir}
    np.testing.assert_array_equal(bits(got["origins"]), bits(want[:, 0:3]))
    np.testing.assert_array_equal(bits(got["directions"]), bits(want[:, 3:6]))
    np.testing.assert_array_equal(bits(got["tmin"]), bits(want[:, 6]))
    np.testing.assert_array_equal(bits(got["tmax"]), bits(want[:, 7]))
    # The spawned rays leave their surfaces: traced, they never re-hit it at t ~ 0.
    again = tracer.trace(got["origins"], got["directions"], got["tmin"], got["tmax"])
    hit = hits["object"] >= 0
    assert not np.any((again["object"] == hits["object"]) & (again["t"] < 1e-4) & hit)


def test_scenes_from_arrays_equal_their_toml(tmp_path):
    """A scene built from arrays traces as the same scene written as TOML."""
    rng = np.random.default_rng(5)
    centers = rng.uniform(-2, 2, (4, 3)).astype(np.float32)
    radii = rng.uniform(0.2, 0.8, 4).astype(np.float32)
    verts = np.array([[-3, 0, -3], [3, 0, -3], [0, 2, 2], [0, -1, 0]], np.float32)
    idx = np.array([[0, 1, 2], [0, 3, 1]], np.int64)
    scene = raywave.Scene.from_spheres(centers, radii)
    scene.add_planes(np.array([[0, -2, 0]], np.float32), np.array([[0, 1, 0]], np.float32))
    scene.add_mesh(verts, idx)
    assert scene.object_count == 6 and scene.triangle_count == 2
    toml = ['[camera]\neye = [0, 0, 8]\nlook_at = [0, 0, 0]\nfov = 40\n',
            '[[material]]\nname = "m"\nalbedo = [0.8, 0.8, 0.8]\n']
    for c, r in zip(centers, radii):
        toml.append(f'[[sphere]]\ncenter = [{c[0]:.9e}, {c[1]:.9e}, {c[2]:.9e}]\nradius = {r:.9e}\nmaterial = "m"\n')
    toml.append('[[plane]]\npoint = [0, -2, 0]\nnormal = [0, 1, 0]\nmaterial = "m"\n')
    toml.append('[[triangles]]\nvertices = [[-3, 0, -3], [3, 0, -3], [0, 2, 2], [0, -1, 0]]\n'
                'indices = [[0, 1, 2], [0, 3, 1]]\nmaterial = "m"\n')
    (tmp_path / "s.toml").write_text("\n".join(toml))
    origins, directions = random_rays(3000, seed=6, center=(0, 0, 0))
    a = raywave.Tracer(scene).trace(origins, directions)
    b = raywave.Tracer(raywave.Scene.load(tmp_path / "s.toml")).trace(origins, directions)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_limits_scalars_arrays_and_empty():
    tracer = raywave.Tracer(raywave.Scene.from_spheres(np.zeros((1, 3), np.float32), np.ones(1, np.float32)))
    o = np.array([[0, 0, 5], [0, 0, 5], [0, 0, 5]], np.float32)
    d = np.array([[0, 0, -1], [0, 0, -1], [0, 1, 0]], np.float32)
    hits = tracer.trace(o, d)
    np.testing.assert_array_equal(hits["t"], [4, 4, np.inf])
    np.testing.assert_array_equal(hits["object"], [0, 0, -1])
    np.testing.assert_allclose(hits["normal"][:2], [[0, 0, 1], [0, 0, 1]])
    # tmax short of the sphere, tmin past its front: per ray, or one for all.
    hits = tracer.trace(o, d, tmin=np.array([0, 4.5, 0], np.float32), tmax=np.array([3, 10, 10], np.float32))
    np.testing.assert_array_equal(hits["t"], [np.inf, 6, np.inf])
    np.testing.assert_array_equal(tracer.occluded(o, d, tmax=3.5), [False, False, False])
    np.testing.assert_array_equal(tracer.occluded(o, d, 0, 4.5), [True, True, False])
    empty = tracer.trace(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))
    assert empty["t"].shape == (0,) and empty["point"].shape == (0, 3)
    assert tracer.occluded(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)).shape == (0,)


def test_progress_and_gil_released():
    """Over 2^20 rays: progress is reported per chunk, and other Python threads run
    while the device works."""
    tracer = raywave.Tracer(raywave.Scene.from_spheres(np.zeros((1, 3), np.float32), np.ones(1, np.float32)))
    n = (1 << 20) + 1000
    o = np.zeros((n, 3), np.float32)
    o[:, 2] = 5
    d = np.zeros((n, 3), np.float32)
    d[:, 2] = -1
    calls = []
    ticks = [0]
    done = threading.Event()

    def spin():
        while not done.is_set():
            ticks[0] += 1
            time.sleep(0.001)

    spinner = threading.Thread(target=spin)
    spinner.start()
    start_ticks, start = ticks[0], time.perf_counter()
    try:
        hits = tracer.trace(o, d, progress=lambda done_, total: calls.append((done_, total)))
    finally:
        elapsed = time.perf_counter() - start
        done.set()
        spinner.join()
    assert calls == [(1 << 20, n), (n, n)]
    assert np.all(hits["t"] == 4)
    # The spinner ticks about every millisecond while it holds the GIL for a moment; a
    # trace holding the GIL would leave it a tick or two per chunk (at the callbacks).
    if elapsed > 0.05:
        assert ticks[0] - start_ticks > 10, f"the GIL was held while tracing ({elapsed:.2f} s)"


def test_threads_share_a_tracer():
    tracer = raywave.Tracer(raywave.Scene.load(SCENES / "default.toml"))
    origins, directions = random_rays(20000, seed=7)
    want = tracer.trace(origins, directions)["t"]
    results = [None] * 4

    def work(i):
        results[i] = tracer.trace(origins, directions)["t"]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        np.testing.assert_array_equal(r, want)


def ray_query_device():
    return any(d["usable"] and d["ray_query"] for d in raywave.devices())


@pytest.mark.parametrize("name", SCENE_FILES)
def test_ray_query_backend_agrees_with_compute(name):
    if not ray_query_device():
        pytest.skip("no device with VK_KHR_ray_query (lavapipe has it from Mesa 24.1)")
    scene = raywave.Scene.load(str(SCENES / name))
    origins, directions, tmin, tmax = query_rays(2000, seed=5)
    compute = raywave.Tracer(scene).trace(origins, directions, tmin, tmax)
    rq = raywave.Tracer(scene, backend="ray-query").trace(origins, directions, tmin, tmax)
    both = (compute["object"] >= 0) & (rq["object"] >= 0)
    scale = np.maximum(np.abs(origins).max(axis=1), 1.0)
    apart = np.where(both, np.abs(np.nan_to_num(compute["point"] - rq["point"])).max(axis=1) / scale, 0.0)
    same = (compute["object"] == rq["object"]) & (compute["prim"] == rq["prim"]) & (apart <= 1e-5)
    # Another surface at the same point (a face lying in the ground plane, a shared edge):
    # the two backends' arithmetic may break such ties either way.
    tie = both & (apart <= 1e-6)
    agree = same | tie
    assert agree.mean() >= 0.999, f"{(~agree).sum()} of {len(agree)} hits differ"
    assert (raywave.Tracer(scene, backend="ray-query").occluded(origins, directions, tmin, tmax)
            == raywave.Tracer(scene).occluded(origins, directions, tmin, tmax)).mean() >= 0.999


def test_unknown_backend_is_a_value_error():
    scene = raywave.Scene.load(str(SCENES / "spheres.toml"))
    with pytest.raises(ValueError, match=r"backend: expected compute or ray-query"):
        raywave.Tracer(scene, backend="optix")


@pytest.mark.parametrize("name", SCENE_FILES)
def test_sorted_and_given_orders_give_the_same_arrays(name):
    scene = raywave.Scene.load(str(SCENES / name))
    origins, directions, tmin, tmax = query_rays(20000, seed=9)
    sorted_tracer = raywave.Tracer(scene, reorder=True)
    given_tracer = raywave.Tracer(scene, reorder=False)
    assert sorted_tracer.reorder and not given_tracer.reorder
    a = sorted_tracer.trace(origins, directions, tmin, tmax)
    assert sorted_tracer.last_reordered and sorted_tracer.last_reorder_seconds > 0
    b = given_tracer.trace(origins, directions, tmin, tmax)
    assert not given_tracer.last_reordered and given_tracer.last_reorder_seconds == 0
    for key in ("t", "point", "normal", "error", "uv"):
        np.testing.assert_array_equal(bits(a[key]), bits(b[key]), err_msg=key)
    for key in ("object", "prim"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_array_equal(sorted_tracer.occluded(origins, directions, tmin, tmax),
                                  given_tracer.occluded(origins, directions, tmin, tmax))


def test_reorder_defaults_to_the_devices_choice():
    scene = raywave.Scene.load(str(SCENES / "spheres.toml"))
    tracer = raywave.Tracer(scene)
    cpu = next(d for d in raywave.devices() if d["name"] == tracer.device)["type"] == "CPU"
    assert tracer.reorder == cpu
