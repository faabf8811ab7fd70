//! The everything-enabled pipeline (`render::everything_enabled`, measured against the
//! composed one by `raywave bench composition`) renders the composed pipeline's image: the
//! modules a scene does not need change nothing but cost.

mod common;

use raywave::bvh::BvhPreset;
use raywave::render::{everything_enabled, RenderOptions, Renderer, SceneData};

#[test]
fn everything_enabled_pipeline_renders_the_composed_image() {
    let ctx = common::context();
    let scene = common::scene("spheres.toml");
    let options = RenderOptions { width: 64, height: 48, spp: 1, ..RenderOptions::from_scene(&scene) };
    let data = SceneData::new(&scene, BvhPreset::default());
    let all = everything_enabled(&data);
    let (composed, _) = Renderer::from_data(&ctx, &scene, &data).unwrap().render(&options).unwrap();
    let (f, g) = (data.features(), all.features());
    assert!(f.triangles.is_none() && f.instances.is_none() && f.shapes.is_none(), "a spheres-and-plane scene");
    assert!(g.triangles.is_some() && g.instances.is_some() && g.shapes.is_some() && g.shading.glass, "every module");
    let (image, _) = Renderer::from_data(&ctx, &scene, &all).unwrap().render(&options).unwrap();
    common::assert_no_validation_errors();
    assert!(composed.pixels.iter().any(|p| p[0] > 0.0), "the spheres are lit");
    assert!(composed.pixels == image.pixels, "the everything-enabled image differs");
}
