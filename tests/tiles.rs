//! A render cut into tiles is the whole render, bit for bit: tiles render with the pixels'
//! places in the whole image (the sample hash's pixel index), and no sum depends on where
//! tiles and queue chunks fall. Also the command line's units of work: `render --tile`
//! parts merged by `raywave merge` (PNG byte for byte as `render -o x.png`, and refusals),
//! `render --frames` along a `[[camera_key]]` path, and `query --range`.

mod common;

use common::{raywave, temp_dir};
use raywave::output::Image;
use raywave::parts::{decode_part, encode_part, merge, Part, PartInfo};
use raywave::render::{Region, RenderOptions, Renderer};
use raywave::scene::Scene;
use std::path::Path;

/// Bits of every channel of every pixel.
fn bits(image: &Image) -> Vec<u32> {
    image.pixels.iter().flatten().map(|v| v.to_bits()).collect()
}

/// The whole render, then the image assembled from `tiles` each rendered alone; both must
/// agree bit for bit.
fn assert_tiles_equal_whole(scene: &Scene, options: &RenderOptions, tiles: &[Region], what: &str) {
    let ctx = common::context();
    let mut renderer = Renderer::new(&ctx, scene, options.preset).unwrap();
    let (whole, _) = renderer.render(options).unwrap();
    let mut merged = vec![[f32::NAN; 3]; whole.pixels.len()];
    for &tile in tiles {
        let (part, _) = renderer.render(&RenderOptions { region: Some(tile), ..options.clone() }).unwrap();
        assert_eq!((part.width, part.height), (tile.width, tile.height));
        for y in 0..tile.height {
            for x in 0..tile.width {
                merged[((tile.y + y) * options.width + tile.x + x) as usize] = part.get(x, y);
            }
        }
    }
    let merged = Image { width: whole.width, height: whole.height, pixels: merged };
    let (a, b) = (bits(&whole), bits(&merged));
    if let Some(i) = a.iter().zip(&b).position(|(p, q)| p != q) {
        let p = i / 3;
        panic!(
            "{what}: pixel ({}, {}) differs: whole {:?}, tiles {:?}",
            p as u32 % whole.width,
            p as u32 / whole.width,
            whole.pixels[p],
            merged.pixels[p]
        );
    }
    common::assert_no_validation_errors();
}

/// Tiles of `tw` x `th` over a w x h image, the last row and column ragged.
fn grid(w: u32, h: u32, tw: u32, th: u32) -> Vec<Region> {
    let mut tiles = Vec::new();
    for y in (0..h).step_by(th as usize) {
        for x in (0..w).step_by(tw as usize) {
            tiles.push(Region { x, y, width: tw.min(w - x), height: th.min(h - y) });
        }
    }
    tiles
}

fn options(scene: &Scene, width: u32, height: u32, spp: u32) -> RenderOptions {
    RenderOptions { width, height, spp, ..RenderOptions::from_scene(scene) }
}

#[test]
fn whitted_glass_and_mirror_tiles_equal_the_whole_render() {
    // Glass and mirror recursion (depth 5), 3 spp, jittered.
    let scene = common::scene("whitted.toml");
    let o = options(&scene, 37, 29, 3);
    assert_tiles_equal_whole(&scene, &o, &grid(37, 29, 16, 16), "16x16 tiles, ragged edges");
    assert_tiles_equal_whole(&scene, &o, &grid(37, 29, 37, 1), "rows");
    assert_tiles_equal_whole(&scene, &o, &grid(37, 29, 5, 7), "5x7 tiles");
    // 1-pixel tiles over a corner and the middle, and the rest as one ragged band each.
    let mut tiles = grid(3, 3, 1, 1);
    tiles.extend([
        Region { x: 3, y: 0, width: 34, height: 3 },
        Region { x: 0, y: 3, width: 37, height: 11 },
        Region { x: 0, y: 14, width: 18, height: 15 },
        Region { x: 18, y: 14, width: 1, height: 1 },
        Region { x: 19, y: 14, width: 18, height: 1 },
        Region { x: 18, y: 15, width: 19, height: 14 },
    ]);
    assert_tiles_equal_whole(&scene, &o, &tiles, "1-pixel tiles and bands");
}

#[test]
fn tiles_equal_the_whole_render_on_the_default_and_glass_scenes() {
    let scene = raywave::scene::default_scene();
    let o = options(&scene, 40, 30, 2);
    assert_tiles_equal_whole(&scene, &o, &grid(40, 30, 9, 8), "default scene, 9x8 tiles");
    // Nested glass, deep trees: a pixel's rays at a level span many queue chunks.
    let scene = common::scene("glass_spheres.toml");
    let o = RenderOptions { max_depth: 8, min_weight: 0.0, ..options(&scene, 24, 20, 2) };
    assert_tiles_equal_whole(&scene, &o, &grid(24, 20, 7, 3), "glass spheres, depth 8, 7x3 tiles");
    // Small queue chunks in the whole render too: the chunking changes nothing.
    let small = RenderOptions { tile_pixels: 16, ..o.clone() };
    assert_tiles_equal_whole(&scene, &small, &grid(24, 20, 24, 20), "16-pixel queue tiles");
}

#[test]
fn a_tile_outside_the_image_is_an_error_before_any_work() {
    let scene = common::scene("spheres.toml");
    let o = RenderOptions { region: Some(Region { x: 30, y: 0, width: 11, height: 4 }), ..options(&scene, 40, 30, 1) };
    let e = o.check().unwrap_err().to_string();
    assert_eq!(e, "the tile 30,0,11,4 (X,Y,W,H) is not inside the 40x30 image: it must have pixels and end within it");
    let empty = RenderOptions { region: Some(Region { x: 0, y: 0, width: 0, height: 4 }), ..o };
    assert!(empty.check().is_err());
}

/// Run the command line; returns (exit code, stderr).
fn run(args: &[&std::ffi::OsStr]) -> (Option<i32>, String) {
    let r = raywave().args(args).output().unwrap();
    (r.status.code(), String::from_utf8_lossy(&r.stderr).into_owned())
}

macro_rules! args {
    ($($a:expr),* $(,)?) => { &[$(std::ffi::OsStr::new(&$a)),*] };
}

#[test]
fn merged_tile_parts_equal_the_whole_render_byte_for_byte() {
    let dir = temp_dir("merge");
    let scene = common::root().join("scenes/whitted.toml");
    let scene = scene.to_str().unwrap();
    let d = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let common_args = ["--width", "30", "--height", "20", "--spp", "2", "--quiet"];
    let render = |extra: &[String]| {
        let mut a: Vec<String> = vec!["render".into(), scene.into()];
        a.extend(common_args.iter().map(|s| s.to_string()));
        a.extend(extra.iter().cloned());
        let r = raywave().args(&a).output().unwrap();
        assert!(r.status.success(), "{a:?}: {}", String::from_utf8_lossy(&r.stderr));
    };
    render(&["-o".into(), d("whole.png")]);
    render(&["-o".into(), d("whole.exr")]);
    let tiles = grid(30, 20, 16, 16);
    let mut parts = Vec::new();
    for (i, t) in tiles.iter().enumerate() {
        let part = d(&format!("part{i}.exr"));
        render(&["--tile".into(), t.to_string(), "-o".into(), part.clone()]);
        parts.push(part);
    }
    for out in ["merged.png", "merged.exr"] {
        let mut a = vec!["merge".to_string()];
        a.extend(parts.iter().cloned());
        a.extend(["-o".into(), d(out)]);
        let r = raywave().args(&a).output().unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    assert_eq!(std::fs::read(d("merged.png")).unwrap(), std::fs::read(d("whole.png")).unwrap(), "PNG bytes");
    assert_eq!(std::fs::read(d("merged.exr")).unwrap(), std::fs::read(d("whole.exr")).unwrap(), "EXR bytes");

    // A missing part, an overlapping part and a part of other settings: exit 2, nothing written.
    let out = d("bad.png");
    let (code, e) = run(args!["merge", parts[0], parts[1], parts[2], "-o", out]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("a part is missing") && e.contains("pixel (16, 16)"), "{e}");
    let mut a: Vec<String> = vec!["merge".into()];
    a.extend(parts.iter().cloned());
    a.push(parts[0].clone());
    a.extend(["-o".into(), out.clone()]);
    let r = raywave().args(&a).output().unwrap();
    let e = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{e}");
    assert!(e.contains("overlap"), "{e}");
    let other = d("other.exr");
    let r = raywave()
        .args([
            "render",
            scene,
            "--width",
            "30",
            "--height",
            "20",
            "--spp",
            "3",
            "--quiet",
            "--tile",
            "0,16,16,4",
            "-o",
        ])
        .arg(&other)
        .output()
        .unwrap();
    assert!(r.status.success());
    let (code, e) = run(args!["merge", parts[0], parts[1], parts[2], parts[3], other, "-o", out]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("different scenes or settings") && e.contains("spp=3") && e.contains("spp=2"), "{e}");
    let (code, e) = run(args!["merge", d("whole.exr"), "-o", out]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("not a tile part"), "{e}");
    let (code, e) = run(args!["render", scene, "--tile", "0,0,4,4", "-o", out]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("a tile part is an EXR file"), "{e}");
    assert!(!std::path::Path::new(&out).exists(), "no output of a refused merge");
    let left = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains("raywave-tmp"))
        .count();
    assert_eq!(left, 0, "no temporary files left");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn frames_follow_the_camera_keys() {
    let dir = temp_dir("frames");
    let scene = dir.join("path.toml");
    let base = std::fs::read_to_string(common::root().join("scenes/spheres.toml")).unwrap();
    let keys = "\n[[camera_key]]\nframe = 0\neye = [0, 2.5, 8]\nlook_at = [0, 0.8, 0]\n\n\
                [[camera_key]]\nframe = 4\neye = [4, 2.5, 6]\nlook_at = [0, 1.2, 0]\nfov = 30\n";
    std::fs::write(&scene, format!("{base}{keys}")).unwrap();
    let pattern = dir.join("frame_{:04}.png");
    let r = raywave()
        .arg("render")
        .arg(&scene)
        .args(["--width", "32", "--height", "24", "--spp", "1", "--quiet", "--frames", "0..6", "-o"])
        .arg(&pattern)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let frame = |i: u32| std::fs::read(dir.join(format!("frame_{i:04}.png"))).unwrap();
    assert_ne!(frame(0), frame(1), "the camera moves");
    assert_eq!(frame(4), frame(5), "held after the last key");
    // Frame 2, half way: the camera of a scene whose [camera] is the interpolated one.
    let loaded = raywave::scene::load_scene(&scene).unwrap();
    let c = loaded.camera_at_frame(2).unwrap();
    assert_eq!(
        (c.eye, c.look_at, c.vfov_degrees),
        (glam::Vec3::new(2.0, 2.5, 7.0), glam::Vec3::new(0.0, 1.0, 0.0), 37.5)
    );
    let mid = dir.join("mid.toml");
    let fixed =
        base.replace("eye = [0, 2.5, 8]", "eye = [2, 2.5, 7]").replace("look_at = [0, 0.8, 0]", "look_at = [0, 1, 0]");
    assert_ne!(fixed, base);
    std::fs::write(&mid, fixed.replace("fov = 45", "fov = 37.5")).unwrap();
    let r = raywave()
        .arg("render")
        .arg(&mid)
        .args(["--width", "32", "--height", "24", "--spp", "1", "--quiet", "-o"])
        .arg(dir.join("mid.png"))
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(frame(2), std::fs::read(dir.join("mid.png")).unwrap(), "frame 2 is the camera half way");
    // Errors: no keys, keys out of order (located), a pattern without the frame number.
    let (code, e) =
        run(args!["render", common::root().join("scenes/spheres.toml"), "--frames", "0..2", "-o", dir.join("f{}.png")]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("no [[camera_key]]"), "{e}");
    let (code, e) = run(args!["render", scene, "--frames", "0..2", "-o", dir.join("f.png")]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("{:04}"), "{e}");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, format!("{base}{}", keys.replace("frame = 4", "frame = 0"))).unwrap();
    let e = raywave::scene::load_scene(&bad).unwrap_err().to_string();
    assert!(e.contains("increasing frame order"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_query_range_equals_those_rows_of_the_whole_query() {
    let dir = temp_dir("range");
    let rays = dir.join("rays.csv");
    let mut text = String::from("ox,oy,oz,dx,dy,dz\n");
    for i in 0..50 {
        let a = i as f32 * 0.13;
        text.push_str(&format!("0,2.5,8,{},{},-1\n", a.sin() * 0.4, a.cos() * 0.3 - 0.2));
    }
    std::fs::write(&rays, text).unwrap();
    let scene = common::root().join("scenes/spheres.toml");
    let query = |out: &str, range: Option<&str>| {
        let mut c = raywave();
        c.arg("query").arg(&scene).arg("--rays").arg(&rays).arg("--out").arg(dir.join(out));
        if let Some(r) = range {
            c.args(["--range", r]);
        }
        let r = c.output().unwrap();
        (r.status.code(), String::from_utf8_lossy(&r.stderr).into_owned())
    };
    assert_eq!(query("all.csv", None).0, Some(0));
    assert_eq!(query("part.csv", Some("17,20")).0, Some(0));
    let all = std::fs::read_to_string(dir.join("all.csv")).unwrap();
    let part = std::fs::read_to_string(dir.join("part.csv")).unwrap();
    let (mut all, mut part) = (all.lines(), part.lines());
    let header = all.next().unwrap();
    assert_eq!(part.next(), Some(header));
    let all: Vec<&str> = all.collect();
    assert_eq!(part.collect::<Vec<_>>(), all[17..37]);
    let (code, e) = query("bad.csv", Some("40,11"));
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("reaches past the 50 rays"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

// The part files and the merge's checks, without a device.

fn part_of(name: &str, tile: Region, key: u64) -> Part {
    let pixels = (0..tile.pixels()).map(|i| [i as f32, tile.x as f32, tile.y as f32 + 0.5]).collect();
    let info = PartInfo { tile, width: 5, height: 3, key, settings: "spp=1".into() };
    Part { path: name.into(), info, image: Image { width: tile.width, height: tile.height, pixels } }
}

fn rect(x: u32, y: u32, width: u32, height: u32) -> Region {
    Region { x, y, width, height }
}

#[test]
fn parts_round_trip_through_exr_bit_for_bit() {
    let mut p = part_of("a.exr", rect(1, 1, 3, 2), 0xfeed_beef_0123_4567);
    p.image.pixels[2] = [f32::MIN_POSITIVE / 4.0, 1e30, -0.0];
    let bytes = encode_part(&p.image, &p.info).unwrap();
    let (info, image) = decode_part(&bytes, Path::new("a.exr")).unwrap();
    assert_eq!(info, p.info);
    let bits = |i: &Image| i.pixels.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&image), bits(&p.image));
}

#[test]
fn merge_places_tiles_and_refuses_overlaps_gaps_and_foreign_parts() {
    let tiles = [rect(0, 0, 2, 2), rect(2, 0, 3, 2), rect(0, 2, 5, 1)];
    let parts: Vec<Part> = tiles.iter().enumerate().map(|(i, t)| part_of(&format!("p{i}.exr"), *t, 7)).collect();
    let image = merge(&parts).unwrap();
    assert_eq!((image.width, image.height), (5, 3));
    assert_eq!(image.get(3, 1), parts[1].image.get(1, 1));
    assert_eq!(image.get(4, 2), parts[2].image.get(4, 0));
    let e = |parts: &[Part]| merge(parts).unwrap_err().to_string();
    let gap = e(&parts[..2]);
    assert!(gap.contains("cover 10 of the 5x3 image's 15 pixels: pixel (0, 2)"), "{gap}");
    let mut over: Vec<Part> = tiles.iter().enumerate().map(|(i, t)| part_of(&format!("p{i}.exr"), *t, 7)).collect();
    over.push(part_of("x.exr", rect(1, 1, 1, 1), 7));
    let overlap = e(&over);
    assert!(overlap.contains("p0.exr (tile 0,0,2,2) and x.exr (tile 1,1,1,1) overlap"), "{overlap}");
    let mut foreign: Vec<Part> = tiles.iter().enumerate().map(|(i, t)| part_of(&format!("p{i}.exr"), *t, 7)).collect();
    foreign[2].info.key = 8;
    assert!(e(&foreign).contains("p2.exr and p0.exr come from different scenes or settings"));
    assert_eq!(e(&[]), "no parts to merge");
}
