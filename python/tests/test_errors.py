"""Bad input is a Python exception with a clear message, never a crash."""

import numpy as np
import pytest

import raywave
from conftest import SCENES


@pytest.fixture(scope="module")
def tracer():
    return raywave.Tracer(raywave.Scene.from_spheres(np.zeros((1, 3), np.float32), np.ones(1, np.float32)))


def rays(n=4):
    o = np.zeros((n, 3), np.float32)
    o[:, 2] = 5
    d = np.zeros((n, 3), np.float32)
    d[:, 2] = -1
    return o, d


@pytest.mark.parametrize("method", ["trace", "occluded"])
class TestQueryInput:
    def test_not_an_array(self, tracer, method):
        o, d = rays()
        with pytest.raises(TypeError, match=r"origins must be a numpy array of float32 .*got list"):
            getattr(tracer, method)(o.tolist(), d)

    def test_wrong_dtype(self, tracer, method):
        o, d = rays()
        with pytest.raises(TypeError, match=r"directions has dtype float64, expected float32.*astype"):
            getattr(tracer, method)(o, d.astype(np.float64))
        with pytest.raises(TypeError, match=r"origins has dtype int32"):
            getattr(tracer, method)(o.astype(np.int32), d)

    def test_wrong_shape(self, tracer, method):
        o, d = rays()
        with pytest.raises(ValueError, match=r"origins must have shape \(N, 3\), got \[4, 2\]"):
            getattr(tracer, method)(np.ascontiguousarray(o[:, :2]), d)
        with pytest.raises(ValueError, match=r"directions must have shape \(N, 3\), got \[12\]"):
            getattr(tracer, method)(o, d.ravel())
        with pytest.raises(ValueError, match=r"must have shape \(N, 3\), got \[1, 4, 3\]"):
            getattr(tracer, method)(o[None], d)

    def test_count_mismatch(self, tracer, method):
        o, d = rays()
        with pytest.raises(ValueError, match=r"4 origins for 3 directions"):
            getattr(tracer, method)(o, d[:3])

    def test_not_contiguous(self, tracer, method):
        o, d = rays(8)
        with pytest.raises(ValueError, match=r"origins is not C-contiguous.*ascontiguousarray"):
            getattr(tracer, method)(o[::2], d[::2].copy())
        with pytest.raises(ValueError, match=r"directions is not C-contiguous"):
            getattr(tracer, method)(o, np.asfortranarray(d))

    def test_nan(self, tracer, method):
        o, d = rays()
        bad = o.copy()
        bad[2, 1] = np.nan
        with pytest.raises(ValueError, match=r"origins\[2\] is NaN"):
            getattr(tracer, method)(bad, d)
        bad = d.copy()
        bad[3, 0] = np.nan
        with pytest.raises(ValueError, match=r"directions\[3\] is NaN"):
            getattr(tracer, method)(o, bad)
        with pytest.raises(ValueError, match=r"tmax is NaN"):
            getattr(tracer, method)(o, d, tmax=float("nan"))
        with pytest.raises(ValueError, match=r"tmin\[1\] is NaN"):
            getattr(tracer, method)(o, d, tmin=np.array([0, np.nan, 0, 0], np.float32))

    def test_bad_limits(self, tracer, method):
        o, d = rays()
        with pytest.raises(ValueError, match=r"tmax has 3 values for 4 rays"):
            getattr(tracer, method)(o, d, tmax=np.ones(3, np.float32))
        with pytest.raises(TypeError, match=r"tmin must be a number or a float32 array"):
            getattr(tracer, method)(o, d, tmin="0")
        with pytest.raises(TypeError, match=r"tmax has dtype float64"):
            getattr(tracer, method)(o, d, tmax=np.ones(4))

    def test_progress_errors_propagate(self, tracer, method):
        o, d = rays()

        def boom(done, total):
            raise RuntimeError("stop here")

        with pytest.raises(RuntimeError, match="stop here"):
            getattr(tracer, method)(o, d, progress=boom)


def test_spawn_input(tracer):
    o, d = rays()
    hits = tracer.trace(o, d)
    with pytest.raises(ValueError, match=r"exactly one of directions= and points="):
        tracer.spawn(hits)
    with pytest.raises(ValueError, match=r"exactly one"):
        tracer.spawn(hits, directions=d, points=o)
    with pytest.raises(ValueError, match=r'hits has no "normal"'):
        tracer.spawn({k: v for k, v in hits.items() if k != "normal"}, directions=d)
    with pytest.raises(ValueError, match=r"3 directions for 4 hits"):
        tracer.spawn(hits, directions=d[:3])
    with pytest.raises(TypeError, match=r"points has dtype float64"):
        tracer.spawn(hits, points=o.astype(np.float64))
    bad = dict(hits, object=np.full(4, -7, np.int32))
    with pytest.raises(ValueError, match=r"-1 \(a miss\) or an object id"):
        tracer.spawn(bad, directions=d)


def test_tracer_settings():
    scene = raywave.Scene.load(SCENES / "spheres.toml")
    with pytest.raises(ValueError, match=r'precision: expected f32 or f64, got "f16"'):
        raywave.Tracer(scene, precision="f16")
    with pytest.raises(ValueError, match=r"ray_origin: expected error-bounds, epsilon or epsilon=VALUE"):
        raywave.Tracer(scene, ray_origin="nudge")
    with pytest.raises(ValueError, match=r"bvh_layout"):
        raywave.Tracer(scene, bvh_layout="bvh4")
    with pytest.raises(ValueError):
        raywave.Tracer(scene, device=99)
    with pytest.raises(ValueError):
        raywave.Tracer(scene, device="no such device name")
    with pytest.raises(TypeError, match=r"device must be None"):
        raywave.Tracer(scene, device=1.5)


def test_scene_files(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nowhere\.toml"):
        raywave.Scene.load(tmp_path / "nowhere.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov = 40\n\n'
                   '[[material]]\nname = "m"\nalbedo = [1, 1, 1]\n\n'
                   '[[sphere]]\ncenter = [0, 0, 0]\nradius = -1\nmaterial = "m"\n')
    with pytest.raises(ValueError, match=r"bad\.toml:12:\d+: radius must be > 0"):
        raywave.Scene.load(bad)


def test_scene_arrays():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    with pytest.raises(ValueError, match=r"indices\[0\] refers to vertex 3, but there are 3 vertices"):
        raywave.Scene.from_mesh(v, np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match=r"refers to vertex -1"):
        raywave.Scene.from_mesh(v, np.array([[0, 1, -1]]))
    with pytest.raises(TypeError, match=r"indices has dtype float32, expected an integer type"):
        raywave.Scene.from_mesh(v, np.array([[0, 1, 2]], np.float32))
    with pytest.raises(ValueError, match=r"indices must have shape \(F, 3\)"):
        raywave.Scene.from_mesh(v, np.array([0, 1, 2]))
    with pytest.raises(ValueError, match=r"indices is empty"):
        raywave.Scene.from_mesh(v, np.zeros((0, 3), np.int32))
    with pytest.raises(ValueError, match=r"vertices\[1\] is not finite"):
        raywave.Scene.from_mesh(np.array([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    with pytest.raises(TypeError, match=r"vertices must be a numpy array"):
        raywave.Scene.from_mesh([[0, 0, 0]], np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match=r"radii\[1\] must be > 0"):
        raywave.Scene.from_spheres(np.zeros((2, 3)), np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match=r"2 centers for 1 radii"):
        raywave.Scene.from_spheres(np.zeros((2, 3)), np.array([1.0]))
    with pytest.raises(ValueError, match=r"normals\[0\] has no direction"):
        raywave.Scene.from_planes(np.zeros((1, 3)), np.zeros((1, 3)))
    scene = raywave.Scene()
    with pytest.raises(ValueError, match=r"fov must be in \(0, 180\)"):
        scene.set_camera((0, 0, 5), (0, 0, 0), fov=180)
    with pytest.raises(ValueError, match=r"eye != look_at"):
        scene.set_camera((0, 0, 0), (0, 0, 0))
    with pytest.raises(TypeError, match=r"eye must be three numbers"):
        scene.set_camera("here", (0, 0, 0))
    with pytest.raises(ValueError, match=r"intensity must be finite and >= 0"):
        scene.add_light((0, 5, 0), -1.0)


def test_render_input():
    scene = raywave.Scene.load(SCENES / "spheres.toml")
    with pytest.raises(ValueError, match=r"spp .* must be at least 1"):
        raywave.render(scene, spp=0)
    with pytest.raises(ValueError, match=r"has no pixels"):
        raywave.render(scene, width=0, height=10)
    with pytest.raises(ValueError, match=r"max_depth must be at most"):
        raywave.render(scene, max_depth=1000)
    with pytest.raises(TypeError):
        raywave.render("scenes/spheres.toml")
