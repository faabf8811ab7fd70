#!/usr/bin/env python3
"""raywave vs Mitsuba 3 on the Whitted scene (see docs/benchmarks.md).

Builds the Mitsuba 3 equivalent of a raywave scene file (scenes/whitted.toml: camera,
spheres, one plane, point lights, background gradient), then for ROUNDS rounds alternates
raywave (`raywave render SCENE --width W --height H --spp SPP -o X.exr`, timed as process
wall time, its shader caches warmed by one untimed run first) and Mitsuba (`mi.render` +
`dr.eval` + `dr.sync_thread`, scene load excluded, its first render, which JIT-compiles,
timed apart). Each renderer's SPP image is compared by FLIP (NVIDIA's flip-evaluator, LDR)
against that renderer's own reference at REF_SPP, both tone-mapped the same way as
raywave's PNG output: clamp to [0, 1], sRGB transfer curve, 8 bits.

Writes a markdown table (OUT/whitted.md), the raw figures (OUT/results/whitted-mitsuba.json)
and the images (OUT/whitted/*.png).

The scene translation and its approximations (also in docs/benchmarks.md):
- camera: perspective, raywave's fov is vertical (host/scene/file.rs vfov_degrees), so
  fov_axis = "y"; box pixel filter (raywave averages jittered samples per pixel).
- glass (ior): Mitsuba `dielectric`, int_ior = ior, ext_ior = 1 (raywave: vacuum outside).
  raywave follows both the reflected and the refracted ray; Mitsuba picks one per path by
  the Fresnel weight (same expectation, more noise). `absorption` is not translated.
- mirror: `conductor` with specular_reflectance = mirror. raywave's Phong highlight on it
  (specular, exponent) has no Mitsuba counterpart and is dropped.
- diffuse / checker: `diffuse`; raywave's world-space checker on the plane y = 0 (squares of
  side 1/scale, colour `checker.color` where floor(x) + floor(z) is odd) becomes Mitsuba's
  `checkerboard` texture on a rectangle of half-size PLANE_HALF (raywave's plane is
  infinite), its uv scaled so the squares fall on the same world grid. raywave's 1e-3 bias
  of the square boundaries is ignored. Only horizontal planes (normal +-y) are translated.
- point light: `point`, intensity in W/sr as in raywave.
- background gradient: an `envmap` built in numpy, linear in the direction's y exactly as
  raywave's background (bottom straight down, top straight up). In Mitsuba the sky is an
  emitter, so it also lights the diffuse plane; raywave's background only colours escaping
  rays and raywave adds a constant ambient term instead. Mitsuba has no ambient term.
  --sky none leaves the envmap out (escaping rays black, the plane lit by the point light
  alone, closer to raywave's lighting of the plane but without the sky in reflections).
- integrator: `path` with max_depth = raywave max_depth + 2 (Mitsuba counts path segments:
  max_depth 1 is emitted light only, 2 direct light; raywave's max_depth counts mirror and
  glass bounces after the camera ray, each chain ending in a shadow ray), Russian roulette
  at Mitsuba's default (rr_depth 5). `path` is used because Mitsuba's `direct` does not
  follow specular chains (no recursive mirror and glass), which is the core of Whitted;
  `path` additionally bounces off the diffuse plane (indirect diffuse), which raywave does
  not.
"""
import argparse
import ctypes.util
import json
import math
import os
import re
import statistics
import subprocess
import sys
import time
import tomllib

import numpy as np

PLANE_HALF = 1000  # even, so the checker's squares stay on the integer world grid


def llvm_path():
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    # LLVM 15 (Debian 12's default) aborts in Mitsuba 3.9's llvm variant ("Cannot select
    # fminimum"); Debian's libllvm19 works.
    for cand in ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", "/usr/lib/x86_64-linux-gnu/libLLVM-19.so.1"):
        if os.path.exists(cand):
            return cand
    found = ctypes.util.find_library("LLVM-19")
    if found:
        return found
    sys.exit("mitsuba_bench: libLLVM 19 not found (apt-get install libllvm19, or set DRJIT_LIBLLVM_PATH)")


os.environ["DRJIT_LIBLLVM_PATH"] = llvm_path()
import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

mi.set_variant("llvm_ad_rgb")
import flip_evaluator as flip  # noqa: E402


def vec3(v):
    return [float(x) for x in (v if isinstance(v, list) else [v, v, v])]


def background_envmap(bg, rows=512, cols=16):
    """Mitsuba envmap bitmap: row v looks at theta = pi v from +y, so d.y = cos(pi v)."""
    if isinstance(bg, dict):
        top, bottom = np.array(vec3(bg["top"])), np.array(vec3(bg["bottom"]))
    else:
        top = bottom = np.array(vec3(bg))
    v = (np.arange(rows) + 0.5) / rows
    t = 0.5 * (np.cos(np.pi * v) + 1.0)  # raywave: mix(bottom, top, 0.5 (d.y + 1))
    row = bottom[None, :] * (1 - t[:, None]) + top[None, :] * t[:, None]
    img = np.repeat(row[:, None, :], cols, axis=1).astype(np.float32)
    return {"type": "envmap", "bitmap": mi.Bitmap(img)}


def material_bsdf(m):
    if "ior" in m:
        return {"type": "dielectric", "int_ior": float(m["ior"]), "ext_ior": 1.0}
    if "mirror" in m:
        return {"type": "conductor", "specular_reflectance": {"type": "rgb", "value": vec3(m["mirror"])}}
    albedo = vec3(m.get("albedo", [0, 0, 0]))
    if "checker" in m:
        ck = m["checker"]
        if ck.get("space", "world") != "world":
            sys.exit("mitsuba_bench: only world-space checkers are translated")
        s = float(ck.get("scale", 1.0))
        # Rectangle uv in [0,1] spans 2 PLANE_HALF world units; Mitsuba's checkerboard has
        # 2x2 squares per uv unit and colour1 where (frac(u) > .5) != (frac(v) > .5). With
        # u' = PLANE_HALF s u, v' = PLANE_HALF s v + 1/2 (v runs along -z), colour1 falls where
        # floor(s x) + floor(s z) is odd, as raywave's checker colour does.
        to_uv = mi.ScalarTransform3f().translate([0.0, 0.5]).scale([PLANE_HALF * s, PLANE_HALF * s])
        refl = {"type": "checkerboard", "color0": {"type": "rgb", "value": albedo},
                "color1": {"type": "rgb", "value": vec3(ck["color"])}, "to_uv": to_uv}
    else:
        refl = {"type": "rgb", "value": albedo}
    return {"type": "diffuse", "reflectance": refl}


def mitsuba_scene(scene_path, width, height, spp, sky="emitter"):
    with open(scene_path, "rb") as f:
        sc = tomllib.load(f)
    cam, rs = sc["camera"], sc.get("render", {})
    depth = int(rs.get("max_depth", 5))
    mats = {m["name"]: material_bsdf(m) for m in sc.get("material", [])}
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": depth + 2},
        "sensor": {
            "type": "perspective",
            "fov": float(cam["fov"]),
            "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(origin=vec3(cam["eye"]), target=vec3(cam["look_at"]),
                                                       up=vec3(cam.get("up", [0, 1, 0]))),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
    }
    for i, s in enumerate(sc.get("sphere", [])):
        d[f"sphere{i}"] = {"type": "sphere", "center": vec3(s["center"]), "radius": float(s["radius"]),
                           "bsdf": mats[s["material"]]}
    for i, p in enumerate(sc.get("plane", [])):
        n = np.array(vec3(p["normal"]))
        if abs(n[0]) > 0 or abs(n[2]) > 0:
            sys.exit("mitsuba_bench: only horizontal planes are translated")
        y = vec3(p["point"])[1]
        angle = -90.0 if n[1] > 0 else 90.0  # the rectangle's +z normal onto the plane's
        d[f"plane{i}"] = {"type": "rectangle", "bsdf": mats[p["material"]],
                          "to_world": mi.ScalarTransform4f().translate([0, y, 0]).rotate([1, 0, 0], angle)
                          .scale([PLANE_HALF, PLANE_HALF, 1])}
    for i, l in enumerate(sc.get("light", [])):
        if l.get("type", "point") != "point":
            sys.exit("mitsuba_bench: only point lights are translated")
        d[f"light{i}"] = {"type": "point", "position": vec3(l["position"]),
                          "intensity": {"type": "rgb", "value": vec3(l["intensity"])}}
    if "environment" in rs:
        sys.exit("mitsuba_bench: environment images are not translated")
    if sky == "emitter":
        d["sky"] = background_envmap(rs.get("background", [0, 0, 0]))
    return mi.load_dict(d), depth, sc


def tonemap(linear):
    """raywave's PNG output: clamp to [0, 1], sRGB transfer curve, 8 bits."""
    c = np.clip(np.asarray(linear, dtype=np.float64)[..., :3], 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return (np.round(s * 255.0) / 255.0).astype(np.float32)


def save_png(ldr, path):
    mi.util.write_bitmap(path, mi.Bitmap((ldr * 255 + 0.5).astype(np.uint8)), write_async=False)


def flip_mean(ref, test):
    return float(flip.evaluate(ref, test, "LDR")[1])


def mitsuba_render(scene, spp, seed):
    t0 = time.perf_counter()
    img = mi.render(scene, spp=spp, seed=seed)
    dr.eval(img)
    dr.sync_thread()
    return time.perf_counter() - t0, np.array(img)


def raywave_render(raywave, scene_path, w, h, spp, out):
    cmd = [raywave, "render", scene_path, "--width", str(w), "--height", str(h), "--spp", str(spp), "-o", out]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        sys.exit(f"mitsuba_bench: {' '.join(cmd)} failed:\n{p.stdout}{p.stderr}")
    m = re.search(r"trace ([0-9.]+) ms", p.stdout + p.stderr)
    trace = float(m.group(1)) / 1000 if m else None
    return wall, trace, np.array(mi.Bitmap(out))


def loadavg():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="scenes/whitted.toml")
    ap.add_argument("--raywave", default="target/release/raywave")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--reps", type=int, default=1, help="timed renders per renderer and round")
    ap.add_argument("--ref-spp-mitsuba", type=int, default=1024)
    ap.add_argument("--ref-spp-raywave", type=int, default=256)
    ap.add_argument("--sky", choices=["emitter", "none"], default="emitter",
                    help="the background as an envmap emitter (which also lights the plane), or none "
                         "(escaping rays black, the plane lit by the point light alone)")
    ap.add_argument("--out", default="bench-out")
    a = ap.parse_args()

    imgdir, resdir = os.path.join(a.out, "whitted"), os.path.join(a.out, "results")
    os.makedirs(imgdir, exist_ok=True)
    os.makedirs(resdir, exist_ok=True)
    print(f"mitsuba {mi.__version__} (llvm_ad_rgb, {os.environ['DRJIT_LIBLLVM_PATH']}), drjit {dr.__version__}, "
          f"flip-evaluator, numpy {np.__version__}; load {loadavg()}", flush=True)

    t0 = time.perf_counter()
    scene, depth, _ = mitsuba_scene(a.scene, a.width, a.height, a.spp, a.sky)
    load_s = time.perf_counter() - t0
    jit_s, _ = mitsuba_render(scene, a.spp, seed=0)
    print(f"mitsuba: scene load {load_s:.2f} s, first render (JIT compile) {jit_s:.2f} s, "
          f"path max_depth {depth + 2}", flush=True)
    exr = os.path.join(imgdir, "raywave.exr")
    w0, _, _ = raywave_render(a.raywave, a.scene, a.width, a.height, a.spp, exr)
    print(f"raywave: untimed warm-up render {w0:.2f} s (shader caches)", flush=True)

    rw, rw_trace, mt, loads = [], [], [], []
    rw_img = mt_img = None
    seed = 1
    for r in range(1, a.rounds + 1):
        for _ in range(a.reps):
            wall, trace, rw_img = raywave_render(a.raywave, a.scene, a.width, a.height, a.spp, exr)
            rw.append(wall)
            rw_trace.append(trace)
        for _ in range(a.reps):
            t, mt_img = mitsuba_render(scene, a.spp, seed=seed)
            seed += 1
            mt.append(t)
        loads.append(loadavg())
        print(f"round {r}: raywave {' '.join(f'{x:.2f}' for x in rw[-a.reps:])} s, "
              f"mitsuba {' '.join(f'{x:.2f}' for x in mt[-a.reps:])} s, load {loads[-1]}", flush=True)

    t_ref = time.perf_counter()
    _, mt_ref = mitsuba_render(scene, a.ref_spp_mitsuba, seed=10_000)
    mt_ref_s = time.perf_counter() - t_ref
    rw_ref_wall, _, rw_ref = raywave_render(a.raywave, a.scene, a.width, a.height, a.ref_spp_raywave,
                                            os.path.join(imgdir, "raywave-ref.exr"))
    print(f"references: mitsuba {a.ref_spp_mitsuba} spp {mt_ref_s:.1f} s, "
          f"raywave {a.ref_spp_raywave} spp {rw_ref_wall:.1f} s", flush=True)

    ldr = {k: tonemap(v) for k, v in
           {"raywave": rw_img, "raywave-ref": rw_ref, "mitsuba": mt_img, "mitsuba-ref": mt_ref}.items()}
    for k, v in ldr.items():
        save_png(v, os.path.join(imgdir, f"{k}.png"))
    flip_rw = flip_mean(ldr["raywave-ref"], ldr["raywave"])
    flip_mt = flip_mean(ldr["mitsuba-ref"], ldr["mitsuba"])
    flip_cross = flip_mean(ldr["mitsuba-ref"], ldr["raywave-ref"])

    med_rw, med_mt = statistics.median(rw), statistics.median(mt)
    traces = [t for t in rw_trace if t is not None]
    res = {
        "scene": a.scene, "width": a.width, "height": a.height, "spp": a.spp,
        "rounds": a.rounds, "reps": a.reps, "raywave_max_depth": depth, "mitsuba_max_depth": depth + 2,
        "mitsuba_version": mi.__version__, "variant": "llvm_ad_rgb", "mitsuba_sky": a.sky,
        "libllvm": os.environ["DRJIT_LIBLLVM_PATH"],
        "raywave_wall_s": rw, "raywave_trace_s": rw_trace, "mitsuba_render_s": mt,
        "mitsuba_scene_load_s": load_s, "mitsuba_first_render_s": jit_s,
        "ref_spp_raywave": a.ref_spp_raywave, "ref_spp_mitsuba": a.ref_spp_mitsuba,
        "flip_raywave": flip_rw, "flip_mitsuba": flip_mt, "flip_refs_raywave_vs_mitsuba": flip_cross,
        "loadavg_per_round": loads, "cpu": cpu_name(), "nproc": os.cpu_count(),
    }
    with open(os.path.join(resdir, "whitted-mitsuba.json"), "w") as f:
        json.dump(res, f, indent=2)

    rng = lambda xs: f"{min(xs):.2f}-{max(xs):.2f}"  # noqa: E731
    n = len(rw)
    lines = [
        f"Whitted scene ({a.scene}), {a.width}x{a.height}, {a.spp} spp, {a.rounds} alternated rounds x "
        f"{a.reps} rep(s), medians (lowest-highest); FLIP (LDR, mean) of each renderer's {a.spp} spp image "
        f"against its own reference (raywave {a.ref_spp_raywave} spp, Mitsuba {a.ref_spp_mitsuba} spp).",
        "",
        "| renderer | spp | depth | median render s | min-max | FLIP vs own reference | raywave / Mitsuba time |",
        "|---|---|---|---|---|---|---|",
        f"| raywave (process wall) | {a.spp} | max_depth {depth} | {med_rw:.2f} | {rng(rw)} | {flip_rw:.4f} | "
        f"{med_rw / med_mt:.2f} |",
    ]
    if traces:
        lines.append(f"| raywave (its trace time) | {a.spp} | max_depth {depth} | {statistics.median(traces):.2f} | "
                     f"{rng(traces)} | | {statistics.median(traces) / med_mt:.2f} |")
    lines += [
        f"| Mitsuba {mi.__version__} llvm_ad_rgb, path, sky {a.sky} | {a.spp} | max_depth {depth + 2} | {med_mt:.2f} | "
        f"{rng(mt)} | {flip_mt:.4f} | 1 |",
        "",
        f"Mitsuba: first render (JIT compile) {jit_s:.2f} s, scene load {load_s:.2f} s, both excluded above. "
        f"FLIP between the two references (raywave's against Mitsuba's, the scenes' difference): {flip_cross:.4f}. "
        f"{n} timed renders each; load average (1, 5, 15 min) after each round: {'; '.join(loads)}.",
    ]
    table = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, "whitted.md"), "w") as f:
        f.write(table)
    print()
    print(table)


def cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "?"


if __name__ == "__main__":
    main()
