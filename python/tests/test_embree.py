"""Hit for hit against Embree (PyPI embreex) on a mesh."""

import numpy as np
import pytest

import raywave
from conftest import random_rays

rtcs = pytest.importorskip("embreex.rtcore_scene", reason="embreex is not installed (no wheel for this Python?)")
mesh_construction = pytest.importorskip("embreex.mesh_construction")


def bumpy_sphere(n_theta=48, n_phi=96, seed=0):
    """A closed, bumpy UV sphere: 2 * n_phi * (n_theta - 1) triangles, CCW from outside."""
    rng = np.random.default_rng(seed)
    theta = np.linspace(0, np.pi, n_theta + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    r = 2.0 + 0.15 * rng.standard_normal(t.shape)
    ring = np.stack([r * np.sin(t) * np.cos(p), r * np.cos(t), r * np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    verts = np.vstack([[0, 2, 0], ring, [0, -2, 0]]).astype(np.float32)
    rows, cols = n_theta - 1, n_phi
    idx = lambda i, j: 1 + i * cols + (j % cols)  # noqa: E731
    tris = [(0, idx(0, j + 1), idx(0, j)) for j in range(cols)]
    for i in range(rows - 1):
        for j in range(cols):
            a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)
            tris += [(a, b, d), (a, d, c)]
    last = len(verts) - 1
    tris += [(last, idx(rows - 1, j), idx(rows - 1, j + 1)) for j in range(cols)]
    return verts, np.array(tris, np.int32)


def test_hit_for_hit_against_embree():
    verts, tris = bumpy_sphere()
    origins, directions = random_rays(50_000, seed=11, center=(0, 0, 0), radius=7.0, spread=2.8)

    scene = rtcs.EmbreeScene()
    mesh_construction.TriangleMesh(scene, verts[tris])
    want = scene.run(origins, directions, output=1)
    got = raywave.Tracer(raywave.Scene.from_mesh(verts, tris)).trace(origins, directions)

    e_hit = want["geomID"] >= 0
    r_hit = got["object"] >= 0
    assert 0.3 < e_hit.mean() < 0.95
    # Rays through an edge or a vertex (barycentrics within 1e-5 of the border) may go to
    # either triangle, or, in a leaky test, through: judged apart.
    u, v = want["u"], want["v"]
    edge = e_hit & (np.minimum(np.minimum(u, v), 1 - u - v) < 1e-5)
    fair = ~edge
    np.testing.assert_array_equal(r_hit[fair], e_hit[fair])
    both = fair & e_hit
    np.testing.assert_array_equal(got["prim"][both], want["primID"][both])
    np.testing.assert_allclose(got["t"][both], want["tfar"][both], rtol=1e-5)
    # Embree's Ng is the unnormalised (v1 - v0) x (v2 - v0), raywave's a unit normal: each
    # computed in float32, their directions agree to a few 1e-5.
    ng = want["Ng"][both] / np.linalg.norm(want["Ng"][both], axis=1, keepdims=True)
    np.testing.assert_allclose(got["normal"][both], ng, atol=1e-4)
    # Any hit agrees: Embree's occlusion query against raywave's.
    e_occ = scene.run(origins, directions, query="OCCLUDED") >= 0
    r_occ = raywave.Tracer(raywave.Scene.from_mesh(verts, tris)).occluded(origins, directions)
    np.testing.assert_array_equal(r_occ[fair], e_occ[fair])
    assert edge.sum() < 0.01 * len(origins)
