//! Scene arrays larger than one storage binding may hold (the device's
//! maxStorageBufferRange, 128 MiB on lavapipe) are split over several bindings. Here a
//! context with a small binding limit splits small scenes, which must render and trace
//! exactly as they do whole.

mod common;

use common::context;
use raywave::gpu::{Context, ContextOptions};
use raywave::render::{RenderOptions, Renderer};
use raywave::Tracer;

/// A context whose storage bindings hold at most `bytes`.
fn capped(bytes: u32) -> Context {
    Context::new(&ContextOptions { max_scene_binding_bytes: Some(bytes), ..Default::default() })
        .expect("a Vulkan device")
}

/// Renders `name` whole and split under `bytes` per binding; the images must be equal
/// and every array in `split` must have been split into two parts or more.
fn renders_the_same_split(name: &str, bytes: u32, split: &[&str]) {
    let scene = common::scene(name);
    let options = RenderOptions { width: 48, height: 36, spp: 1, ..RenderOptions::from_scene(&scene) };
    let mut whole = Renderer::new(&context(), &scene, Default::default()).unwrap();
    assert!(whole.splits().is_empty(), "{name}: nothing is split under the device's own limit");
    let (expected, _) = whole.render(&options).unwrap();
    let mut parts = Renderer::new(&capped(bytes), &scene, Default::default()).unwrap();
    for array in split {
        let s = parts.splits().iter().find(|(n, _)| n == array);
        assert!(s.is_some_and(|(_, s)| s.parts >= 2), "{name}: {array} is not split: {:?}", parts.splits());
    }
    let (image, _) = parts.render(&options).unwrap();
    common::assert_no_validation_errors();
    assert!(expected.pixels.iter().any(|p| p[0] + p[1] + p[2] > 0.0), "{name}: something is lit");
    let differ = expected.pixels.iter().zip(&image.pixels).filter(|(a, b)| a != b).count();
    assert_eq!(differ, 0, "{name}: {differ} pixels differ split ({:?})", parts.splits());
}

#[test]
fn textures_split() {
    // The mesh is a cube (12 triangles); its textures are the larger array.
    renders_the_same_split("textured.toml", 1 << 17, &["texels"]);
}

#[test]
fn instances_split() {
    renders_the_same_split("instances.toml", 8192, &["inst_nodes", "inst_prims", "blas_prims"]);
}

#[test]
fn csg_and_blobs_split() {
    // CSG trees and blobs are runs of records read at offsets from a header record: the
    // runs cross part boundaries here.
    renders_the_same_split("csg.toml", 512, &["shape_prims"]);
    renders_the_same_split("blobs.toml", 512, &["shape_prims"]);
}

#[test]
fn spheres_split() {
    // Five spheres of 32 bytes: three parts of two.
    renders_the_same_split("spheres.toml", 64, &["sphere_prims"]);
}

/// The query API on a split mesh (576 triangles) in `layout`: closest and any hits of
/// random rays agree bit for bit with the whole mesh's, and `split` are split.
fn split_mesh_traces_the_same(layout: &str, bytes: u32, split: &[&str]) {
    let scene = common::torus_knot_scene(layout);
    let whole = Tracer::new(&context(), &scene, Default::default()).unwrap();
    let parts = Tracer::new(&capped(bytes), &scene, Default::default()).unwrap();
    for array in split {
        let s = parts.splits().iter().find(|(n, _)| n == array);
        assert!(s.is_some_and(|(_, s)| s.parts >= 2), "{layout}: {array} is not split: {:?}", parts.splits());
    }
    common::assert_traces_alike(&whole, &parts, 7, &format!("{layout} split"));
}

#[test]
fn split_bvh2_mesh_traces_the_same() {
    split_mesh_traces_the_same("bvh2", 4096, &["tri_nodes", "tri_prims"]);
}

#[test]
fn split_cwbvh_mesh_traces_the_same() {
    split_mesh_traces_the_same("cwbvh", 4096, &["tri_cwnodes", "tri_prims"]);
}
