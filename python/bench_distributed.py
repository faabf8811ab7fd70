"""The figures of docs/distributed.md: tiles per second on a local Ray cluster against one
process, and the overhead per task.

    target/pyenv/bin/python python/bench_distributed.py [--scene scenes/whitted.toml]
        [--size 320x240] [--spp 4] [--cpus 2]

One process: raywave.Renderer built once, the whole image, then the same tiles one after
another. Ray: raywave.distributed.render on ray.init(num_cpus=CPUS), a warm-up run first
(workers start and build their Renderer), then timed runs. Per-task overhead: the run's
wall time times the tasks in flight (CPUS), less the seconds the tasks spent rendering,
over the tasks; and a run of 1x1 tiles, where nearly all of a task is overhead.
"""

import argparse
import pickle
import time

import raywave
import raywave.distributed as rd


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--scene", default="scenes/whitted.toml")
    p.add_argument("--size", default="320x240")
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--cpus", type=int, default=2)
    p.add_argument("--tiles", default="64,32")
    a = p.parse_args()
    w, h = map(int, a.size.split("x"))
    scene = raywave.Scene.load(a.scene)
    t0 = time.perf_counter()
    r = raywave.Renderer(scene)
    build = time.perf_counter() - t0
    r.render(spp=a.spp, width=w, height=h)
    t0 = time.perf_counter()
    r.render(spp=a.spp, width=w, height=h)
    whole = time.perf_counter() - t0
    print(f"one process: Renderer built in {build:.2f} s; {w}x{h} at {a.spp} spp in {whole:.3f} s")
    bundle = rd.scene_bundle(a.scene)
    print(f"scene bundle: {len(pickle.dumps(bundle))} bytes pickled ({len(bundle['files'])} files)")
    import ray

    ray.init(num_cpus=a.cpus, include_dashboard=False)
    sizes = [int(s) for s in a.tiles.split(",")]
    print("| tile | tiles | one process, tiles in turn: s (tiles/s) | Ray, {} CPUs: s (tiles/s) | overhead per task |".format(a.cpus))
    print("|---|---|---|---|---|")
    rd.render(a.scene, spp=a.spp, width=w, height=h, tile=sizes[0], progress=False)  # warm-up
    for size in sizes:
        work = rd.tiles(w, h, size)
        t0 = time.perf_counter()
        for t in work:
            r.render(spp=a.spp, width=w, height=h, tile=t)
        alone = time.perf_counter() - t0
        best = None
        for _ in range(3):
            stats: dict = {}
            rd.render(a.scene, spp=a.spp, width=w, height=h, tile=size, progress=False, stats=stats)
            if best is None or stats["seconds"] < best["seconds"]:
                best = stats
        assert best is not None
        overhead = (best["seconds"] * a.cpus - best["task_render_seconds"]) / len(work)
        print(
            f"| {size} | {len(work)} | {alone:.3f} ({len(work) / alone:.1f}) | {best['seconds']:.3f} "
            f"({len(work) / best['seconds']:.1f}) | {overhead * 1e3:.1f} ms |"
        )
    # Tiny tasks: 1x1 tiles of a 16x16 image at 1 spp, almost all overhead.
    n = 256
    stats = {}
    rd.render(a.scene, spp=1, width=16, height=16, tile=1, progress=False, stats=stats)
    print(
        f"{n} tasks of one pixel: {stats['seconds']:.2f} s, {n / stats['seconds']:.0f} tasks/s, "
        f"{stats['seconds'] * a.cpus / n * 1e3:.1f} ms of a worker per task"
    )
    ray.shutdown()


if __name__ == "__main__":
    main()
