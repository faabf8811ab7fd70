//! The kernels a cold render dispatches after its largest are compiled on a second
//! device meanwhile (host/gpu/warmup.rs). Only the time may change: the image is the same
//! byte for byte with the warm-up on and off, with Mesa's cache off (no warm-up then), and
//! with the caches warm (no warm-up either). Times are benchmarks' business
//! (`raywave bench cold-start`).

mod common;

use std::path::Path;

/// `raywave render` of the default scene with fresh caches under `cache`; returns the PNG
/// and the summary.
fn render(cache: &Path, png: &Path, env: &[(&str, &str)]) -> (Vec<u8>, String) {
    let mut cmd = common::raywave();
    cmd.args(["render", "--width", "96", "--height", "64", "--spp", "2", "-o"]).arg(png);
    cmd.env("XDG_CACHE_HOME", cache).env("MESA_SHADER_CACHE_DIR", cache.join("mesa"));
    for var in ["RAYWAVE_NO_CACHE", "RAYWAVE_PARALLEL_COMPILE", "MESA_SHADER_CACHE_DISABLE"] {
        cmd.env_remove(var);
    }
    cmd.envs(env.iter().copied());
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    (std::fs::read(png).unwrap(), String::from_utf8_lossy(&out.stdout).into_owned())
}

#[test]
fn the_image_is_the_same_whoever_compiles() {
    let dir = common::temp_dir("parallel-compile");
    let png = dir.join("x.png");
    let handed = |summary: &str| summary.lines().any(|l| l.contains("handed to a second device"));
    let (serial, s) = render(&dir.join("a"), &png, &[("RAYWAVE_NO_CACHE", "1"), ("RAYWAVE_PARALLEL_COMPILE", "0")]);
    assert!(!handed(&s), "{s}");
    let (parallel, s) = render(&dir.join("b"), &png, &[("RAYWAVE_NO_CACHE", "1")]);
    // lavapipe of Mesa 24 or later (what the device under test is, not this test's env).
    let eligible = std::env::var("MESA_SHADER_CACHE_DISABLE").is_err()
        && std::env::var("RAYWAVE_PARALLEL_COMPILE").is_err()
        && raywave::gpu::warm_up_helps(&common::context());
    if eligible {
        // The default scene: generate and intersect here, shade and accumulate there.
        let line = s.lines().find(|l| l.contains("handed to a second device")).unwrap_or_else(|| panic!("{s}"));
        assert!(line.contains("Shade::shade") && line.contains("Accumulate::accumulate"), "{line}");
        assert!(!line.contains("Intersect::intersect") && !line.contains("Generate::generate"), "{line}");
    } else {
        assert!(!handed(&s), "no warm-up on this device: {s}");
    }
    assert!(parallel == serial, "the warm-up changed the image");
    let (mesa_off, s) =
        render(&dir.join("c"), &png, &[("RAYWAVE_NO_CACHE", "1"), ("MESA_SHADER_CACHE_DISABLE", "true")]);
    assert!(!handed(&s), "no warm-up without Mesa's cache: {s}");
    assert!(mesa_off == serial);
    // raywave's caches filled by a first run: the second hands nothing over.
    let warm = dir.join("d");
    render(&warm, &png, &[]);
    let (again, s) = render(&warm, &png, &[]);
    assert!(!handed(&s), "no warm-up with the caches warm: {s}");
    assert!(again == serial);
    std::fs::remove_dir_all(dir).unwrap();
}
