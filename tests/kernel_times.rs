//! Device time per kernel from timestamps (`Context::time_kernels`, `render
//! --kernel-times`): every kernel a render dispatches is summed, first dispatches (the
//! compile on lavapipe) apart, within the render's own trace time; the image is the same
//! timed or not.

mod common;

use raywave::render::{RenderOptions, Renderer};

#[test]
fn a_timed_render_sums_every_kernel_it_dispatches() {
    let ctx = common::context();
    let scene = common::scene("mirror_spheres.toml");
    let options = RenderOptions { width: 64, height: 48, spp: 2, ..RenderOptions::from_scene(&scene) };
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let (untimed, _) = renderer.render(&options).unwrap();
    assert!(ctx.kernel_times().is_empty(), "nothing is timed before time_kernels(true)");
    if !ctx.time_kernels(true) {
        eprintln!("skipped: device \"{}\" writes no timestamps", ctx.info().name);
        return;
    }
    let (timed, stats) = renderer.render(&options).unwrap();
    assert!(untimed.pixels == timed.pixels, "timing changed the image");
    let times = ctx.kernel_times();
    let names: Vec<&str> = times.iter().map(|k| k.kernel.as_str()).collect();
    for kernel in ["Generate::generate", "Intersect::intersect", "Shade::shade", "Accumulate::accumulate"] {
        assert!(names.contains(&kernel), "{kernel} missing from {names:?}");
    }
    // Mirror rays: the compaction's three kernels ran too.
    for kernel in ["Compact::scan_blocks", "Compact::scan_sums", "Compact::scatter"] {
        assert!(names.contains(&kernel), "{kernel} missing from {names:?}");
    }
    assert!(times.iter().all(|k| k.dispatches > 0));
    let all: std::time::Duration = times.iter().map(|k| k.time).sum();
    assert!(all > std::time::Duration::ZERO);
    assert!(all <= stats.trace, "device time {all:?} beyond the submissions' {:?}", stats.trace);
    // Starting again clears the sums; stopping empties them.
    assert!(ctx.time_kernels(true));
    assert!(ctx.kernel_times().is_empty());
    renderer.render(&options).unwrap();
    let again = ctx.kernel_times();
    let count = |v: &[raywave::gpu::KernelTime], k: &str| v.iter().find(|t| t.kernel == k).map(|t| t.dispatches);
    // The same dispatches as the timed render before (whose kernels had all run once already).
    assert_eq!(count(&again, "Shade::shade"), count(&times, "Shade::shade"));
    assert!(ctx.time_kernels(false));
    assert!(ctx.kernel_times().is_empty());
    common::assert_no_validation_errors();
}

#[test]
fn the_command_line_prints_the_kernel_times() {
    let dir = common::temp_dir("kernel-times");
    let png = dir.join("x.png");
    let out = common::raywave()
        .args(["render", "--width", "32", "--height", "24", "--spp", "1", "--kernel-times", "-o"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().find(|l| l.contains("device time per kernel"));
    let warned = String::from_utf8_lossy(&out.stderr).contains("writes no timestamps");
    assert!(line.is_some() || warned, "{stdout}");
    if let Some(line) = line {
        assert!(line.contains("Intersect::intersect") && line.contains("dispatches"), "{line}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}
