//! Small read-only scene arrays are bound as uniform buffers on CPU devices (lavapipe),
//! where a load at a per-lane index is a gather instead of a loop over the lanes
//! (`gpu::ContextOptions::uniform_tables`). Every scene must render, and every query
//! trace, exactly as it does with each array in a storage buffer; arrays beyond the
//! 64 KiB limit stay in storage buffers.

mod common;

use common::{context, Rng};
use glam::DVec3;
use raywave::gpu::{Context, ContextOptions, MAX_UNIFORM_TABLE_BYTES};
use raywave::render::{RenderOptions, Renderer};
use raywave::scene::Mesh;
use raywave::Tracer;

fn with_uniform_tables(on: bool) -> Context {
    Context::new(&ContextOptions { uniform_tables: Some(on), ..Default::default() }).expect("a Vulkan device")
}

/// Renders `name` with storage buffers only and with uniform tables: the images must be
/// equal, and each of `uniform` must be a uniform buffer in the second.
fn renders_the_same(name: &str, uniform: &[&str]) {
    let scene = common::scene(name);
    let options = RenderOptions { width: 48, height: 36, spp: 2, ..RenderOptions::from_scene(&scene) };
    let mut storage = Renderer::new(&with_uniform_tables(false), &scene, Default::default()).unwrap();
    assert!(storage.uniforms().is_empty(), "{name}: uniform tables were turned off");
    let (expected, _) = storage.render(&options).unwrap();
    let mut tables = Renderer::new(&with_uniform_tables(true), &scene, Default::default()).unwrap();
    for array in uniform {
        assert!(
            tables.uniforms().iter().any(|(n, _)| n == array),
            "{name}: {array} is not uniform: {:?}",
            tables.uniforms()
        );
    }
    let (image, _) = tables.render(&options).unwrap();
    common::assert_no_validation_errors();
    assert!(expected.pixels.iter().any(|p| p[0] + p[1] + p[2] > 0.0), "{name}: something is lit");
    let differ = expected.pixels.iter().zip(&image.pixels).filter(|(a, b)| a != b).count();
    assert_eq!(differ, 0, "{name}: {differ} pixels differ with uniform tables ({:?})", tables.uniforms());
}

#[test]
fn whitted_renders_the_same() {
    renders_the_same("whitted.toml", &["materials", "lights"]);
}

#[test]
fn spheres_and_glass_render_the_same() {
    renders_the_same("spheres.toml", &["materials", "sphere_nodes", "sphere_prims"]);
    renders_the_same("glass_spheres.toml", &["materials", "sphere_prims"]);
}

#[test]
fn shapes_csg_and_blobs_render_the_same() {
    renders_the_same("shapes.toml", &["shape_nodes", "shape_prims"]);
    renders_the_same("csg.toml", &["shape_prims"]);
    renders_the_same("blobs.toml", &["shape_prims"]);
    renders_the_same("analytic_plane.toml", &["materials"]);
}

#[test]
fn instances_and_textures_render_the_same() {
    // 1 000 instance records of 112 bytes stay a storage buffer.
    renders_the_same("instances.toml", &["inst_nodes", "blas_nodes", "blas_prims", "plane_prims"]);
    renders_the_same("textured.toml", &["texture_infos"]);
}

/// The query API on a mesh of 576 triangles (28 KiB of them, uniform) in `layout`: closest
/// and any hits of random rays agree bit for bit with storage buffers.
fn mesh_traces_the_same(layout: &str, uniform: &[&str]) {
    let scene = common::torus_knot_scene(layout);
    let storage = Tracer::new(&with_uniform_tables(false), &scene, Default::default()).unwrap();
    let tables = Tracer::new(&with_uniform_tables(true), &scene, Default::default()).unwrap();
    for array in uniform {
        assert!(
            tables.uniforms().iter().any(|(n, _)| n == array),
            "{layout}: {array} is not uniform: {:?}",
            tables.uniforms()
        );
    }
    common::assert_traces_alike(&storage, &tables, 11, &format!("{layout} with uniform tables"));
}

#[test]
fn bvh2_mesh_traces_the_same() {
    mesh_traces_the_same("bvh2", &["tri_nodes", "tri_prims"]);
}

#[test]
fn cwbvh_mesh_traces_the_same() {
    mesh_traces_the_same("cwbvh", &["tri_cwnodes", "tri_prims"]);
}

/// Arrays beyond the limit stay storage buffers; the default on lavapipe is on.
#[test]
fn large_arrays_stay_storage_buffers() {
    let ctx = context();
    assert_eq!(ctx.scene_uniform_bytes(), MAX_UNIFORM_TABLE_BYTES.min(ctx.info().max_uniform_buffer_range));
    // 6 000 triangles: 288 000 bytes of them and some 2 000 nodes of 64 bytes, beyond
    // the uniform tables' 64 KiB.
    let mut rng = Rng(5);
    let mut positions = vec![];
    for _ in 0..6000 {
        let c = DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        for _ in 0..3 {
            positions.push((c + rng.in_ball(0.1)).as_vec3());
        }
    }
    let indices = (0..6000).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
    let mut scene = common::empty_scene();
    scene.meshes.push(Mesh::new("soup", positions, indices, 0));
    let tracer = Tracer::new(&ctx, &scene, Default::default()).unwrap();
    let names: Vec<_> = tracer.uniforms().iter().map(|(n, _)| *n).collect();
    assert!(names.contains(&"materials"), "{names:?}");
    assert!(!names.contains(&"tri_nodes") && !names.contains(&"tri_prims"), "{names:?}");
    for (name, len) in tracer.uniforms() {
        assert!(*len > 0, "{name}");
    }
}
