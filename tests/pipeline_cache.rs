//! The on-disk Vulkan pipeline cache: written when a context ends, loaded by the next one,
//! and a corrupt, truncated or foreign file is ignored (and replaced) without breaking
//! the render.

mod common;

use raywave::gpu::PipelineCacheLoad;
use raywave::render::{RenderOptions, Renderer};

fn render_with_cache(dir: &std::path::Path) -> (PipelineCacheLoad, raywave::output::Image, std::path::PathBuf) {
    let ctx = common::context();
    let load = ctx.use_pipeline_cache(dir).unwrap();
    assert_eq!(ctx.use_pipeline_cache(dir).unwrap(), PipelineCacheLoad::AlreadyOpen);
    let path = ctx.pipeline_cache_path(dir);
    let scene = common::scene("whitted.toml");
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let mut options = RenderOptions::from_scene(&scene);
    (options.width, options.height, options.spp) = (24, 16, 1);
    let (image, _) = renderer.render(&options).unwrap();
    (load, image, path)
}

#[test]
fn cache_file_round_trips_and_bad_files_are_ignored() {
    let dir = std::env::temp_dir().join(format!("raywave-pipeline-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (first, image, path) = render_with_cache(&dir);
    assert_eq!(first, PipelineCacheLoad::Missing);
    let saved = std::fs::read(&path).expect("the cache is written when the context ends");
    let (second, again, _) = render_with_cache(&dir);
    assert!(matches!(second, PipelineCacheLoad::Loaded(n) if n >= 32), "{second:?}");
    assert_eq!(again, image);

    let mut flipped = saved.clone();
    let last = flipped.len() - 1;
    flipped[last] ^= 0x55;
    let truncated = saved[..saved.len() - 1].to_vec();
    let mut foreign = saved.clone();
    foreign[24 + 8] ^= 1; // the vendor id in the driver's header (the checksum then fails too)
    for (what, bytes) in [
        ("garbage", vec![0xa5u8; 4096]),
        ("flipped", flipped),
        ("truncated", truncated),
        ("foreign", foreign),
        ("empty", vec![]),
    ] {
        std::fs::write(&path, &bytes).unwrap();
        let (load, img, _) = render_with_cache(&dir);
        assert!(matches!(load, PipelineCacheLoad::Rejected(_)), "{what}: {load:?}");
        assert_eq!(img, image, "{what}: the render is unchanged");
        assert_eq!(std::fs::read(&path).unwrap().len(), saved.len(), "{what}: replaced by a good file");
    }
    std::fs::remove_dir_all(&dir).unwrap();
    common::assert_no_validation_errors();
}
