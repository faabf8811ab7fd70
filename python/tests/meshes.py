"""Meshes the tests and python/bench.py share (no pytest needed)."""

import numpy as np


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
