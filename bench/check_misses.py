#!/usr/bin/env python3
"""Explain the rays where raywave's closest hit is farther than Embree's.

    check_misses.py DIR/sphere-N-SET.json RESULT.json [--raywave target/release/raywave]

RESULT.json is a file written by `embree_bench.py run --out`; its agreement lists up to 20
rays where raywave's hit is farther than Embree's (`raywave_farther_rays`). For each ray
this traces it again with raywave (`raywave query`, the same intersect kernel) against
scenes that hold one triangle each, so the BVH root is a leaf and no box is tested:
Embree's triangle and every triangle sharing an edge with it. None hit means the ray slips
through a crack of raywave's triangle test; a hit means the full mesh's traversal (box
tests) lost it.
"""

import argparse
import json
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
from embreex import mesh_construction, rtcore_scene

sys.path.insert(0, str(Path(__file__).parent))
import embree_bench  # noqa: E402


def exact(x):
    """A decimal that parses back to the same f32."""
    return repr(float(x))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("header")
    parser.add_argument("result")
    parser.add_argument("--raywave", default="target/release/raywave")
    args = parser.parse_args()
    _, vertices, indices, origins, dirs, _, rw_t = embree_bench.load(args.header)
    rays = json.loads(Path(args.result).read_text())["agreement"].get("raywave_farther_rays", [])
    if not rays:
        print("no ray where raywave's hit is farther than Embree's")
        return
    scene = rtcore_scene.EmbreeScene(robust=True)
    mesh_construction.TriangleMesh(scene, vertices, indices)
    hits = scene.run(origins[rays], dirs[rays], dists=np.inf, output=1)
    edge_tris = defaultdict(set)
    for k, tri in enumerate(indices):
        for j in range(3):
            edge_tris[frozenset((int(tri[j]), int(tri[(j + 1) % 3])))].add(k)
    counts = {"crack": 0, "traversal": 0}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for k, i in enumerate(rays):
            tri = int(hits["primID"][k])
            near = set()
            for j in range(3):
                near |= edge_tris[frozenset((int(indices[tri][j]), int(indices[tri][(j + 1) % 3])))]
            (tmp / "ray.csv").write_text(",".join(exact(c) for c in [*origins[i], *dirs[i]]) + "\n")
            hit_by = []
            for n in sorted(near):
                verts = ", ".join("[" + ", ".join(exact(c) for c in vertices[v]) + "]" for v in indices[n])
                (tmp / "tri.toml").write_text(
                    '[camera]\neye = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nfov = 40\n'
                    '[[material]]\nname = "m"\nalbedo = [0.5, 0.5, 0.5]\n'
                    f'[[triangles]]\nmaterial = "m"\nvertices = [{verts}]\n'
                )
                subprocess.run(
                    [args.raywave, "query", tmp / "tri.toml", "--rays", tmp / "ray.csv", "--out", tmp / "hit.csv"],
                    check=True,
                )
                line = (tmp / "hit.csv").read_text().splitlines()[1]
                if not line.startswith("miss"):
                    hit_by.append(n)
            kind = "traversal" if hit_by else "crack"
            counts[kind] += 1
            print(
                f"ray {i}: Embree t {hits['tfar'][k]:.4f} on triangle {tri}, raywave t {rw_t[i]:.4f}; "
                f"alone, raywave hits {hit_by or 'none'} of {sorted(near)} -> {kind}"
            )
    print(f"{counts['crack']} crack(s) in the triangle test, {counts['traversal']} lost in traversal")


if __name__ == "__main__":
    main()
