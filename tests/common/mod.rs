//! Shared helpers of the GPU tests: a device context, the validation check, golden images.
#![allow(dead_code)]

use raywave::gpu::{validation_error_count, Context, ContextOptions};
use raywave::output::Image;
use std::path::{Path, PathBuf};

/// A context on the default device. Validation follows RAYWAVE_VALIDATION (on in CI).
pub fn context() -> Context {
    let ctx = Context::new(&ContextOptions::default()).expect("a Vulkan device (run ci/setup.sh)");
    if std::env::var("RAYWAVE_VALIDATION").is_ok_and(|v| v == "1") {
        assert!(ctx.validation_enabled(), "RAYWAVE_VALIDATION=1 but the layer is not on");
    }
    ctx
}

/// Fails the calling test if the validation layer reported any error in this process.
pub fn assert_no_validation_errors() {
    assert_eq!(validation_error_count(), 0, "the Vulkan validation layer reported errors (see stderr)");
}

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn scene(name: &str) -> raywave::scene::Scene {
    raywave::scene::load_scene(&root().join("scenes").join(name)).expect("example scene loads")
}

/// Compare an image with `tests/golden/NAME.png` by NVIDIA FLIP (mean error at most
/// `threshold`). RAYWAVE_BLESS=1 rewrites the reference instead. On failure writes
/// `NAME-actual.png` and `NAME-difference.png` (FLIP error map) beside the reference.
pub fn assert_golden(name: &str, image: &Image, threshold: f32) {
    let dir = root().join("tests").join("golden");
    let reference = dir.join(format!("{name}.png"));
    let actual = raywave::output::to_srgb8(image);
    if std::env::var("RAYWAVE_BLESS").is_ok_and(|v| v == "1") {
        raywave::output::save(image, &reference).unwrap();
        eprintln!("blessed {}", reference.display());
        return;
    }
    let expected = image::open(&reference)
        .unwrap_or_else(|e| panic!("{}: {e} (RAYWAVE_BLESS=1 creates it)", reference.display()))
        .to_rgb8();
    assert_eq!((expected.width(), expected.height()), (image.width, image.height), "{name}: size differs");
    let ref_flip = nv_flip::FlipImageRgb8::with_data(image.width, image.height, expected.as_raw());
    let test_flip = nv_flip::FlipImageRgb8::with_data(image.width, image.height, &actual);
    let error = nv_flip::flip(ref_flip, test_flip, nv_flip::DEFAULT_PIXELS_PER_DEGREE);
    let mean = nv_flip::FlipPool::from_image(&error).mean();
    eprintln!("{name}: FLIP mean {mean:.5} (threshold {threshold})");
    if mean > threshold {
        raywave::output::save(image, &with_suffix(&reference, "actual")).unwrap();
        let map = error.apply_color_lut(&nv_flip::magma_lut());
        image::RgbImage::from_raw(image.width, image.height, map.to_vec())
            .unwrap()
            .save(with_suffix(&reference, "difference"))
            .unwrap();
        panic!("{name}: FLIP mean {mean:.5} exceeds {threshold}; see {name}-actual.png and {name}-difference.png");
    }
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().unwrap().to_string_lossy();
    path.with_file_name(format!("{stem}-{suffix}.png"))
}
