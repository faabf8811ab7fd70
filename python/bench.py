"""Rays per second through Python: raywave against embreex and Open3D on the same rays.

    python python/bench.py [--rays N] [--reps R] [--triangles T]

One scene (a bumpy closed sphere mesh of T triangles), one set of N random rays (about
two in three hit), closest hit. Each peer is timed from numpy arrays in to numpy arrays
out, conversions included (Open3D's tensors made from the arrays and back); scene builds
are timed apart. Prints a Markdown table; a peer that is not installed is reported as
such. Every peer's hits are checked against raywave's (hit or miss, triangle) before its
time is reported.
"""

import argparse
import importlib.util
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "tests"))
from meshes import bumpy_sphere  # noqa: E402  the mesh of the Embree test

import raywave  # noqa: E402


def rays(n, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    origins = 7.0 * u / np.linalg.norm(u, axis=1, keepdims=True)
    directions = rng.uniform(-2.8, 2.8, size=(n, 3)) - origins
    return origins.astype(np.float32), directions.astype(np.float32)


def best_of(reps, f):
    times, out = [], None
    for _ in range(reps):
        start = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - start)
    return min(times), sorted(times)[len(times) // 2], out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--n-theta", type=int, default=160, help="rings of the sphere mesh (triangles: 4 n^2)")
    args = ap.parse_args()

    verts, tris = bumpy_sphere(n_theta=args.n_theta, n_phi=2 * args.n_theta)
    origins, directions = rays(args.rays)
    n = len(origins)
    rows = []

    start = time.perf_counter()
    tracer = raywave.Tracer(raywave.Scene.from_mesh(verts, tris))
    build = time.perf_counter() - start
    tracer.trace(origins[:1000], directions[:1000])  # first dispatch out of the timing
    device_times = []

    def trace():
        hits = tracer.trace(origins, directions)
        device_times.append(tracer.last_device_seconds)
        return hits

    best, median, ref = best_of(args.reps, trace)
    device = min(device_times)
    rows.append(("raywave " + raywave.__version__, tracer.device, build, best, median,
                 f"device {device:.3f} s ({n / device / 1e6:.2f} Mrays/s): the rest, {best - device:.3f} s, "
                 "is checks, conversion, upload and readback"))
    ref_hit = ref["object"] >= 0

    def agreement(hit, prim):
        same = (hit == ref_hit) & (~hit | (prim == ref["prim"]))
        return f"{same.mean() * 100:.3f}% same hit/triangle"

    if importlib.util.find_spec("embreex"):
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh

        start = time.perf_counter()
        scene = rtcs.EmbreeScene()
        TriangleMesh(scene, verts[tris])
        build = time.perf_counter() - start
        scene.run(origins[:1000], directions[:1000], output=1)

        def embree():
            r = scene.run(origins, directions, output=1)
            return r["tfar"], r["primID"]

        best, median, (t, prim) = best_of(args.reps, embree)
        rows.append(("embreex", "Embree, CPU", build, best, median, agreement(prim >= 0, prim)))
    else:
        rows.append(("embreex", "not installed", None, None, None, ""))

    if importlib.util.find_spec("open3d"):
        import open3d as o3d

        start = time.perf_counter()
        o3d_scene = o3d.t.geometry.RaycastingScene()
        o3d_scene.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(tris.astype(np.uint32)))
        build = time.perf_counter() - start

        def open3d():
            r = o3d_scene.cast_rays(o3d.core.Tensor(np.hstack([origins, directions])))
            return r["t_hit"].numpy(), r["primitive_ids"].numpy().astype(np.int64), r["geometry_ids"].numpy()

        open3d()
        best, median, (t, prim, geom) = best_of(args.reps, open3d)
        hit = geom != o3d.t.geometry.RaycastingScene.INVALID_ID
        rows.append((f"Open3D {o3d.__version__}", "Embree inside, CPU", build, best, median, agreement(hit, prim)))
    else:
        rows.append(("Open3D", "not installed (pip install open3d)", None, None, None, ""))

    print(f"{n:,} rays, {len(tris):,} triangles, {ref_hit.mean() * 100:.0f}% hit; "
          f"best and median of {args.reps}; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}")
    print()
    print("| library | device | scene build s | trace s (best) | Mrays/s (best) | Mrays/s (median) | check |")
    print("|---|---|---|---|---|---|---|")
    for name, device, build, best, median, check in rows:
        if best is None:
            print(f"| {name} | {device} | | | | | |")
            continue
        print(f"| {name} | {device} | {build:.3f} | {best:.3f} | {n / best / 1e6:.2f} | {n / median / 1e6:.2f} | {check} |")


if __name__ == "__main__":
    main()
