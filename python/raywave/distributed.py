"""Renders and ray queries split over a Ray cluster (https://www.ray.io; docs/distributed.md).

    import ray, raywave.distributed as rd
    ray.init()                                   # or ray.init(address="auto") on a cluster
    image = rd.render("scenes/whitted.toml", "out.png", spp=64, tile=256)
    hits = rd.trace("scenes/spheres.toml", origins, directions, shard=1_000_000)

Each tile (or shard of rays) is one Ray task that asks for one GPU where the cluster has
GPUs, else one CPU. The scene file and the files it names travel through Ray's object
store once (ray.put; a node fetches an object once, its workers share it) and are written
once per node into a directory named by their hash; each worker process keeps its
Renderer or Tracer for the next task. A task that fails (its worker killed, say) is run
again (max_retries), and since a tile's pixels depend only on the scene, the settings,
the seed and the tile, the merged image is the single-process render bit for bit.
The output is written atomically (raywave.save: a temporary file, then a rename).

Command line: `raywave-ray render SCENE -o OUT.png [--tile 256] [--spp N] ...`.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np

import raywave

__all__ = ["render", "trace", "tiles", "scene_bundle", "main"]

_PathLike = Union[str, "os.PathLike[str]"]
Tile = Tuple[int, int, int, int]


def _ray() -> Any:
    try:
        import ray
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("raywave.distributed needs Ray: pip install 'ray>=2.9'") from e
    return ray


# --- the scene and its files, as one object -------------------------------------------

_STRING = re.compile(r'"((?:[^"\\\n]|\\.)*)"|\'([^\'\n]*)\'')


def _referenced(path: Path) -> List[Path]:
    """Files a scene, model or material file names, that exist: the TOML's string values
    that are files beside it, a glTF's buffer and image URIs, an OBJ's mtllib, an MTL's
    texture maps."""
    base = path.parent
    suffix = path.suffix.lower()
    names: List[str] = []
    try:
        text = path.read_text(errors="replace") if suffix != ".glb" else ""
    except OSError:
        return []
    if suffix == ".toml":
        names = [a or b for a, b in _STRING.findall(text)]
    elif suffix == ".gltf":
        import json

        try:
            doc = json.loads(text)
        except ValueError:
            doc = {}
        names = [e["uri"] for key in ("buffers", "images") for e in doc.get(key, []) if "uri" in e]
        names = [n for n in names if not n.startswith("data:")]
    elif suffix == ".obj":
        names = [line.split(None, 1)[1].strip() for line in text.splitlines() if line.startswith("mtllib ")]
    elif suffix == ".mtl":
        names = [line.split()[-1] for line in text.splitlines() if line.strip().startswith(("map_", "bump", "disp"))]
    found = []
    for n in names:
        try:
            p = (base / n).resolve()
        except (OSError, ValueError):
            continue
        if p.is_file() and p != path.resolve():
            found.append(p)
    return found


def scene_bundle(scene: _PathLike, assets: Iterable[_PathLike] = ()) -> Dict[str, Any]:
    """The scene file and every file it names (meshes, textures, glTF buffers and images,
    OBJ materials, followed recursively), plus `assets`, as {"scene": its path in the
    bundle, "files": {relative path: bytes}, "key": sha256 of it all}."""
    start = Path(scene).resolve()
    if not start.is_file():
        raise FileNotFoundError(f"{scene}: no such scene file")
    todo = [start] + [Path(a).resolve() for a in assets]
    seen: Dict[Path, bytes] = {}
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen[p] = p.read_bytes()
        todo.extend(_referenced(p))
    root = Path(os.path.commonpath([str(p.parent) for p in seen]))
    files = {str(p.relative_to(root)): data for p, data in sorted(seen.items())}
    h = hashlib.sha256()
    for name, data in files.items():
        h.update(name.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
    return {"scene": str(start.relative_to(root)), "files": files, "key": h.hexdigest()[:32]}


def _materialise(bundle: Dict[str, Any]) -> Path:
    """The bundle's files on this node, written once per node (a directory named by their
    hash, created by a rename), and the scene file's path there."""
    root = Path(os.environ.get("RAYWAVE_RAY_DIR", Path(tempfile.gettempdir()) / "raywave-ray")) / bundle["key"]
    scene = root / bundle["scene"]
    if scene.is_file():
        return scene
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{bundle['key']}-", dir=root.parent))
    for name, data in bundle["files"].items():
        f = tmp / name
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(data)
    try:
        os.rename(tmp, root)
    except OSError:  # another worker of this node was first
        shutil.rmtree(tmp, ignore_errors=True)
    return scene


# Per worker process: the renderers and tracers of the scenes it has seen.
_RENDERERS: Dict[str, Any] = {}
_TRACERS: Dict[Tuple[str, str, str], Any] = {}


def _renderer(bundle: Dict[str, Any], device: Any) -> Any:
    key = bundle["key"] + "/" + repr(device)
    if key not in _RENDERERS:
        _RENDERERS[key] = raywave.Renderer(raywave.Scene.load(_materialise(bundle)), device=device)
    return _RENDERERS[key]


def _die_once(marker: Optional[str]) -> None:
    """Tests: the first task to create the marker file kills its own worker process
    (SIGKILL, as a lost node would), so Ray must run the task again. Creating the file is
    the test-and-set: of two tasks starting at once, one creates it and the other finds it
    there (checking for it first and then creating it raced, and failed a task)."""
    if not marker:
        return
    try:
        with open(marker, "x"):
            pass
    except FileExistsError:
        return
    os.kill(os.getpid(), signal.SIGKILL)


def _render_tile(bundle: Dict[str, Any], settings: Dict[str, Any], tile: Tile, device: Any, marker: Optional[str]):
    _die_once(marker)
    t0 = time.perf_counter()
    image = _renderer(bundle, device).render(tile=tile, **settings)
    return tile, image, time.perf_counter() - t0


def _trace_shard(bundle, origins, directions, tmin, tmax, first, count, options, device, marker):
    _die_once(marker)
    key = (bundle["key"], repr(device), repr(sorted(options.items())))
    if key not in _TRACERS:
        scene = raywave.Scene.load(_materialise(bundle))
        _TRACERS[key] = raywave.Tracer(scene, device=device, **options)
    end = first + count
    part = lambda a: a[first:end] if isinstance(a, np.ndarray) else a  # noqa: E731
    return first, _TRACERS[key].trace(origins[first:end], directions[first:end], part(tmin), part(tmax))


# --- scheduling -------------------------------------------------------------------------


def tiles(width: int, height: int, tile: Union[int, Tuple[int, int]] = 256) -> List[Tile]:
    """Tiles of tile x tile pixels (or (w, h)) over the image, row by row; the last row
    and column are ragged."""
    tw, th = (tile, tile) if isinstance(tile, int) else tile
    if tw < 1 or th < 1:
        raise ValueError(f"tile must be at least 1 pixel, got {tile}")
    return [(x, y, min(tw, width - x), min(th, height - y)) for y in range(0, height, th) for x in range(0, width, tw)]


def _resources(ray: Any, num_gpus: Optional[float]) -> Dict[str, float]:
    """One GPU a task where the cluster has GPUs, else one CPU."""
    if num_gpus is None:
        num_gpus = 1.0 if ray.cluster_resources().get("GPU", 0) > 0 else 0.0
    return {"num_gpus": num_gpus} if num_gpus > 0 else {"num_cpus": 1}


class _Bar:
    """tqdm where it is installed, else a line on stderr; nothing when disabled."""

    def __init__(self, total: int, unit: str, enabled: bool):
        self.total, self.unit, self.done, self.enabled = total, unit, 0, enabled
        self.start = time.perf_counter()
        self.tqdm = None
        if enabled:
            try:
                from tqdm import tqdm  # type: ignore[import-untyped]

                self.tqdm = tqdm(total=total, unit=unit)
            except ImportError:
                pass

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.tqdm is not None:
            self.tqdm.update(n)
        elif self.enabled:
            t = time.perf_counter() - self.start
            bar = "#" * (30 * self.done // max(self.total, 1))
            sys.stderr.write(f"\r[{bar:<30}] {self.done}/{self.total} {self.unit}s, {t:.1f} s")
            sys.stderr.flush()

    def close(self) -> None:
        if self.tqdm is not None:
            self.tqdm.close()
        elif self.enabled:
            sys.stderr.write("\n")


def _run(ray: Any, refs: List[Any], bar: _Bar) -> List[Any]:
    """Results of the tasks as they finish."""
    done: List[Any] = []
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                done.append(ray.get(r))
                bar.update()
    finally:
        bar.close()
    return done


def render(
    scene: _PathLike,
    output: Optional[_PathLike] = None,
    *,
    spp: Optional[int] = None,
    width: Optional[int] = None,
    height: Optional[int] = None,
    seed: Optional[int] = None,
    max_depth: Optional[int] = None,
    tile: Union[int, Tuple[int, int]] = 256,
    tonemap: str = "clamp",
    assets: Iterable[_PathLike] = (),
    num_gpus: Optional[float] = None,
    max_retries: int = 3,
    device: Any = None,
    progress: bool = True,
    stats: Optional[Dict[str, Any]] = None,
    _kill_marker: Optional[str] = None,
) -> np.ndarray:
    """Render a scene file over the Ray cluster (ray.init() first; a local one is started
    otherwise), one task per tile of `tile` pixels a side: the linear image, (height,
    width, 3) float32, equal bit for bit to raywave.render's and `raywave render`'s.
    Written to `output` (.png or .exr, as `raywave render -o` writes it) when given.
    `stats`, when a dict, receives the tile count and the tasks' and the run's seconds."""
    ray = _ray()
    if not ray.is_initialized():
        ray.init()
    t0 = time.perf_counter()
    local = raywave.Scene.load(scene)  # errors in the file here, before any task
    w, h = width or local.size[0], height or local.size[1]
    settings = {"spp": spp, "width": w, "height": h, "seed": seed, "max_depth": max_depth}
    bundle_ref = ray.put(scene_bundle(scene, assets))
    task = ray.remote(max_retries=max_retries, retry_exceptions=False)(_render_tile)
    task = task.options(**_resources(ray, num_gpus))
    work = tiles(w, h, tile)
    refs = [task.remote(bundle_ref, settings, t, device, _kill_marker) for t in work]
    image = np.empty((h, w, 3), np.float32)
    seconds = 0.0
    for (x, y, tw, th), part, s in _run(ray, refs, _Bar(len(work), "tile", progress)):
        image[y : y + th, x : x + tw] = part
        seconds += s
    if output is not None:
        raywave.save(image, output, tonemap)
    if stats is not None:
        stats.update(tiles=len(work), task_render_seconds=seconds, seconds=time.perf_counter() - t0)
    return image


def trace(
    scene: _PathLike,
    origins: np.ndarray,
    directions: np.ndarray,
    tmin: Union[None, float, np.ndarray] = None,
    tmax: Union[None, float, np.ndarray] = None,
    *,
    shard: int = 1 << 20,
    precision: str = "f32",
    ray_origin: str = "error-bounds",
    bvh_layout: str = "bvh2",
    assets: Iterable[_PathLike] = (),
    num_gpus: Optional[float] = None,
    max_retries: int = 3,
    device: Any = None,
    progress: bool = True,
    _kill_marker: Optional[str] = None,
) -> Dict[str, np.ndarray]:
    """Tracer(scene).trace(origins, directions, tmin, tmax) over the Ray cluster, one task
    per `shard` rays: the same dict of arrays, equal bit for bit to one trace call's. The
    rays go into the object store once; each task reads its rows of them."""
    ray = _ray()
    if not ray.is_initialized():
        ray.init()
    if shard < 1:
        raise ValueError(f"shard must be at least 1 ray, got {shard}")
    n = len(origins)
    if len(directions) != n:
        raise ValueError(f"{n} origins but {len(directions)} directions")
    options: Dict[str, Any] = {"precision": precision, "ray_origin": ray_origin, "bvh_layout": bvh_layout}
    bundle_ref = ray.put(scene_bundle(scene, assets))
    o_ref, d_ref = ray.put(np.ascontiguousarray(origins)), ray.put(np.ascontiguousarray(directions))
    lim = lambda v: ray.put(v) if isinstance(v, np.ndarray) else v  # noqa: E731
    tmin_ref, tmax_ref = lim(tmin), lim(tmax)
    task = ray.remote(max_retries=max_retries, retry_exceptions=False)(_trace_shard)
    task = task.options(**_resources(ray, num_gpus))
    firsts = list(range(0, n, shard))
    refs = [
        task.remote(bundle_ref, o_ref, d_ref, tmin_ref, tmax_ref, f, min(shard, n - f), options, device, _kill_marker)
        for f in firsts
    ]
    parts = dict(_run(ray, refs, _Bar(len(refs), "shard", progress)))
    if not parts:
        return raywave.Tracer(raywave.Scene.load(scene), **options).trace(origins, directions, tmin, tmax)
    names = parts[firsts[0]].keys()
    return {k: np.concatenate([parts[f][k] for f in firsts]) for k in names}


# --- the command line -----------------------------------------------------------------


def main(argv: Optional[Sequence[str]] = None) -> int:
    """`raywave-ray render SCENE -o OUT [options]`: raywave.distributed.render."""
    p = argparse.ArgumentParser(prog="raywave-ray", description="raywave renders over a Ray cluster")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene file, one Ray task per tile")
    r.add_argument("scene")
    r.add_argument("-o", "--output", required=True, help=".png or .exr")
    r.add_argument("--tile", type=int, default=256, help="tile side in pixels (default 256)")
    for name in ("spp", "width", "height", "seed", "max-depth"):
        r.add_argument(f"--{name}", type=int)
    r.add_argument("--tonemap", choices=["clamp", "filmic"], default="clamp")
    r.add_argument("--address", help="Ray cluster to join (e.g. auto); default: a local one")
    r.add_argument("--num-cpus", type=int, help="CPUs of the local cluster (without --address)")
    r.add_argument("--max-retries", type=int, default=3, help="runs of a failed task again (default 3)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    if not Path(a.scene).is_file():
        print(f"error: {a.scene}: no such scene file", file=sys.stderr)
        return 2
    ray = _ray()
    if a.address:
        ray.init(address=a.address)
    else:
        ray.init(num_cpus=a.num_cpus)
    stats: Dict[str, Any] = {}
    try:
        render(
            a.scene,
            a.output,
            spp=a.spp,
            width=a.width,
            height=a.height,
            seed=a.seed,
            max_depth=a.max_depth,
            tile=a.tile,
            tonemap=a.tonemap,
            max_retries=a.max_retries,
            progress=not a.quiet,
            stats=stats,
        )
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not a.quiet:
        print(f"wrote {a.output}: {stats['tiles']} tiles in {stats['seconds']:.2f} s")
    return 0


if __name__ == "__main__":
    # The module under its own name, so that Ray pickles its task functions by reference.
    from raywave.distributed import main as _main

    sys.exit(_main())
