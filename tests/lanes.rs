//! lavapipe's SIMD lanes (host/gpu/lanes.rs): 8 for scenes with implicit surfaces or blobs,
//! 4 for the others, the user's LP_NATIVE_VECTOR_WIDTH over both; Mesa's shader cache kept
//! apart per width; the same image either way. Each render is a process of its own, as
//! the width is settled once per process. Times are benchmarks' business
//! (`raywave bench cold-start`, bench/lanes.sh).

mod common;

use std::path::Path;

/// `raywave render [scene]` at a small size with `env` (LP_NATIVE_VECTOR_WIDTH removed
/// unless given), Mesa's cache under `cache`; returns the PNG's pixels and the summary.
fn render(scene: Option<&str>, cache: &Path, env: &[(&str, &str)]) -> (image::RgbaImage, String) {
    let png = cache.join(format!("out-{}.png", std::process::id()));
    let mut cmd = common::raywave();
    cmd.arg("render");
    if let Some(s) = scene {
        cmd.arg(common::root().join("scenes").join(s));
    }
    cmd.args(["--width", "48", "--height", "32", "--spp", "1", "-o"]).arg(&png);
    cmd.env("XDG_CACHE_HOME", cache).env("MESA_SHADER_CACHE_DIR", cache.join("mesa"));
    cmd.env_remove("LP_NATIVE_VECTOR_WIDTH").env("RAYWAVE_NO_CACHE", "1");
    cmd.envs(env.iter().copied());
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(&png).unwrap().to_rgba8();
    std::fs::remove_file(&png).unwrap();
    (img, String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The vector width in the device name of a render summary ("... on llvmpipe (LLVM
/// 15.0.6, 128 bits)"), None on other devices.
fn bits(summary: &str) -> Option<u32> {
    let line = summary.lines().find(|l| l.starts_with("wrote "))?;
    let name = &line[line.find(" on ")? + 4..];
    if !name.starts_with("llvmpipe") {
        return None;
    }
    let before = name.rsplit_once(" bits")?.0;
    before.rsplit(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

/// Whether the default device is lavapipe: the widths are its alone.
fn on_lavapipe() -> bool {
    let out = common::raywave().arg("devices").output().unwrap();
    let listing = String::from_utf8_lossy(&out.stdout);
    let first = listing.lines().next().unwrap_or("");
    if !first.contains("llvmpipe") {
        eprintln!("skipped: the default device is not lavapipe ({first})");
        return false;
    }
    true
}

#[test]
fn root_finding_scenes_get_eight_lanes_and_the_others_four() {
    use raywave::render::cpu_lanes;
    assert_eq!(cpu_lanes(&raywave::scene::default_scene()), 4);
    for (name, lanes) in [
        ("mesh.toml", 4),
        ("instances.toml", 4),
        ("whitted.toml", 4),
        ("csg.toml", 4),
        ("shapes.toml", 4),
        ("implicit.toml", 8),
        ("blobs.toml", 8),
    ] {
        assert_eq!(cpu_lanes(&common::scene(name)), lanes, "{name}");
    }
    assert_eq!(cpu_lanes(&common::empty_scene()), 4);
}

#[test]
fn a_render_runs_on_its_scenes_lanes_unless_the_user_chose() {
    if !on_lavapipe() {
        return;
    }
    let dir = common::temp_dir("lanes");
    for (scene, want) in [(None, 128), (Some("whitted.toml"), 128), (Some("blobs.toml"), 256)] {
        let (_, s) = render(scene, &dir, &[]);
        assert_eq!(bits(&s), Some(want), "{scene:?}: {s}");
    }
    // The user's own value wins, either way.
    let (_, s) = render(None, &dir, &[("LP_NATIVE_VECTOR_WIDTH", "256")]);
    assert_eq!(bits(&s), Some(256), "{s}");
    let (_, s) = render(Some("blobs.toml"), &dir, &[("LP_NATIVE_VECTOR_WIDTH", "128")]);
    assert_eq!(bits(&s), Some(128), "{s}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// The major version of Mesa that the default device's driver names, if any.
fn mesa_major() -> Option<u32> {
    let out = common::raywave().arg("devices").output().unwrap();
    raywave::gpu::mesa_major(String::from_utf8_lossy(&out.stdout).lines().next()?)
}

#[test]
fn the_shader_cache_keeps_the_widths_apart() {
    if !on_lavapipe() || std::env::var("MESA_SHADER_CACHE_DISABLE").is_ok() {
        return;
    }
    // Mesa 22.3 (Debian 12's own) keys its cache on the shader after translation, which
    // the tag does not reach: the widths share its entries (docs/benchmarks.md).
    if mesa_major().is_none_or(|v| v < 25) {
        eprintln!("skipped: Mesa before 25 keys its shader cache without the module's tag");
        return;
    }
    let dir = common::temp_dir("lanes-cache");
    let size = || -> u64 { walk(&dir.join("mesa")) };
    fn walk(p: &Path) -> u64 {
        std::fs::read_dir(p)
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| if e.path().is_dir() { walk(&e.path()) } else { e.metadata().map_or(0, |m| m.len()) })
                    .sum()
            })
            .unwrap_or(0)
    }
    let four = [("LP_NATIVE_VECTOR_WIDTH", "128")];
    let eight = [("LP_NATIVE_VECTOR_WIDTH", "256")];
    render(None, &dir, &four);
    let after_four = size();
    assert!(after_four > 0, "Mesa's cache stayed empty");
    // The same width again finds its code: nothing is added.
    render(None, &dir, &four);
    assert_eq!(size(), after_four, "a second run at 4 lanes compiled again");
    // The other width does not find the 4-lane code: its own is compiled and added.
    render(None, &dir, &eight);
    let after_eight = size();
    assert!(after_eight > after_four, "8 lanes found 4-lane code in Mesa's cache");
    render(None, &dir, &eight);
    assert_eq!(size(), after_eight, "a second run at 8 lanes compiled again");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_image_is_the_same_on_four_and_eight_lanes() {
    if !on_lavapipe() {
        return;
    }
    let dir = common::temp_dir("lanes-image");
    for scene in [None, Some("whitted.toml"), Some("textured.toml")] {
        let (four, _) = render(scene, &dir, &[("LP_NATIVE_VECTOR_WIDTH", "128")]);
        let (eight, _) = render(scene, &dir, &[("LP_NATIVE_VECTOR_WIDTH", "256")]);
        assert_eq!(four.dimensions(), eight.dimensions());
        // The arithmetic is the same per lane; allow a step of rounding in a few pixels.
        let differ = four.pixels().zip(eight.pixels()).filter(|(a, b)| a != b).count();
        let most = four.pixels().zip(eight.pixels()).flat_map(|(a, b)| (0..4).map(move |c| a[c].abs_diff(b[c]))).max();
        assert!(
            most <= Some(1) && differ * 1000 <= four.len() / 4,
            "{scene:?}: {differ} pixels differ, by up to {most:?}"
        );
    }
    std::fs::remove_dir_all(dir).unwrap();
}
