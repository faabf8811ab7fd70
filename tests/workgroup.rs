//! The workgroup size (`[render] workgroup_size`, `--workgroup-size`) changes how the
//! kernels are dispatched, never what they compute: every size renders the same image,
//! and the compaction's scans (mirror rays) hold at sizes below and above the default.
//! (1024 works too, but lavapipe takes minutes to compile a 1024-thread compaction.)

mod common;

use raywave::render::{RenderOptions, Renderer};

#[test]
fn every_workgroup_size_renders_the_same_image() {
    let ctx = common::context();
    let mut scene = common::scene("mirror_spheres.toml");
    let options = RenderOptions { width: 80, height: 60, spp: 1, ..RenderOptions::from_scene(&scene) };
    let (reference, _) = Renderer::new(&ctx, &scene, Default::default()).unwrap().render(&options).unwrap();
    assert!(reference.pixels.iter().any(|p| p[0] > 0.0), "the scene is lit");
    for size in [8, 256] {
        scene.settings.workgroup_size = size;
        let (image, stats) = Renderer::new(&ctx, &scene, Default::default()).unwrap().render(&options).unwrap();
        assert!(stats.rays > (80 * 60) as u64, "secondary rays were compacted and traced");
        let differ = reference.pixels.iter().zip(&image.pixels).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "workgroup_size {size}: {differ} pixels differ from 64");
    }
    common::assert_no_validation_errors();
}

#[test]
fn command_line_checks_the_workgroup_size() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_raywave"))
        .args(["render", "--workgroup-size", "96", "-o"])
        .arg(std::env::temp_dir().join("raywave-workgroup-96.png"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("workgroup_size must be a power of two from 1 to 1024, got 96"), "{err}");
}
