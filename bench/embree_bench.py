#!/usr/bin/env python3
"""Trace the rays that `raywave bench rays --export DIR` wrote with Embree (the `embreex`
package) and compare: throughput, and hit for hit against raywave's exported hits.

    embree_bench.py run DIR/sphere-100000-coherent.json [--reps 3] [--threads 2] [--out R.json]
    embree_bench.py table R1.json R2.json ...
    embree_bench.py build DIR/sphere-1000000-coherent.json [--reps 3]

`run` loads the mesh and rays named by the header, builds the Embree scene, traces all rays
`--reps` times with `--threads` Python threads over equal slices of the rays (embreex
4.4's `EmbreeScene.run` lets them run in parallel: 2 threads measured 2.1x one), and writes one result file holding Embree's figures, raywave's
figures as the header had them at that moment, and the per-ray agreement of the two.
`table` prints a Markdown table of medians over every rep of every result file of a set.
`build` times Embree's BVH build of the header's mesh alone: `--reps` fresh scenes, each
committed (by tracing one ray) on TBB's default threads.
"""

import argparse
import json
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np
from embreex import mesh_construction, rtcore_scene

NO_HIT = 0xFFFFFFFF
# Hit distances within this relative difference count as the same hit.
T_TIE = 1e-4


def load_mesh(header_path):
    """The header and its mesh: (header, vertices, indices as uint32)."""
    header = json.loads(Path(header_path).read_text())
    base = Path(header_path).parent
    mesh = header["mesh"]
    vertices = np.fromfile(base / mesh["vertices_file"], dtype="<f4").reshape(-1, 3)
    indices = np.fromfile(base / mesh["indices_file"], dtype="<u4").reshape(-1, 3)
    if len(vertices) != mesh["vertices"] or len(indices) != mesh["triangles"]:
        sys.exit(f"{header_path}: mesh files do not match the header's counts")
    return header, vertices, indices


def load(header_path):
    header, vertices, indices = load_mesh(header_path)
    base = Path(header_path).parent
    rays = header["rays"]
    ray_data = np.fromfile(base / rays["file"], dtype="<f4").reshape(-1, 6)
    if len(ray_data) != rays["count"]:
        sys.exit(f"{header_path}: ray file does not match the header's count")
    origins = np.ascontiguousarray(ray_data[:, :3], dtype=np.float32)
    dirs = np.ascontiguousarray(ray_data[:, 3:], dtype=np.float32)
    raywave = header["raywave"]
    rw_prim = np.fromfile(base / raywave["prim_file"], dtype="<u4")
    rw_t = np.fromfile(base / raywave["t_file"], dtype="<f4")
    return header, vertices, indices.astype(np.int32), origins, dirs, rw_prim, rw_t


def trace(scene, origins, dirs, tfar, threads, ids_only):
    """Closest hits of all rays over `threads` threads; (seconds, primID, tfar)."""
    n = len(origins)
    bounds = [n * k // threads for k in range(threads + 1)]
    results = [None] * threads

    def work(k):
        a, b = bounds[k], bounds[k + 1]
        if ids_only:
            # primID only (query INTERSECT): Embree still finds the closest hit.
            results[k] = (scene.run(origins[a:b], dirs[a:b], dists=tfar, query="INTERSECT"), None)
        else:
            # primID, geomID, t, u, v and the geometric normal: what raywave's Hit holds.
            out = scene.run(origins[a:b], dirs[a:b], dists=tfar, output=1)
            results[k] = (out["primID"], out["tfar"])

    workers = [threading.Thread(target=work, args=(k,)) for k in range(threads)]
    start = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    seconds = time.perf_counter() - start
    prim = np.concatenate([r[0] for r in results])
    t = None if ids_only else np.concatenate([r[1] for r in results])
    return seconds, prim, t


def agreement(rw_prim, rw_t, em_prim, em_t):
    """How the two tracers' closest hits compare, ray by ray."""
    rw_hit = rw_prim != NO_HIT
    em_hit = em_prim >= 0
    both = rw_hit & em_hit
    other = both & (rw_prim.astype(np.int64) != em_prim.astype(np.int64))
    out = {
        "raywave_hits": int(rw_hit.sum()),
        "embree_hits": int(em_hit.sum()),
        "raywave_only": int((rw_hit & ~em_hit).sum()),  # raywave hit, Embree missed
        "embree_only": int((em_hit & ~rw_hit).sum()),  # Embree hit, raywave missed
        "different_triangle": int(other.sum()),  # both hit, another closest triangle
    }
    if em_t is not None:
        # Relative difference of the hit distances where both hit.
        rel = np.zeros(len(both))
        rel[both] = (rw_t[both] - em_t[both]) / np.maximum(np.abs(em_t[both]), 1e-30)
        tie = np.abs(rel) <= T_TIE
        out["t_rel_diff_max"] = float(np.abs(rel[both]).max()) if both.any() else 0.0
        out["t_rel_diff_median"] = float(np.median(np.abs(rel[both]))) if both.any() else 0.0
        # Another triangle at the same distance: a shared edge or vertex, either answer is right.
        out["different_triangle_tie"] = int((other & tie).sum())
        # raywave's hit farther than Embree's: raywave missed the nearest surface (e.g. the
        # ray slipped through a crack between two triangles and hit the far side).
        out["raywave_farther"] = int((both & ~tie & (rel > 0)).sum())
        out["raywave_nearer"] = int((both & ~tie & (rel < 0)).sum())
        out["raywave_farther_rays"] = [int(i) for i in np.nonzero(both & ~tie & (rel > 0))[0][:20]]
        out["raywave_nearer_rays"] = [int(i) for i in np.nonzero(both & ~tie & (rel < 0))[0][:20]]
    return out


def cmd_run(args):
    header, vertices, indices, origins, dirs, rw_prim, rw_t = load(args.header)
    tfar = float(header["rays"]["tmax"])
    start = time.perf_counter()
    scene = rtcore_scene.EmbreeScene(robust=args.robust)
    mesh_construction.TriangleMesh(scene, vertices, indices)
    setup = time.perf_counter() - start
    # embreex commits (builds the BVH, with TBB's threads) at the first run: trace one ray.
    start = time.perf_counter()
    scene.run(origins[:1], dirs[:1], dists=tfar)
    commit = time.perf_counter() - start
    # TBB's workers spin for a while after the build; let them sleep before timing.
    time.sleep(args.settle)
    seconds, em_prim, em_t = [], None, None
    for _ in range(args.reps):
        s, em_prim, em_t = trace(scene, origins, dirs, tfar, args.threads, args.ids_only)
        seconds.append(s)
    n = len(origins)
    agree = agreement(rw_prim, rw_t, em_prim, em_t)
    mrays = [n / s / 1e6 for s in seconds]
    result = {
        "set": header["set"],
        "label": header["label"],
        "triangles": header["mesh"]["triangles"],
        "rays": n,
        "tag": args.tag,
        "raywave": header["raywave"],
        "embree": {
            "threads": args.threads,
            "robust": args.robust,
            "ids_only": args.ids_only,
            "mesh_setup_seconds": setup,  # embreex copies vertices and indices (a Python loop)
            "commit_seconds": commit,  # Embree's BVH build, with TBB's default threads
            "seconds": seconds,  # wall time of each rep: all threads started to all joined
            "mrays": mrays,
        },
        "agreement": agree,
    }
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"{header['label']}: Embree {args.threads} threads {statistics.median(mrays):.2f} Mrays/s "
        f"(raywave {traced_mrays_median(header):.2f}), build {commit * 1e3:.0f} ms; "
        f"hits raywave {agree['raywave_hits']} Embree {agree['embree_hits']}, "
        f"raywave only {agree['raywave_only']}, Embree only {agree['embree_only']}, "
        f"other triangle {agree['different_triangle']} "
        f"(same t {agree.get('different_triangle_tie', '?')}, raywave farther {agree.get('raywave_farther', '?')}, "
        f"raywave nearer {agree.get('raywave_nearer', '?')})"
    )


def commit(vertices, indices, origin, direction, robust):
    """Seconds to build a fresh scene's BVH: embreex commits at the first trace."""
    scene = rtcore_scene.EmbreeScene(robust=robust)
    mesh_construction.TriangleMesh(scene, vertices, indices)
    start = time.perf_counter()
    scene.run(origin, direction)
    return time.perf_counter() - start


def cmd_build(args):
    header, vertices, indices = load_mesh(args.header)
    indices = indices.astype(np.int32)
    origin = np.array([[0.0, 0.0, -10.0]], dtype=np.float32)
    direction = np.array([[0.0, 0.0, 1.0]], dtype=np.float32)
    ms = [commit(vertices, indices, origin, direction, args.robust) * 1e3 for _ in range(args.reps)]
    print(
        f"Embree BVH build of {len(indices)} triangles, robust={args.robust}: median {statistics.median(ms):.1f} ms "
        f"({min(ms):.1f}-{max(ms):.1f}) over {args.reps} builds: {' '.join(f'{m:.1f}' for m in ms)}"
    )


def traced_seconds(rw):
    """Seconds of each rep of raywave's trace: the host's reordering of the rays (exports
    from before it have none) plus the device time of the intersect dispatch."""
    reorder = rw.get("reorder_seconds", [0.0] * len(rw["device_seconds"]))
    return [d + r for d, r in zip(rw["device_seconds"], reorder)]


def traced_mrays_median(header):
    return header["rays"]["count"] / statistics.median(traced_seconds(header["raywave"])) / 1e6


def ray_orders(sets):
    return ", ".join(sorted({r["raywave"].get("ray_order", "given") for rs in sets.values() for r in rs}))


def cmd_table(args):
    sets = {}
    for path in args.results:
        r = json.loads(Path(path).read_text())
        sets.setdefault(r["set"], []).append(r)
    order = sorted(sets, key=lambda s: (sets[s][0]["triangles"], sets[s][0]["label"]))
    print(
        "| mesh, rays | rays | rounds | raywave Mrays/s (reorder + device) | raywave Mrays/s (wall) "
        "| Embree Mrays/s | raywave / Embree | raywave build ms | Embree BVH build ms "
        "| hits raywave | hits Embree | hit/miss differ | raywave farther | other triangle, same t |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in order:
        rs = sets[name]
        n = rs[0]["rays"]
        # Medians over every rep of every round; in brackets the lowest and highest rep.
        rw_dev = [n / s / 1e6 for r in rs for s in traced_seconds(r["raywave"])]
        rw_wall = [n / s / 1e6 for r in rs for s in r["raywave"]["wall_seconds"]]
        em = [m for r in rs for m in r["embree"]["mrays"]]
        build = statistics.median(r["embree"]["commit_seconds"] for r in rs)
        # Our BVH on the host (compute backend) or the driver's structures (ray-query);
        # exports before the backends were named have no figure.
        rw_builds = [r["raywave"]["build_seconds"] for r in rs if "build_seconds" in r["raywave"]]
        rw_build = f"{statistics.median(rw_builds) * 1e3:.0f}" if rw_builds else "-"
        last = rs[-1]["agreement"]
        # Agreement of the last round (every round traces the same rays).
        disagree = last["raywave_only"] + last["embree_only"]

        def cell(v):
            return f"{statistics.median(v):.2f} ({min(v):.2f}-{max(v):.2f})"

        print(
            f"| {rs[0]['label']} | {n} | {len(rs)} | {cell(rw_dev)} | {cell(rw_wall)} | {cell(em)} "
            f"| {statistics.median(rw_dev) / statistics.median(em):.2f} | {rw_build} | {build * 1e3:.0f} "
            f"| {last['raywave_hits']} | {last['embree_hits']} | {disagree} ({100 * disagree / n:.4f}%) "
            f"| {last.get('raywave_farther', '-')} | {last.get('different_triangle_tie', '-')} |"
        )
    e = next(iter(sets.values()))[0]["embree"]
    print()
    print(
        f"Embree: embreex, {e['threads']} Python threads over equal slices of the rays, "
        f"robust={e['robust']}, {'primID only' if e['ids_only'] else 'full hit (t, u, v, Ng, primID)'}; "
        f"raywave: the host's reordering of the rays (ray order: {ray_orders(sets)}) plus the device "
        f"time of the intersect dispatch (wall: with ray upload and hit readback)."
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="trace one exported ray set with Embree")
    run.add_argument("header", help="a ray set's JSON header written by `raywave bench rays --export`")
    run.add_argument("--reps", type=int, default=3, help="timed repetitions")
    run.add_argument("--threads", type=int, default=2, help="Python threads, each tracing a slice of the rays")
    run.add_argument("--robust", action=argparse.BooleanOptionalAction, default=True,
                     help="RTC_SCENE_FLAG_ROBUST (embreex's default: on)")
    run.add_argument("--ids-only", action="store_true", help="query primID only instead of the full hit")
    run.add_argument("--settle", type=float, default=1.0, help="seconds to wait after the build before timing")
    run.add_argument("--tag", default="", help="a label stored in the result (e.g. the round)")
    run.add_argument("--out", help="write the result JSON here")
    run.set_defaults(func=cmd_run)
    build = sub.add_parser("build", help="time Embree's BVH build of an exported mesh")
    build.add_argument("header", help="a ray set's JSON header written by `raywave bench rays --export`")
    build.add_argument("--reps", type=int, default=3, help="builds to time, each of a fresh scene")
    build.add_argument("--robust", action=argparse.BooleanOptionalAction, default=True,
                       help="RTC_SCENE_FLAG_ROBUST, as in `run`")
    build.set_defaults(func=cmd_build)
    table = sub.add_parser("table", help="Markdown table of result files")
    table.add_argument("results", nargs="+", help="result JSON files written by `run --out`")
    table.set_defaults(func=cmd_table)
    args = parser.parse_args()
    if getattr(args, "reps", 1) < 1 or getattr(args, "threads", 1) < 1:
        parser.error("--reps and --threads must be at least 1")
    args.func(args)


if __name__ == "__main__":
    main()
