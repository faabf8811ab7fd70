//! Adaptive sampling (`[render] sampling = "adaptive"`, `--sampling adaptive`): a flat
//! image gets the first pass only, an edge the most samples; a pixel that ends with n
//! samples holds the uniform render's samples 0..n-1 (none lost, none twice), whatever
//! the tiles; the same image and sample counts on every run and workgroup size; the
//! command line's checks, sample map and `--target-flip`.

mod common;

use raywave::output::Image;
use raywave::render::{RenderOptions, Renderer};
use raywave::scene::{Sampling, Scene};

/// A mirror sphere reflecting a constant background: a flat disc of 0.4 on 0.8, no noise
/// but at its edge.
fn disc_scene() -> Scene {
    let src = "[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov = 30\nwidth = 40\nheight = 30\n\
               [render]\nbackground = [0.8, 0.8, 0.8]\nmax_depth = 1\n\
               [[material]]\nname = \"m\"\nalbedo = [0, 0, 0]\nmirror = [0.5, 0.5, 0.5]\n\
               [[sphere]]\ncenter = [0, 0, 0]\nradius = 0.8\nmaterial = \"m\"\n";
    raywave::scene::parse_scene(src, std::path::Path::new("disc.toml")).unwrap()
}

fn adaptive(scene: &Scene, first: u32, most: u32, target_error: f32) -> RenderOptions {
    RenderOptions {
        spp: first,
        sampling: Sampling::Adaptive,
        target_error,
        max_spp: most,
        ..RenderOptions::from_scene(scene)
    }
}

fn render(renderer: &mut Renderer, options: &RenderOptions) -> (Image, Vec<u32>, u64) {
    let (image, stats) = renderer.render(options).unwrap();
    let counts = renderer.sample_counts().expect("an adaptive render has sample counts").to_vec();
    (image, counts, stats.samples)
}

#[test]
fn a_flat_image_gets_the_first_pass_only() {
    let ctx = common::context();
    let mut scene = common::empty_scene();
    (scene.camera.width, scene.camera.height) = (32, 24);
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let (image, counts, samples) = render(&mut renderer, &adaptive(&scene, 2, 32, 1e-6));
    assert!(counts.iter().all(|&n| n == 2), "{counts:?}");
    assert_eq!(samples, 32 * 24 * 2);
    let uniform = RenderOptions { spp: 2, ..RenderOptions::from_scene(&scene) };
    let (reference, _) = renderer.render(&uniform).unwrap();
    assert_eq!(image.pixels, reference.pixels);
    assert!(renderer.sample_counts().is_none(), "a uniform render has none");
    common::assert_no_validation_errors();
}

#[test]
fn an_edge_gets_the_most_samples_and_flat_parts_the_first_pass() {
    let ctx = common::context();
    let scene = disc_scene();
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let (image, counts, _) = render(&mut renderer, &adaptive(&scene, 1, 16, 0.01));
    let (w, h) = (40i64, 30i64);
    let value = |x: i64, y: i64| image.pixels[(y * w + x) as usize][0];
    let (mut edges, mut flat) = (0, 0);
    for y in 0..h {
        for x in 0..w {
            let v = value(x, y);
            let n = counts[(y * w + x) as usize];
            if v > 0.41 && v < 0.79 {
                // Partly covered: on the edge.
                assert_eq!(n, 16, "edge pixel ({x}, {y}) = {v} got {n} samples");
                edges += 1;
            }
            let neighbours = (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (x + dx, y + dy)));
            let same = neighbours.filter(|&(a, b)| a >= 0 && b >= 0 && a < w && b < h).all(|(a, b)| value(a, b) == v);
            if same && (v == 0.4 || v == 0.8) {
                assert_eq!(n, 1, "flat pixel ({x}, {y}) got {n} samples");
                flat += 1;
            }
        }
    }
    assert!(edges > 20 && flat > 400, "{edges} edge pixels, {flat} flat ones");
    common::assert_no_validation_errors();
}

/// Every pixel against the uniform render at its own sample count: the same samples,
/// summed in the same order but for where a pass's ray tree is split into chunks.
fn assert_uniform_samples(renderer: &mut Renderer, scene: &Scene, options: &RenderOptions) {
    let (image, counts, samples) = render(renderer, options);
    assert_eq!(samples, counts.iter().map(|&n| n as u64).sum::<u64>(), "every sample counted once");
    let mut seen = 0;
    for n in [1, 2, 4, 8] {
        let uniform = RenderOptions { spp: n, ..RenderOptions::from_scene(scene) };
        let (reference, _) = renderer.render(&uniform).unwrap();
        for (i, _) in counts.iter().enumerate().filter(|(_, &c)| c == n) {
            let (a, b) = (image.pixels[i], reference.pixels[i]);
            assert!(
                (0..3).all(|c| (a[c] - b[c]).abs() <= 1e-5 * b[c].abs().max(1.0)),
                "pixel {i}: {a:?} against {b:?} at {n} spp"
            );
            seen += 1;
        }
    }
    assert_eq!(seen, counts.len(), "every count is a round's: 1, 2, 4 or 8");
    assert!(counts.contains(&1) && counts.contains(&8), "both ends reached");
}

#[test]
fn pixels_hold_the_uniform_renders_samples_whatever_the_tiles() {
    let ctx = common::context();
    let scene = common::scene("whitted.toml");
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let base = RenderOptions { width: 48, height: 36, ..adaptive(&scene, 1, 8, 0.05) };
    let mut uniform_scene = scene.clone();
    (uniform_scene.camera.width, uniform_scene.camera.height) = (48, 36);
    assert_uniform_samples(&mut renderer, &uniform_scene, &base);
    // Tiles of 100 pixels: rounds per tile, neighbours within the tile.
    assert_uniform_samples(&mut renderer, &uniform_scene, &RenderOptions { tile_pixels: 100, ..base.clone() });
    common::assert_no_validation_errors();
}

#[test]
fn the_same_image_and_counts_on_every_run_and_workgroup_size() {
    let ctx = common::context();
    let mut scene = common::scene("whitted.toml");
    let options = RenderOptions { width: 48, height: 36, ..adaptive(&scene, 1, 16, 0.03) };
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let run = |renderer: &mut Renderer| {
        let (image, counts, samples) = render(renderer, &options);
        (image.pixels, counts, samples)
    };
    let first = run(&mut renderer);
    assert!(run(&mut renderer) == first, "a second run");
    assert!(first.1.contains(&1) && first.1.contains(&16));
    for size in [8, 256] {
        scene.settings.workgroup_size = size;
        let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
        assert!(run(&mut renderer) == first, "workgroup size {size}");
    }
    common::assert_no_validation_errors();
}

#[test]
fn bad_settings_are_errors_before_any_work() {
    let scene = disc_scene();
    let e = |o: RenderOptions| o.check().unwrap_err().to_string();
    assert_eq!(e(adaptive(&scene, 1, 16, 0.0)), "target_error must be a finite number > 0, got 0");
    assert_eq!(e(adaptive(&scene, 1, 16, f32::NAN)), "target_error must be a finite number > 0, got NaN");
    assert_eq!(e(adaptive(&scene, 8, 4, 0.1)), "max_spp must be at least spp (the first pass, 8), got 4");
    let cli = |args: &[&str]| {
        let out = common::raywave()
            .args(["render", "-o"])
            .arg(common::temp_dir("bad").join("x.png"))
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    assert!(cli(&["--target-error", "-1"]).contains("target_error must be a finite number > 0, got -1"));
    assert!(cli(&["--target-error", "inf"]).contains("target_error must be a finite number > 0, got inf"));
    assert!(cli(&["--spp", "8", "--max-spp", "4"]).contains("max_spp must be at least spp (the first pass, 8), got 4"));
    assert!(cli(&["--sampling", "uniform", "--max-spp", "4"]).contains("need --sampling adaptive"));
    assert!(cli(&["--target-flip", "0"]).contains("must be in (0, 1), got 0"));
    assert!(cli(&["--sampling", "adaptive", "--sample-map", "m.exr"]).contains("write a .png"));
}

#[test]
fn command_line_target_flip_and_sample_map() {
    let dir = common::temp_dir("cli");
    let scene = common::root().join("scenes/whitted.toml");
    let out = common::raywave()
        .arg("render")
        .arg(&scene)
        .args(["--width", "64", "--height", "48", "--spp", "1", "--max-spp", "8", "--target-flip", "0.1"])
        .arg("-o")
        .arg(dir.join("w.png"))
        .arg("--sample-map")
        .arg(dir.join("map.png"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("target FLIP 0.1: chose target error"), "{stdout}");
    assert!(stdout.contains("adaptive sampling: target error"), "{stdout}");
    let map = image::open(dir.join("map.png")).unwrap().to_luma8();
    assert_eq!(map.dimensions(), (64, 48));
    assert!(map.pixels().any(|p| p[0] == 0) && map.pixels().any(|p| p[0] == 255), "first pass and most both shown");
}
