"""Hit for hit against Embree (PyPI embreex) on a mesh."""

import numpy as np
import pytest

import raywave
from conftest import random_rays
from meshes import bumpy_sphere

rtcs = pytest.importorskip("embreex.rtcore_scene", reason="embreex is not installed (no wheel for this Python?)")
mesh_construction = pytest.importorskip("embreex.mesh_construction")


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
